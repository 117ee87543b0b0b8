"""Captioning speed of a trained run on the test split.

Run: ``.venv/bin/python benchmarks/inference.py --run runs/nnfcm-seed0 [--episodes 64] [--all-test]``

Measures, greedy and beam 3, without kNN, with the exact datastore search (the
default, used in evaluation) and with the optional faiss IVF index: captions per
second decoding batches, and p50 / p95 latency of one caption at batch 1 (the
encoder once, then every decoding step). The CAM features are computed before timing
(they are computed once per episode, as in evaluation). Beside them, in the same run,
the plain algorithm the decoder replaced (`plain_greedy`: the whole prefix re-run at
every step, every sample of the batch decoded and searched until the last one ends),
so each speed-up is a ratio measured against it here. For the IVF index it reports how
many captions come out identical to exact search. ``--all-test`` then decodes every test
episode as ``bila-model evaluate`` does (greedy, exact search, `predict`'s batches) and
reports the time, the share of steps that searched the datastore (adaptive retrieval
skips the others) and the IVF index's identical captions over all of them.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from datetime import datetime, timezone

import numpy as np
import torch

from bila_model.evaluate import predict
from bila_model.features import caption_data
from bila_model.inputs import CaptionData, captioner_batch, load_arrays
from bila_model.models import decode
from bila_model.models.decode import DecodeOptions
from bila_model.models.knn import Datastore
from bila_model.runs import load_cam, load_captioner
from bila_sim.data.shards import DatasetDir


class CountingDatastore(Datastore):
    """A datastore that counts the queries it answers (how many decoding steps searched)."""

    queries = 0

    def search(self, queries: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
        self.queries += queries.shape[0]
        return super().search(queries, k)


@torch.no_grad()
def plain_greedy(model, data: CaptionData, options: DecodeOptions, store: Datastore | None, vocab, lang: str,
                 batch_size: int) -> list[str]:
    """`bila_model.models.decode.plain_greedy` (the decoder before incremental steps and adaptive
    retrieval, kept as the baseline) over ``data`` in batches, as sentences."""
    out = []
    for start in range(0, len(data.index), batch_size):
        enc = model.encode(captioner_batch(data, np.arange(start, min(start + batch_size, len(data.index)))))
        out += [vocab.decode(ids, lang) for ids in decode.plain_greedy(model, enc, options, store)]
    return out


def header(run: str) -> str:
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return (f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, {os.cpu_count()} cores, torch {torch.__version__} "
            f"({torch.get_num_threads()} threads), load average {load} at start; {run}")


def timed(fn, repeats: int = 1) -> tuple[float, object]:
    """The median wall time of ``repeats`` calls of ``fn`` and its (last) result."""
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True)
    parser.add_argument("--episodes", type=int, default=64, help="test episodes of the speed table")
    parser.add_argument("--latency-samples", type=int, default=40)
    parser.add_argument("--batch-size", type=int, default=32, help="batch of the captions/s column")
    parser.add_argument("--repeats", type=int, default=3, help="batched runs per row (their median)")
    parser.add_argument("--all-test", action="store_true", help="decode every test episode with exact search")
    args = parser.parse_args()
    print(header(args.run))
    model, vocab, config, store = load_captioner(args.run)
    lang = config["lang"]
    cam, _ = load_cam(config["cam_run"])
    test = DatasetDir(config["data"]).splits()["caption"]["test"]
    indices = test[: args.episodes]
    arrays = load_arrays(config["data"], test if args.all_test else indices, progress=False)
    data = caption_data(arrays, cam, indices, vocab, lang)
    exact = CountingDatastore(store.keys, store.values, store.vocab_size)
    start = time.perf_counter()
    ivf = store.with_index("faiss-ivf")
    ivf.search(store.keys[:1], 1)  # builds the index (once per run, like loading the datastore)
    build = time.perf_counter() - start
    print(f"{len(indices)} test episodes, datastore of {len(store)} keys x {store.dim} (IVF: {ivf.ivf_lists} cells, "
          f"{ivf.ivf_probe} probed, built in {build:.1f} s); lambda {config['decode']['lam']}, "
          f"T {config['decode']['temperature']}, k {config['decode']['k']}; captions/s: median of {args.repeats} "
          f"runs at batch {args.batch_size}; latency: {args.latency_samples} captions at batch 1")
    print("| decoding | steps | kNN search | captions/s | p50 ms (batch 1) | p95 ms (batch 1) | same as exact |")
    print("|---|---|---|---|---|---|---|")
    single = [caption_data(arrays, cam, [indices[k % len(indices)]], vocab, lang) for k in range(args.latency_samples)]
    rows = [(1, "plain", "off", None), (1, "plain", "exact", exact), (1, "cached", "off", None),
            (1, "cached", "exact", exact), (1, "cached", "faiss-ivf", ivf),
            (3, "cached", "off", None), (3, "cached", "exact", exact), (3, "cached", "faiss-ivf", ivf)]
    exact_captions = {}
    for beam, steps, search, chosen in rows:
        options = DecodeOptions(**{**config["decode"], "beam": beam, **({"lam": 0.0} if chosen is None else {})})

        def decode(d: CaptionData, batch: int, options=options, chosen=chosen, steps=steps) -> list[str]:
            if steps == "plain":
                return plain_greedy(model, d, options, chosen, vocab, lang, batch)
            return predict(model, vocab, d, options, chosen, lang, batch_size=batch)

        seconds, captions = timed(lambda: decode(data, args.batch_size), args.repeats)
        latency = [1000 * timed(lambda one=one: decode(one, 1))[0] for one in single]
        if search == "exact" and steps == "cached":
            exact_captions[beam] = captions
        same = ""
        if search == "faiss-ivf" or (search == "exact" and steps == "plain"):
            reference = exact_captions.get(beam) or predict(model, vocab, data, options, exact, lang)
            same = f"{np.mean([a == b for a, b in zip(captions, reference, strict=True)]):.1%}"
        print(f"| {'greedy' if beam == 1 else f'beam {beam}'} | {steps} | {search} | {len(indices) / seconds:.1f} | "
              f"{statistics.median(latency):.1f} | {float(np.percentile(latency, 95)):.1f} | {same} |", flush=True)
    if args.all_test:
        all_test(args.run, model, vocab, config, arrays, cam, test, exact, ivf, args.batch_size)
    print(f"load average {', '.join(f'{x:.2f}' for x in os.getloadavg())} at end")


class StepCounter:
    """Counts the rows of ``model.decode_next`` calls (decoding steps of all samples) while installed."""

    def __init__(self, model) -> None:
        self.model, self.inner, self.rows = model, model.decode_next, 0

    def __enter__(self) -> StepCounter:
        self.model.decode_next = self
        return self

    def __exit__(self, *_) -> None:
        del self.model.decode_next

    def __call__(self, cache, token: torch.Tensor, position: int) -> tuple[torch.Tensor, torch.Tensor]:
        self.rows += token.shape[0]
        return self.inner(cache, token, position)


def all_test(run: str, model, vocab, config: dict, arrays, cam, test: list[int], exact: CountingDatastore,
             ivf: Datastore, batch_size: int) -> None:
    """Every test episode decoded as `bila-model evaluate` decodes it (greedy, exact search, `predict`'s
    batches), against the plain algorithm on the same episodes, then with the IVF index."""
    lang = config["lang"]
    data = caption_data(arrays, cam, test, vocab, lang)
    options = DecodeOptions(**{**config["decode"], "beam": 1})
    exact.queries = 0
    with StepCounter(model) as steps:
        seconds, captions = timed(lambda: predict(model, vocab, data, options, exact, lang))
    searched = exact.queries
    plain_seconds, plain = timed(lambda: plain_greedy(model, data, options, exact, vocab, lang, batch_size))
    same_plain = np.mean([a == b for a, b in zip(captions, plain, strict=True)])
    ivf_seconds, ivf_captions = timed(lambda: predict(model, vocab, data, options, ivf, lang))
    same = np.mean([a == b for a, b in zip(captions, ivf_captions, strict=True)])
    print(f"all {len(test)} test episodes of {run}, greedy with exact search as `bila-model evaluate` decodes: "
          f"{seconds:.1f} s ({len(test) / seconds:.1f} captions/s; the datastore searched at {searched} of "
          f"{steps.rows} decoding steps, {searched / steps.rows:.0%}); the plain algorithm (batch {batch_size}) "
          f"{plain_seconds:.1f} s ({plain_seconds / seconds:.1f}x), captions identical: {same_plain:.1%}; faiss-ivf "
          f"{ivf_seconds:.1f} s, captions identical to exact search: {same:.1%} ({int(round(same * len(test)))} "
          f"of {len(test)})")


if __name__ == "__main__":
    main()
