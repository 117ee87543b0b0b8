"""Early stopping compared: the same captioner and seed trained with each `bila_model.train.STOP_ON`.

The paper stops on its training objective, 0.9 CE + 5 InfoNCE, on validation. The InfoNCE
term can turn up while the cross-entropy, the part decoding reads, still falls, so the
objective's criterion may stop a captioner early; GL on the CE alone watches only what
decoding uses. ``bila-model stopping`` reads runs trained with each criterion (same data,
method and seed), and their validation evaluations (``metrics-val-beam1.json``, written by
``bila-model evaluate --split val``), and writes ``early-stopping.md`` / ``.json``: per run
the epochs trained, the epoch kept, why it stopped, the validation CE and InfoNCE at the kept
epoch, and the validation scores. The choice is made on validation only.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from bila_model.metrics import HEADLINE_METRICS
from bila_model.runs import read_run
from bila_sim import ConfigError
from bila_sim.data import read_metrics


def stopping_row(run: str | Path) -> dict:
    """What one finished captioner run says of its stopping, and its validation scores."""
    run = Path(run)
    config = read_run(run, "captioner")
    history_path = run / "history.json"
    if not history_path.exists():
        raise ConfigError(f"{run} has not finished training: re-run its training command first")
    metrics = read_metrics(run, "val-beam1")
    if metrics is None:
        raise ConfigError(f"{run} has no validation scores: run `bila-model evaluate --run {run} --split val`")
    history = json.loads(history_path.read_text(encoding="utf-8"))
    with open(run / "log.csv", encoding="utf-8") as f:
        log = {int(r["epoch"]): r for r in csv.DictReader(f)}
    kept = log[history["best_epoch"]]
    return {"run": run.name, "method": config["method"], "seed": config["train"]["seed"],
            "stop_on": config["train"].get("stop_on", "loss"), "epochs": len(history["epochs"]),
            "best_epoch": history["best_epoch"], "stopped": history["stopped"],
            "train_seconds": sum(float(r["train_seconds"]) for r in log.values()),
            "val_ce": float(kept["val_ce"]), "val_nce": float(kept["val_nce"]),
            **{k: metrics.corpus[k] for k in HEADLINE_METRICS}}


def compare_stopping(runs: list[str | Path]) -> dict:
    rows = [stopping_row(r) for r in runs]
    if len({(r["method"], r["seed"]) for r in rows}) != 1:
        raise ConfigError("compare runs of one method and seed, trained with different --stop-on")
    return {"rows": rows}


def stopping_markdown(result: dict) -> str:
    lines = ["# Early stopping: the training objective or the cross-entropy alone", "",
             "Written by `bila-model stopping` (`bila_model/experiments/stopping.py`) from runs of one method and "
             "seed trained with each `--stop-on`, scored on the validation split (greedy, the run's decoding). "
             "Validation CE and InfoNCE at the epoch kept; n-gram metrics x100, grounded scores in %.", "",
             "| stop on | epochs | kept | stopped | train min | val CE | val InfoNCE | "
             + " | ".join(HEADLINE_METRICS) + " |", "|---" * (7 + len(HEADLINE_METRICS)) + "|"]
    for r in result["rows"]:
        lines.append(f"| {r['stop_on']} | {r['epochs']} | {r['best_epoch']} | {r['stopped']} | "
                     f"{r['train_seconds'] / 60:.1f} | {r['val_ce']:.4f} | {r['val_nce']:.4f} | "
                     + " | ".join("n/a" if r[k] is None else f"{r[k]:.1f}" for k in HEADLINE_METRICS) + " |")
    return "\n".join(lines) + "\n"


def write_stopping(result: dict, out_dir: str | Path) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "early-stopping.json").write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    path = out / "early-stopping.md"
    path.write_text(stopping_markdown(result), encoding="utf-8")
    return path
