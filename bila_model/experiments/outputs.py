"""Per-episode outputs of a captioner run, for the browser (``bila-sim browse --run RUN``).

`write_outputs(run, split)` writes into the run folder:

* ``cam-{split}.json``: what the run's frozen CAM says of every episode of the
  split (the episodes `bila_model.evaluate.evaluate` decodes, and any other
  episode the run's predictions of that split hold): p(collision) and the
  attention map (14 x 14, the map the captioner reads), with the true
  collision label;
* ``categories-{name}.json`` for every ``predictions-{name}.json`` of that split
  (written by ``bila-model evaluate``): the error category of each prediction
  and why, decided from the episode's outcome record by
  `bila_model.experiments.analysis.categorize`, with its CIDEr-D.

From the command line: ``python -m bila_model.experiments.outputs --run RUN --split test``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from bila_model.experiments.analysis import CATEGORIES, categorize, load_ground_truth
from bila_model.inputs import batches, image_tensors, limit_indices, load_arrays
from bila_model.runs import load_cam, read_run
from bila_sim import BilaError, ConfigError, DatasetDir
from bila_sim.data import (
    CamRow,
    Category,
    evaluation_names,
    read_cam,
    read_categories,
    read_metrics,
    read_predictions,
    write_cam,
    write_categories,
)

SPLITS = ("train", "val", "test")
DIGITS = 4
"""Decimals kept of p(collision) and of the attention values (the files stay small)."""


@torch.no_grad()
def cam_outputs(cam_run: str | Path, data_dir: str | Path, episodes: list[int], batch_size: int = 32,
                progress: bool = True) -> list[CamRow]:
    """p(collision) and the attention map of the CAM in ``cam_run`` for ``episodes`` of ``data_dir``."""
    cam, _ = load_cam(cam_run)
    arrays = load_arrays(data_dir, episodes, progress=progress)
    rows = arrays.rows(episodes)
    out = []
    bar = tqdm(total=len(rows), unit="ep", desc="CAM outputs", disable=not progress)
    for r in batches(len(rows), batch_size, None):
        batch = image_tensors(arrays, rows[r])
        result = cam(batch)
        probs = torch.sigmoid(result.logit).numpy()
        for row, p, attention in zip(rows[r], probs, result.attention.numpy(), strict=True):
            out.append(CamRow(int(arrays.index[row]), bool(arrays.collision[row]), round(float(p), DIGITS),
                                 np.round(attention.astype(np.float64), DIGITS).tolist()))
        bar.update(len(r))
    bar.close()
    return out


def write_outputs(run: str | Path, split: str = "test", data_dir: str | Path | None = None,
                  limit: int | None = None, progress: bool = True) -> list[Path]:
    """Write ``cam-{split}.json`` and a ``categories-{name}.json`` per evaluation of ``split`` into captioner
    run folder ``run`` (see the module doc); ``data_dir`` and ``limit`` default to the run's. Returns the paths."""
    if split not in SPLITS:
        raise ConfigError(f"unknown split {split!r}; use one of {', '.join(SPLITS)}")
    run = Path(run)
    config = read_run(run, "captioner")
    data_dir = Path(data_dir or config["data"])
    limit = limit if limit is not None else config.get("limit")
    evaluations = {name: read_predictions(run, name) for name in evaluation_names(run, split)}
    episodes = limit_indices(DatasetDir(data_dir).splits()[config.get("pipeline", "caption")][split], limit)
    extra = sorted({r.episode for rows in evaluations.values() for r in rows} - set(episodes))
    episodes = [*episodes, *extra]
    if not episodes:
        raise ConfigError(f"the {split} split of {data_dir}'s caption split is empty: nothing to write")
    written = []
    if config["cam_run"] is not None:  # the "w/o CAM" captioner has none
        header = {"run": str(run), "cam_run": config["cam_run"], "data": str(data_dir)}
        written.append(write_cam(run, split, header, cam_outputs(config["cam_run"], data_dir, episodes,
                                                                 progress=progress)))
    truth = load_ground_truth(data_dir, episodes) if evaluations else {}
    for name, rows in evaluations.items():
        metrics = read_metrics(run, name)
        cider = metrics.per_item.get("CIDEr-D", {}) if metrics is not None else {}
        items = []
        for r in rows:
            category, reason = categorize(r.prediction, truth[r.episode], config["lang"])
            items.append(Category(r.episode, cider.get(r.episode), category, reason))
        counts = Counter(i.category for i in items)
        written.append(write_categories(run, name, config["lang"], {c: counts[c] for c in CATEGORIES}, items))
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bila_model.experiments.outputs",
                                     description="write a captioner run's per-episode CAM outputs and error "
                                                 "categories for bila-sim browse")
    parser.add_argument("--run", required=True, help="captioner run folder (evaluated, for the categories)")
    parser.add_argument("--split", default="test", choices=SPLITS)
    parser.add_argument("--data", help="dataset folder (default: the run's)")
    parser.add_argument("--limit", type=int, help="first N episodes of the split (default: the run's --limit)")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    try:
        paths = write_outputs(args.run, args.split, args.data, args.limit)
    except BilaError as error:
        print(f"bila-model: error: {error}", file=sys.stderr)
        return 2
    run, cam = Path(args.run), read_cam(args.run, args.split)  # else the first evaluation's categories
    names = evaluation_names(run, args.split)
    episodes = len(cam) if cam is not None else len(read_categories(run, names[0]) or []) if names else 0
    print(f"wrote {', '.join(str(p) for p in paths)}: {episodes} episodes, {len(names)} evaluation(s) "
          f"categorised, in {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
