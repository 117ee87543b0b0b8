"""The run-folder format: the files a captioner run holds for people and tools, defined once.

A captioner run folder (written by ``bila-model train``) gains, per evaluation
``NAME`` (``{split}-{tag}``, e.g. ``test-beam1``; ``{pipeline}-{split}-{tag}``
for another captioning split than the run's own):

* ``predictions-NAME.json``: one `Prediction` per episode (``bila-model evaluate``);
* ``metrics-NAME.json``: the corpus scores and, under ``per_item``, every
  metric's score of every episode (``bila-model evaluate``);
* ``categories-NAME.json``: the error category of every prediction and why
  (``python -m bila_model.experiments.outputs``);

and, per split, ``cam-SPLIT.json``: what the run's frozen CAM says of every
episode (`CamRow`; the same command). bila_model writes these through the
``write_*`` functions and ``bila-sim browse`` reads them through the ``read_*``
ones, so the two sides of the package boundary cannot drift apart. The bytes
written are part of the format (the tests compare them).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from bila_sim.data.splits import PARTS
from bila_sim.errors import BilaError
from bila_sim.files import write_text

RUN_CONFIG = "config.json"
"""The run's own configuration (written by bila_model): what kind of run, which method and language."""


@dataclass(frozen=True)
class Prediction:
    """One decoded episode: the model's sentence and the references it was scored against."""

    episode: int
    prediction: str
    references: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Metrics:
    """One evaluation's scores: ``corpus`` (metric -> corpus score, and the evaluation's other numbers)
    and ``per_item`` (metric -> episode -> score, None where the metric gave none)."""

    corpus: dict[str, object]
    per_item: dict[str, dict[int, float | None]]


@dataclass(frozen=True)
class CamRow:
    """What a CAM says of one episode: p(collision) and its attention map (rows of floats)."""

    episode: int
    collision: bool
    p_collision: float
    attention: list[list[float]]


@dataclass(frozen=True)
class Category:
    """The error category of one prediction, why (machine-made), and its CIDEr-D (None when unscored)."""

    episode: int
    cider: float | None
    category: str
    reason: str


def predictions_path(run: str | Path, name: str) -> Path:
    return Path(run) / f"predictions-{name}.json"


def metrics_path(run: str | Path, name: str) -> Path:
    return Path(run) / f"metrics-{name}.json"


def categories_path(run: str | Path, name: str) -> Path:
    return Path(run) / f"categories-{name}.json"


def cam_path(run: str | Path, split: str) -> Path:
    return Path(run) / f"cam-{split}.json"


def evaluation_names(run: str | Path, split: str | None = None) -> list[str]:
    """The names of the evaluations in ``run`` (of ``split`` only, when given), sorted."""
    pattern = f"predictions-{split}-*.json" if split else "predictions-*.json"
    return [p.stem[len("predictions-"):] for p in sorted(Path(run).glob(pattern))]


def evaluation_split(name: str) -> str:
    """The split (``train``, ``val``, ``test``) that evaluation ``name`` scores: its first part, or its
    second for ``{pipeline}-{split}-{tag}``."""
    first, _, rest = name.partition("-")
    return first if first in PARTS or not rest else rest.partition("-")[0]


def read_run_config(run: str | Path) -> dict:
    """``config.json`` of ``run``; a clear error when ``run`` is not a run folder."""
    path = Path(run) / RUN_CONFIG
    if not path.exists():
        raise BilaError(f"{run}: not a run folder (no {RUN_CONFIG}); give a folder `bila-model train --out` wrote")
    return _read(path)


def write_predictions(run: str | Path, name: str, rows: list[Prediction]) -> Path:
    path = predictions_path(run, name)
    write_text(path, json.dumps([{"episode": r.episode, "prediction": r.prediction, "references": r.references}
                                 for r in rows], ensure_ascii=False, indent=1) + "\n")
    return path


def read_predictions(run: str | Path, name: str) -> list[Prediction]:
    path = predictions_path(run, name)
    rows = _read(path)
    try:
        return [Prediction(int(r["episode"]), str(r["prediction"]), [str(x) for x in r.get("references", [])])
                for r in rows]
    except (TypeError, KeyError, ValueError, AttributeError):
        raise BilaError(f"{path}: not a predictions file of `bila-model evaluate` (rows of episode, prediction, "
                        "references); delete it or evaluate again") from None


def write_metrics(run: str | Path, name: str, corpus: dict[str, object],
                  per_item: dict[str, dict[int, float | None]]) -> Path:
    path = metrics_path(run, name)
    write_text(path, json.dumps({**corpus, "per_item": per_item}, indent=1) + "\n")
    return path


def read_metrics(run: str | Path, name: str) -> Metrics | None:
    """The scores of evaluation ``name``, or None when ``run`` has no metrics file for it."""
    path = metrics_path(run, name)
    if not path.exists():
        return None
    data = _read(path)
    try:
        per_item = {metric: {int(k): None if v is None else float(v) for k, v in values.items()}
                    for metric, values in data.pop("per_item", {}).items()}
    except (TypeError, ValueError, AttributeError):
        raise BilaError(f"{path}: per_item is not metric -> episode -> score; evaluate again") from None
    return Metrics(data, per_item)


def write_cam(run: str | Path, split: str, header: dict[str, object], rows: list[CamRow]) -> Path:
    """``cam-SPLIT.json``: ``header`` (which runs and data made it) and one row per episode."""
    path = cam_path(run, split)
    episodes = [{"episode": r.episode, "collision": r.collision, "p_collision": r.p_collision,
                 "attention": r.attention} for r in rows]
    write_text(path, json.dumps({**header, "split": split, "episodes": episodes}) + "\n")
    return path


def read_cam(run: str | Path, split: str) -> list[CamRow] | None:
    """The CAM outputs of ``split`` in ``run``, or None when there are none."""
    path = cam_path(run, split)
    if not path.exists():
        return None
    try:
        return [CamRow(int(e["episode"]), bool(e.get("collision", False)), float(e["p_collision"]),
                          e["attention"]) for e in _read(path).get("episodes", [])]
    except (TypeError, KeyError, ValueError, AttributeError):
        raise BilaError(f"{path}: not a CAM outputs file (episodes of episode, p_collision, attention); "
                        "write it again") from None


def write_categories(run: str | Path, name: str, lang: str, counts: dict[str, int], rows: list[Category]) -> Path:
    path = categories_path(run, name)
    episodes = [{"episode": r.episode, "cider": r.cider, "category": r.category, "reason": r.reason} for r in rows]
    write_text(path, json.dumps({"name": name, "lang": lang, "counts": counts, "episodes": episodes},
                                ensure_ascii=False, indent=1) + "\n")
    return path


def read_categories(run: str | Path, name: str) -> list[Category] | None:
    """The error categories of evaluation ``name``, or None when ``run`` has none."""
    path = categories_path(run, name)
    if not path.exists():
        return None
    try:
        return [Category(int(e["episode"]), None if e.get("cider") is None else float(e["cider"]),
                         str(e["category"]), str(e.get("reason", ""))) for e in _read(path).get("episodes", [])]
    except (TypeError, KeyError, ValueError, AttributeError):
        raise BilaError(f"{path}: not a categories file (episodes of episode, category, reason); "
                        "write it again") from None


def _read(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BilaError(f"{path} does not exist; give a run folder that holds it") from None
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as error:
        raise BilaError(f"{path} is unreadable ({error}); write it again") from None
