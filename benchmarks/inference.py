"""Captioning speed of a trained run on the test split.

Run: ``.venv/bin/python benchmarks/inference.py --run runs/nnfcm-seed0 [--episodes 64]``

Measures, greedy and beam 3, without kNN, with the exact datastore search (the
default, used in evaluation) and with the optional faiss IVF index: captions per
second decoding batches of 32, and p50 / p95 latency of one caption at batch 1
(the encoder once, then every decoding step). The CAM features are computed
before timing (they are computed once per episode, as in evaluation). For the
IVF index it also reports how many captions come out identical to exact search.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from bila_model.data import caption_data, load_arrays
from bila_model.evaluate import predict
from bila_model.models.decode import DecodeOptions
from bila_model.models.knn import Datastore
from bila_model.runs import load_cam, load_captioner
from bila_sim.data.shards import DatasetDir


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True)
    parser.add_argument("--episodes", type=int, default=64)
    parser.add_argument("--latency-samples", type=int, default=40)
    args = parser.parse_args()
    model, vocab, config, store = load_captioner(args.run)
    cam, _ = load_cam(config["cam_run"])
    indices = DatasetDir(config["data"]).splits()["caption"]["test"][: args.episodes]
    arrays = load_arrays(config["data"], indices, progress=False)
    data = caption_data(arrays, cam, indices, vocab, config["lang"])
    start = time.perf_counter()
    ivf = Datastore(store.keys, store.values, store.vocab_size, index="faiss-ivf")
    ivf.search(store.keys[:1], 1)  # builds the index (once per run, like loading the datastore)
    build = time.perf_counter() - start
    print(f"{args.run}: {len(indices)} test episodes, datastore of {len(store)} keys x {store.dim} "
          f"(IVF: {ivf.ivf_lists} cells, {ivf.ivf_probe} probed, built in {build:.1f} s); "
          f"lambda {config['decode']['lam']}, T {config['decode']['temperature']}, k {config['decode']['k']}")
    print("| decoding | kNN search | captions/s (batch 32) | p50 ms (batch 1) | p95 ms (batch 1) | same as exact |")
    print("|---|---|---|---|---|---|")
    single = [caption_data(arrays, cam, [indices[k % len(indices)]], vocab, config["lang"])
              for k in range(args.latency_samples)]
    for beam in (1, 3):
        exact_captions = None
        for search, chosen in (("off", None), ("exact", store), ("faiss-ivf", ivf)):
            options = DecodeOptions(**{**config["decode"], "beam": beam, **({"lam": 0.0} if chosen is None else {})})
            start = time.perf_counter()
            captions = predict(model, vocab, data, options, chosen, config["lang"], batch_size=32)
            rate = len(indices) / (time.perf_counter() - start)
            times = []
            for one in single:
                t = time.perf_counter()
                predict(model, vocab, one, options, chosen, config["lang"], batch_size=1)
                times.append(1000 * (time.perf_counter() - t))
            if search == "exact":
                exact_captions = captions
            same = (f"{np.mean([a == b for a, b in zip(captions, exact_captions, strict=True)]):.0%}"
                    if search == "faiss-ivf" else "")
            print(f"| {'greedy' if beam == 1 else f'beam {beam}'} | {search} | {rate:.1f} | "
                  f"{statistics.median(times):.1f} | {float(np.percentile(times, 95)):.1f} | {same} |")


if __name__ == "__main__":
    main()
