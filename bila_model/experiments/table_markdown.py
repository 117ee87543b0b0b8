"""The table as a reader gets it: ``table1.md`` (Markdown, only numbers computed by the table) beside
``table1.json``, with how and where it was made."""

from __future__ import annotations

import json
import os
import platform
import subprocess
from pathlib import Path

from bila_model.experiments.table_spec import (
    COLLISION_ROW,
    FULL,
    GENERALISATION_ROWS,
    MAIN_ROWS,
    METRICS,
    REFERENCES,
    TESTED,
    TableSpec,
)


def _commit(out: Path, code: Path = Path(__file__).parent) -> str:
    """The commit of the repository holding ``code``, ``-dirty`` when a tracked file outside the table's own
    output folder differs from it (the sweep and diagnosis caches in ``out`` change while the table runs;
    they are results, not code); ``unknown`` outside a git checkout."""
    try:
        done = subprocess.run(["git", "rev-parse", "--show-toplevel", "--short", "HEAD"], capture_output=True,
                              text=True, cwd=code, check=True)
        root, head = done.stdout.splitlines()
        out = out.resolve()
        excluded = [f":(exclude){out.relative_to(root)}"] if out.is_relative_to(root) else []
        changed = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", ".", *excluded], cwd=root).returncode
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("-dirty" if changed else "")


def _command(spec: TableSpec) -> str:
    """The command that makes (and, re-run, resumes) this table; ``make table`` runs it on the default preset."""
    return (f"bila-model table --data {spec.data} --runs {spec.runs} --out {spec.out} "
            f"--seeds {' '.join(map(str, spec.seeds))} --epochs {spec.epochs}"
            f" --generalisation-seeds {spec.generalisation_seeds}")


COLUMN_NAMES = {"grounded_obstacle_f1": "obstacle F1", "grounded_consequence_f1": "consequence F1",
                "grounded_order": "order", "grounded_collision": "collision acc."}


def _spread(stats: dict, col: str, seeds: int) -> str:
    """A cell of a row over seeds: mean +- std (the mean alone for one seed)."""
    if col not in stats:
        return "n/a"
    return f"{stats[col]['mean']:.2f}" + (f" +- {stats[col]['std']:.2f}" if seeds > 1 else "")


def _value(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2f}"


def _header(first: list[str], cols: list[str]) -> list[str]:
    return ["| " + " | ".join([*first, *(COLUMN_NAMES.get(c, c) for c in cols)]) + " |",
            "|---" * (len(first) + len(cols)) + "|"]


def _reference_lines(refs: dict, cols: list[str]) -> list[str]:
    """The base-rate rows of a table: one value each (no training, so no seeds)."""
    return [f"| reference: {label} | " + " | ".join(_value(refs["rows"][ref][c]) for c in cols) + " |"
            for ref, label in REFERENCES.items()]


def _tests_lines(summary: dict) -> list[str]:
    lines = ["| full model vs | metric | difference [95% CI] | p (bootstrap) | p (Wilcoxon) | p (seeds, paired t) |",
             "|---" * 6 + "|"]
    for row in MAIN_ROWS[1:]:
        for metric in TESTED:
            test = summary["tests"][row.name][metric]
            p_seeds = "n/a" if test["p_seeds"] is None else f"{test['p_seeds']:.2g}"
            lines.append(f"| {row.label} | {COLUMN_NAMES.get(metric, metric)} | {test['mean_difference']:+.2f} "
                         f"[{test['ci95'][0]:+.2f}, {test['ci95'][1]:+.2f}] | {test['p_bootstrap']:.4f} | "
                         f"{test['p_wilcoxon']:.2g} | {p_seeds} |")
    return lines


def _generalisation_lines(spec: TableSpec, summary: dict, cols: list[str]) -> list[str]:
    """The full model on caption/test beside its runs on the held-out room and obstacle types, then the
    collision rows: its caption_mixed runs beside the base rates there."""
    seeds, general, rows = len(spec.seeds), spec.generalisation_seeds, summary["generalisation"]
    lines = ["", "## Generalisation", "",
             "The full model trained and tested on each pipeline (its CAM trained on the pipeline's CAM split: no "
             "test image was a CAM training image), decoded with the full model's choice; "
             + (f"its first {general} seeds." if general > 1 else "its first seed only."), "",
             *_header(["row", "test split", "episodes"], cols),
             f"| {FULL.label} | {FULL.pipeline}/test | {summary['episodes']} | "
             + " | ".join(_spread(summary["methods"][FULL.name], c, seeds) for c in cols) + " |"]
    for row in GENERALISATION_ROWS[:-1]:
        entry = rows[row.name]
        lines.append(f"| {row.label} | {entry['split']} | {entry['episodes']} | "
                     + " | ".join(_spread(entry["metrics"], c, general) for c in cols) + " |")
    entry, refs = rows[COLLISION_ROW.name], summary["references"][rows[COLLISION_ROW.name]["split"]]
    lines += ["", f"## Saying whether anything is hit ({entry['split']}, {entry['episodes']} episodes, safe ones too)",
              "", f"The full model trained on {COLLISION_ROW.pipeline} (its seed's supervised CAM) beside the base "
              "rates on the same split; collision acc.: a contact is stated exactly when the episode collides.", "",
              *_header(["row"], cols),
              f"| {COLLISION_ROW.label} | " + " | ".join(_spread(entry["metrics"], c, general) for c in cols) + " |",
              *_reference_lines(refs, cols)]
    return lines


