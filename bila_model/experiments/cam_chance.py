"""The CAM's probabilities against the rollouts, beside the rules and the ceiling, on a part and its hard split.

What `bila_model.experiments.cam_report` adds to a CAM run's metrics against the stored labels: its
p(collision) and, in the supervised mode, each visible obstacle's p(touched) (an obstacle it has no box
for counts as 0) scored against every episode's noisy rollouts with `bila_model.chance.forecast_scores`
(Brier score, log-loss, ECE), on the episodes with at least 2 noisy rollouts; beside them the same
scores of the placement-mode prior, the overlap rule, the swept-volume rule (their 0/1 decisions,
`bila_model.experiments.rules`) and the ceiling (leave one rollout out); and each row's collision
accuracy against the stored label on the part's hard split (`bila_model.experiments.rules.hard_reasons`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from bila_model.chance import Forecast, dataset_futures, forecast_scores, leave_one_out, rollout_truths
from bila_model.experiments.rules import RuleView, hard_reasons, read_rules
from bila_model.inputs import EpisodeArrays, image_tensors
from bila_model.models import CollisionAttentionModel

RULES = ("mode_prior", "overlap", "swept")
COLUMNS = ("collision_brier", "collision_log_loss", "collision_ece", "touched_brier", "touched_ece", "hard_accuracy")
"""The columns of `cam_chance_lines` (Brier, log-loss and ECE as they are; the accuracy in %)."""


@torch.no_grad()
def cam_forecasts(model: CollisionAttentionModel, arrays: EpisodeArrays, indices: Sequence[int],
                  batch_size: int = 64) -> dict[int, Forecast]:
    """Episode index -> the CAM's p(collision) and, in the supervised mode, p(touched) of each obstacle it
    has a box for (instance id -> p)."""
    out: dict[int, Forecast] = {}
    model.eval()
    for start in range(0, len(indices), batch_size):
        chunk = list(indices[start:start + batch_size])
        rows = arrays.rows(chunk)
        result = model(image_tensors(arrays, rows))
        p, touch = torch.sigmoid(result.logit).numpy(), torch.sigmoid(result.touch_logit).numpy()
        for j, k in enumerate(chunk):
            slots = np.flatnonzero(arrays.box_mask[rows[j]])
            touched = ({int(arrays.obstacle_ids[rows[j], s]): float(touch[j, s]) for s in slots}
                       if model.config.supervised else None)
            out[k] = Forecast(float(p[j]), touched)
    return out


def rule_forecast(rule: str, view: RuleView) -> Forecast:
    """The 0/1 forecast of a rule of `RULES` (the mode prior says nothing of which obstacle)."""
    if rule == "mode_prior":
        return Forecast(float(view.mode == "high"))
    met = view.overlap_touched if rule == "overlap" else set(view.swept.met)
    return Forecast(float(bool(met)), dict.fromkeys(met, 1.0))


def _scores(forecasts: Mapping[int, Forecast] | None, truths: Mapping[int, Sequence], keys: Sequence[int],
            labels: Mapping[int, bool], hard: Sequence[int]) -> dict:
    """A row's scores against the rollouts on ``keys`` (the ceiling's for ``forecasts`` None) and its
    collision accuracy against the stored ``labels`` on the hard episodes ``hard``."""
    if forecasts is None:
        made = {k: leave_one_out(truths[k])[0] for k in keys}
    else:
        made = {k: [forecasts[k]] * len(truths[k]) for k in keys}
    out = {k: v for k, v in forecast_scores(made, {k: truths[k] for k in keys}).corpus.items()
           if not k.startswith("consequence")} if keys else {}
    if forecasts is not None and hard:
        out["hard_accuracy"] = sum((forecasts[k].collision >= 0.5) == labels[k] for k in hard) / len(hard)
    return out


def cam_chance(data_dir: str | Path, arrays: EpisodeArrays, indices: list[int],
               cams: Mapping[str, CollisionAttentionModel]) -> dict:
    """The module doc's scores: ``runs`` (name -> scores) for ``cams``, ``base_rates`` for the rules and the
    ceiling, the episodes scored over rollouts and the part's hard split (its episodes and size)."""
    rows = arrays.rows(indices)
    labels = {int(arrays.index[r]): bool(arrays.collision[r]) for r in rows}
    views = read_rules(data_dir, indices, progress=False)
    futures = dataset_futures(data_dir, indices)
    truths = {k: t for k in indices if k in futures and len(t := rollout_truths(futures[k], arrays.names[k])) >= 2}
    keys = [k for k in indices if k in truths]
    p = {k: sum(t.collision for t in truths[k]) / len(truths[k]) for k in keys}
    outcomes = {k: arrays.outcomes[k] for k in indices}
    hard = [k for k in indices if hard_reasons(views[k], outcomes[k], p.get(k))]
    runs = {name: _scores(cam_forecasts(model, arrays, indices), truths, keys, labels, hard)
            for name, model in cams.items()}
    base = {rule: _scores({k: rule_forecast(rule, views[k]) for k in indices}, truths, keys, labels, hard)
            for rule in RULES}
    base["ceiling"] = _scores(None, truths, keys, labels, hard)
    return {"episodes": len(keys), "hard": {"episodes": hard, "size": len(hard)}, "runs": runs, "base_rates": base}


def cam_chance_lines(chance: dict) -> list[str]:
    """The Markdown section of `cam_chance`'s scores."""
    def cell(value: float | None, column: str) -> str:
        if value is None:
            return "n/a"
        return f"{100 * value:.1f}" if column == "hard_accuracy" else f"{value:.3f}"

    lines = ["", f"## Against the noisy rollouts ({chance['episodes']} episodes with at least 2), and the hard split "
             f"({chance['hard']['size']} episodes)", "",
             "Brier score, log-loss (nats) and ECE of p(collision) and of each obstacle's p(touched) against every "
             "noisy rollout (`bila_model.chance`; docs/scores.md); hard accuracy: the collision (p >= 0.5) against "
             "the stored label on the hard split (where the mode prior, the overlap rule or the swept-volume rule "
             "gets the stored outcome wrong, or 0.2 <= p(collision) <= 0.8).", "",
             "| row | " + " | ".join(c.replace("_", " ") for c in COLUMNS) + " |", "|---" * (len(COLUMNS) + 1) + "|"]
    for name, scores in [*chance["runs"].items(), *((f"base rate: {k}", v) for k, v in chance["base_rates"].items())]:
        lines.append(f"| {name} | " + " | ".join(cell(scores.get(c), c) for c in COLUMNS) + " |")
    return lines
