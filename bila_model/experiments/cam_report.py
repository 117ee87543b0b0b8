"""The CAM's report: its collision and localisation metrics on a split, beside rules that learn nothing.

A CAM that predicts the collision is worth little if the policy's own choice already does,
and a map that "attends to the collision" is worth little if the planned placement's map,
which the CAM receives as an input, points there as well. So each CAM run's metrics
(`bila_model.evaluate.cam_metrics`) stand beside these base rates, computed on the same
episodes with the same definitions:

* ``placement mode``: collision predicted when the placement policy drew its "high"
  attention mode (the policy's ``placement_mode``, stored in every episode);
* ``always collides``: collision predicted everywhere (accuracy = the collision rate);
* ``placement map``: the input placement map, pooled to the attention map's grid, taken as
  the map (its `map_density` on the touched obstacles);
* ``overlap rule``: an obstacle is predicted touched when the planned placement's map falls
  on any of its visible pixels (the cue ``placement_on_pixels`` > 0), and a collision when
  that holds for some obstacle (scored by the largest overlap, for the AUROC).

Under ``chance`` (`bila_model.experiments.cam_chance`), the runs' and the rules' probabilities are
also scored against the episodes' noisy rollouts (Brier score, log-loss, ECE) beside the ceiling, with
the collision accuracy on the part's hard split.

``bila-model cam-report`` writes ``cam-report-SPLIT-PART.md`` and ``.json``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from bila_model.evaluate import auroc, cam_metrics, f1_score, map_density
from bila_model.experiments.cam_chance import cam_chance, cam_chance_lines
from bila_model.inputs import EpisodeArrays, cam_targets, load_arrays, obstacle_inputs, pooled_placement
from bila_model.runs import load_cam
from bila_sim import ConfigError, DatasetDir
from bila_sim.data import load_facts

COLUMNS = ("accuracy", "f1", "auroc", "density", "touch_f1", "touch_auroc", "type_accuracy", "obstacle_accuracy")
"""The report's columns (n/a where a row has no such number)."""


def cam_base_rates(data_dir: str | Path, split: str = "cam", part: str = "test", progress: bool = True) -> dict:
    """The rules of the module doc on ``split``/``part``: row -> metric -> value."""
    indices = _indices(data_dir, split, part)
    return _base_rates(data_dir, load_arrays(data_dir, indices, progress=progress), indices)


def _base_rates(data_dir: str | Path, arrays: EpisodeArrays, indices: list[int]) -> dict:
    """`cam_base_rates` of the episodes ``indices`` of ``arrays`` (loaded from ``data_dir``)."""
    rows = arrays.rows(indices)
    mode = {e.index: e.placement_mode for e in load_facts(Path(data_dir)).episodes}
    y = arrays.collision[rows].astype(bool)
    high = np.array([mode[int(arrays.index[r])] == "high" for r in rows])
    targets = cam_targets(arrays, rows)
    visible = targets["type"].numpy() >= 0
    overlap = obstacle_inputs(arrays, rows)["cues"].numpy()[..., 0]
    touched = targets["touched"].numpy() > 0.5
    largest = np.where(visible, overlap, 0.0).max(axis=1)
    placement = pooled_placement(arrays, rows)
    masks = targets["mask"].numpy()
    densities = [map_density(placement[j], masks[j]) for j in range(len(rows)) if y[j] and masks[j].sum() > 0]
    return {
        "placement mode": {"accuracy": float((high == y).mean()), "f1": f1_score(high, y),
                           "auroc": auroc(high.astype(float), y)},
        "always collides": {"accuracy": float(y.mean()), "f1": f1_score(np.ones_like(y), y)},
        "placement map": {"density": float(np.nanmean(densities)) if densities else float("nan")},
        "overlap rule": {"accuracy": float(((largest > 0) == y).mean()), "f1": f1_score(largest > 0, y),
                         "auroc": auroc(largest, y),
                         "touch_f1": f1_score(overlap[visible] > 0, touched[visible]),
                         "touch_auroc": auroc(overlap[visible], touched[visible]),
                         "obstacle_accuracy": float(((largest > 0) == y).mean())},
    }


def _indices(data_dir: str | Path, split: str, part: str) -> list[int]:
    splits = DatasetDir(data_dir).splits()
    if split not in splits or part not in splits[split]:
        raise ConfigError(f"{data_dir} has no split {split}/{part}; choose one of "
                          + ", ".join(f"{s}/{p}" for s, parts in splits.items() for p in parts))
    if not splits[split][part]:
        raise ConfigError(f"{split}/{part} of {data_dir} is empty; make a bigger dataset")
    return splits[split][part]


@torch.no_grad()
def cam_report(data_dir: str | Path, cam_runs: list[str | Path], part: str = "test", progress: bool = True) -> dict:
    """Each CAM run's `cam_metrics` on ``part`` of the split it was trained on, and `cam_base_rates` there
    (all runs must share that split)."""
    cams = [load_cam(run) for run in cam_runs]
    splits = {config.get("split", "cam") for _, config in cams}
    if len(splits) != 1:
        raise ConfigError(f"the CAM runs were trained on different splits ({', '.join(sorted(splits))}): "
                          "report the runs of one split at a time")
    split = splits.pop()
    indices = _indices(data_dir, split, part)
    arrays = load_arrays(data_dir, indices, progress=progress)
    rows = arrays.rows(indices)
    names = {f"{Path(run).name} ({config['cam']['mode']})": model for run, (model, config) in zip(cam_runs, cams,
                                                                                                      strict=True)}
    runs = {name: cam_metrics(model, arrays, rows, 64) for name, model in names.items()}
    return {"data": str(Path(data_dir).resolve()), "split": split, "part": part, "episodes": len(indices),
            "collisions": int(arrays.collision[rows].sum()), "runs": runs,
            "base_rates": _base_rates(data_dir, arrays, indices),
            "chance": cam_chance(data_dir, arrays, indices, names)}


def _cell(value: float | None, key: str) -> str:
    if value is None or not np.isfinite(value):
        return "n/a"
    return f"{value:.2f}x" if key == "density" else f"{100 * value:.1f}"


def cam_report_markdown(report: dict) -> str:
    lines = [f"# The CAM on {report['split']}/{report['part']} ({report['episodes']} episodes, "
             f"{report['collisions']} colliding)", "",
             "Written by `bila-model cam-report` (`bila_model/experiments/cam_report.py`, where each base rate is "
             "defined; the metrics are `bila_model.evaluate.cam_metrics`'). Percentages, except the map's density "
             "on the touched obstacles' pixels (its mean there over its image mean; 1.00x: no preference). "
             "touch: per visible obstacle, will it be touched; obstacle accuracy: the collision predicted as "
             "\"some visible obstacle will be touched\".", "",
             "| row | " + " | ".join(c.replace("_", " ") for c in COLUMNS) + " |", "|---" * (len(COLUMNS) + 1) + "|"]
    for name, metrics in [*report["runs"].items(), *((f"base rate: {k}", v) for k, v in report["base_rates"].items())]:
        lines.append(f"| {name} | " + " | ".join(_cell(metrics.get(c), c) for c in COLUMNS) + " |")
    return "\n".join([*lines, *cam_chance_lines(report["chance"])]) + "\n"


def write_cam_report(report: dict, out_dir: str | Path) -> Path:
    """``cam-report-SPLIT-PART.json`` and ``.md`` in ``out_dir``; returns the Markdown's path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = out / f"cam-report-{report['split']}-{report['part']}"
    stem.with_suffix(".json").write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    path = stem.with_suffix(".md")
    path.write_text(cam_report_markdown(report), encoding="utf-8")
    return path