def _diagnosis_lines(diagnosis: dict, knn: dict) -> list[str]:
    return ["", "## What the datastore adds", "",
            f"Teacher-forced on {diagnosis['tokens']} next tokens of validation episodes (`diagnosis.json`): "
            f"accuracy {100 * diagnosis['acc_model']:.1f} % for the model alone, "
            f"{100 * diagnosis['acc_knn']:.1f} % for p_knn alone, {100 * diagnosis['acc_mix']:.1f} % mixed; "
            f"NLL {diagnosis['nll_model']:.3f} -> {diagnosis['nll_mix']:.3f} nats; the gold token is among "
            f"the {knn['k']} neighbours' tokens {100 * diagnosis['gold_in_knn']:.1f} % of the time."]


def _hours(hours: dict) -> str:
    return ", ".join(f"{name} {h:.2f} h" for name, h in hours.items())


def write_table(spec: TableSpec, summary: dict, chosen: dict, timing: dict) -> Path:
    """``table1.json`` and ``table1.md``: the main table (method rows and reference rows), the tests, the
    generalisation and collision rows, the datastore's diagnosis, the chosen decoding, how it was made."""
    out = Path(spec.out)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"commit": _commit(out), "seeds": list(spec.seeds), "generalisation_seeds": spec.generalisation_seeds,
            "epochs": spec.epochs, "data": spec.data,
            "command": _command(spec), "decode": chosen["knn"], "beam": chosen["beam"],
            "selected_on": chosen["selected_on"], "machine": f"{platform.machine()}, {os.cpu_count()} cores",
            **timing}
    (out / "table1.json").write_text(json.dumps({**summary, "meta": meta}, indent=1) + "\n", encoding="utf-8")
    seeds = len(spec.seeds)
    cols = [k for k in METRICS if k in summary["methods"][FULL.name]]
    main_split = f"{FULL.pipeline}/test"
    lines = [f"# Table 1 on our data ({summary['episodes']} {main_split} episodes, {seeds} seed"
             + "s" * (seeds > 1) + ")", "",
             ("Mean +- standard deviation over seeds" if seeds > 1 else "One seed")
             + " (each seed trains its own CAM); n-gram metrics x100 (pycocoevalcap), grounded scores in % "
             "(from the event record; `bila_model.metrics.grounded_scores`). Reference rows: captions that learn "
             "nothing (`bila_model.experiments.base_rates`), scored by the same code on the same episodes.", "",
             *_header(["row"], cols)]
    lines += [f"| {row.label} | " + " | ".join(_spread(summary["methods"][row.name], c, seeds) for c in cols) + " |"
              for row in MAIN_ROWS]
    lines += _reference_lines(summary["references"][main_split], cols)
    lines += ["", "## The full model against each row", "",
              f"Paired over the {summary['episodes']} test episodes (each episode's score averaged over seeds; the "
              "difference in points with its 95% bootstrap interval, the one-sided bootstrap p and the two-sided "
              "Wilcoxon signed-rank p) and over the seeds' scores (two-sided paired t-test; n/a with one seed).", "",
              *_tests_lines(summary)]
    if spec.generalisation:
        lines += _generalisation_lines(spec, summary, cols)
    knn, grid = chosen["knn"], chosen["grid"]
    if summary.get("diagnosis"):
        lines += _diagnosis_lines(summary["diagnosis"], knn)
    lines += ["", "## Decoding chosen on validation", "",
              f"On {chosen['selected_on']} (`sweep.json`), from lambda {grid['lam']} x temperature "
              f"{grid['temperature']} x beam {grid['beam']}, then k {grid['k']}: lambda {knn['lam']}, temperature "
              f"{knn['temperature']}, k {knn['k']}; beam per row: "
              + ", ".join(f"{row.label} {chosen['beam'][row.name]}" for row in MAIN_ROWS)
              + (" (the generalisation rows: the full model's)." if spec.generalisation else "."),
              "", "## How it was made", "",
              f"- Command: `{meta['command']}` (resumable: re-run it after an interruption).",
              f"- Commit: `{meta['commit']}`; dataset `{Path(spec.data).name}`; seeds {list(spec.seeds)}; "
              f"up to {spec.epochs} epochs with early stopping on validation loss.",
              f"- Machine: {meta['machine']}; run time of the jobs (one thread each, {spec.jobs} at a time), "
              f"training per kind of run: {_hours(timing['train_hours'])}; test decoding "
              f"{timing['test_hours']:.2f} h. Wall time per stage: {_hours(timing['stage_hours'])}.", ""]
    (out / "table1.md").write_text("\n".join(lines), encoding="utf-8")
    return out / "table1.md"
