"""The base rates as a reader gets them: the Markdown page `bila_model.experiments.base_rates` writes beside its JSON.

Made from the JSON alone (`base_rates_markdown(json.loads(...))` gives the same page), so the page
never shows a number the file does not hold.
"""

from __future__ import annotations

NOMINAL_COLUMNS = ("BLEU-4", "METEOR", "ROUGE-L", "CIDEr-D", "grounded_obstacle_f1", "grounded_consequence_f1",
                   "grounded_order", "grounded_collision", "grounded_obstacle_p", "grounded_obstacle_r",
                   "grounded_consequence_p", "grounded_consequence_r", "grounded_parsed", "nominal_collision")
"""Scores against the stored (nominal) outcome and references: n-gram x100, grounded in %."""
CHANCE_COLUMNS = ("collision_brier", "collision_log_loss", "collision_ece", "touched_brier", "touched_ece",
                  "consequence_brier", "consequence_ece", "expected_obstacle_f1", "expected_consequence_f1",
                  "expected_f1", "expected_collision")
"""Scores against the noisy rollouts: Brier and ECE in [0, 1], log-loss in nats, expected F1 and collision in %."""
HEADS = {"grounded_obstacle_f1": "obstacle F1", "grounded_consequence_f1": "consequence F1",
         "grounded_order": "order", "grounded_collision": "collision", "grounded_obstacle_p": "obstacle P",
         "grounded_obstacle_r": "obstacle R", "grounded_consequence_p": "consequence P",
         "grounded_consequence_r": "consequence R", "grounded_parsed": "parsed",
         "nominal_collision": "collision (forecast)", "collision_brier": "collision Brier",
         "collision_log_loss": "collision log-loss", "collision_ece": "collision ECE",
         "touched_brier": "touch Brier", "touched_ece": "touch ECE", "consequence_brier": "consequence Brier",
         "consequence_ece": "consequence ECE", "expected_obstacle_f1": "E obstacle F1",
         "expected_consequence_f1": "E consequence F1", "expected_f1": "E F1", "expected_collision": "E collision"}
FRACTIONS = ("collision_brier", "collision_log_loss", "collision_ece", "touched_brier", "touched_ece",
             "consequence_brier", "consequence_ece")
"""Columns printed with three decimals (the rest are percentages, one decimal)."""


def _cell(value: float | None, column: str) -> str:
    if value is None:
        return "n/a"
    return f"{value:.3f}" if column in FRACTIONS else f"{value:.1f}"


def _table(rows: dict, columns: tuple[str, ...]) -> list[str]:
    """One Markdown table of ``rows`` (row -> metric -> value), leaving out rows with no value in ``columns``."""
    shown = {row: scores for row, scores in rows.items() if any(scores.get(c) is not None for c in columns)}
    return ["| row | " + " | ".join(HEADS.get(c, c) for c in columns) + " |", "|---" * (len(columns) + 1) + "|",
            *(f"| {row} | " + " | ".join(_cell(scores.get(c), c) for c in columns) + " |"
              for row, scores in shown.items())]


def _scores(scores: dict, episodes: int, futures: int) -> list[str]:
    lines = []
    for lang, rows in scores.items():
        lines += [f"### {lang}: against the stored outcome ({episodes} episodes)", "", *_table(rows, NOMINAL_COLUMNS),
                  "", f"### {lang}: against the noisy rollouts ({futures} episodes with at least 2)", ""]
        lines += _table(rows, CHANCE_COLUMNS) if futures else ["No episode of this split has 2 noisy rollouts: run "
                                                               "`bila-sim futures DIR --rollouts 8`."]
        lines.append("")
    return lines


def _hard(result: dict) -> list[str]:
    hard = result["hard"]
    low, high = hard["p_collision_range"]
    reasons = ", ".join(f"{name} {count}" for name, count in hard["reasons"].items())
    lines = ["## The hard split", "",
             f"{hard['size']} of the {result['episodes']} episodes ({hard['collisions']} colliding): those where the "
             "placement-mode prior, the overlap rule or the swept-volume rule gets the stored outcome wrong (the "
             f"collision label, or the primary obstacle of a collision), or where {low} <= p(collision) <= {high} "
             f"over the noisy rollouts. Episodes per reason (one may have several): {reasons}. The list is the "
             "JSON's `hard.episodes`.", ""]
    if not hard["size"]:
        return [*lines, "The hard split of this split is empty.", ""]
    return lines + _scores(hard["scores"], hard["size"], hard["futures_episodes"])


def base_rates_markdown(result: dict) -> str:
    """The base rates as a Markdown page: what each row reads, its scores against the stored outcome and
    against the rollouts per language, the same on the hard split, then the example captions."""
    futures, perceived, swept = result["futures"], result["perceived"], result["swept"]
    accuracy = perceived.get("test_accuracy")
    lines = [f"# Base rates on {result['pipeline']}/{result['split']} ({result['episodes']} episodes, "
             f"{result['collisions']} colliding)", "",
             "Written by `bila-model base-rates` (`bila_model/experiments/base_rates.py`, where each row is defined) "
             "with the code that scores the models (`bila_model.metrics`, `bila_model.chance`; docs/scores.md says "
             "what each score means). caption/train's most common primary obstacle: "
             f"{result['blind_obstacle']}; its most common obstacle consequence (the blind row's): "
             f"{result['blind_consequence']}; its most common major consequence (the majority, geometric and swept "
             "rows'): the {} {}.".format(*result["common_consequence"]), "",
             "## What each row reads", "", "| row | privileged inputs (beyond the target's name) | writes a caption |",
             "|---|---|---|",
             *(f"| {row} | {info['inputs']} | {'yes' if info['caption'] else 'no'} |"
               for row, info in result["rows"].items()), "",
             f"Perceived names: {perceived['source']}"
             + (f", trained on {perceived['train_crops']} crops of {perceived['train_split']} ({perceived['types']} "
                f"types); {accuracy:.1f} % of this split's {perceived['test_crops']} visible obstacles named right"
                if accuracy is not None else "")
             + (f"; the overlap rule's obstacle named right in {perceived['named_right']:.1f} % of the episodes "
                "where it picks one." if perceived.get("named_right") is not None else "."),
             f"Swept volume: grown by {1000 * swept['margin_m']:.0f} mm, at least {swept['min_points']} points of an "
             f"obstacle inside, swept {swept['sweep_length_m']:.1f} m back along the approach.",
             f"Futures: {futures['episodes']} episodes with at least 2 noisy rollouts ({futures['rollouts']} "
             f"rollouts; {futures['without']} without), {futures['stable']} of them stable (every rollout has the "
             f"nominal facts), {futures['uncertain']} with 0 < p(collision) < 1.", "",
             "## The whole split", "",
             "n-gram metrics x100; grounded scores, collision (forecast: p >= 0.5 against the stored label), "
             "expected F1 and expected collision in %; Brier and ECE in [0, 1]; log-loss in nats. n/a: the row "
             "makes no such prediction (a table leaves out a row with none of its columns).", "",
             *_scores(result["scores"], result["episodes"], futures["episodes"]), *_hard(result)]
    for lang, examples in result["examples"].items():
        lines += [f"The first episode's captions ({lang}):", "",
                  *(f"- {row}: {text}" for row, text in examples.items()), ""]
    return "\n".join(lines)
