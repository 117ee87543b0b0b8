"""Base rates: what predictors that learn nothing score, beside every model's numbers, each saying what it reads.

A model's score means little until it is set against the dumbest thing that scores well, and
a rule's score means little until one knows what it was allowed to read. On one split of a
dataset this scores, with the code that scores the models (`bila_model.metrics`: the n-gram
metrics and the grounded scores against the nominal outcome; `bila_model.chance`: Brier score,
log-loss, ECE and expected F1 against the noisy rollouts), the rows of `ROWS`, whose privileged
inputs `ROW_INPUTS` states (every caption row also uses the true target's name):

* ``oracle``, ``template``, ``blind``: the data card's captions (`bila_sim.data.baseline_captions`):
  a fresh grammar caption of the true facts, the fixed template with the true target and the true
  primary obstacle, and the template with what caption/train makes most likely;
* ``majority``: the true target and primary obstacle, and caption/train's most common major
  consequence (`common_consequence`);
* ``geometric``: the overlap rule (`bila_model.experiments.rules`) naming its obstacle by the
  segmentation id (the true name), with the most common major consequence;
* ``geometric_perceived``: the same rule and caption, the obstacle named by an image classifier
  trained here on crops of the pipeline's training obstacles, or by a CAM's type head
  (`bila_model.experiments.perceived`): beside ``geometric`` it says what recognition costs;
* ``swept``: the swept-volume rule (`bila_model.experiments.swept`), naming the first obstacle it
  meets by its segmentation id, with the most common major consequence;
* ``mode_prior``: the placement-mode prior, a probability of collision only;
* ``ceiling``: the simulator's own distribution, leave one rollout out (`bila_model.chance.leave_one_out`):
  probabilities and the best caption's facts, no sentence.

What each row forecasts (`bila_model.chance.Forecast`): a caption row, what its caption states as
0/1 (`bila_model.chance.caption_forecast`); the three rules, their own 0/1 decisions for the
collision and the touched obstacles (``geometric``, ``geometric_perceived``: every obstacle under the
map; ``swept``: every obstacle met) and their caption's consequences; the mode prior, the collision
alone; the ceiling, the frequencies. The scores over rollouts are on the episodes with at least 2
accepted noisy rollouts (the ceiling's leave-one-out needs 2), and the output says how many.

The *hard split* (`bila_model.experiments.rules.hard_reasons`) is scored separately: its episodes,
the reasons for each and every row's scores on it are in the JSON under ``hard``.

Everything is deterministic (the oracle's draws seeded by the dataset's seed, the classifier trained
with a fixed seed on CPU), so the same dataset gives the same file on one machine. ``bila-model
base-rates`` writes ``base-rates-PIPELINE-SPLIT.md``, ``.json`` and ``-reliability.png``; the JSON's
``dataset_sha256`` (`bila_sim.DatasetDir.content_sha256`) lets a reader such as the data card check that
the file is of its dataset.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from bila_model.chance import (
    CHANCE_METRICS,
    EXPECTED_METRICS,
    Forecast,
    caption_forecast,
    dataset_futures,
    expected_grounded,
    forecast_scores,
    leave_one_out,
    rollout_truths,
)
from bila_model.experiments.base_rates_markdown import base_rates_markdown
from bila_model.experiments.perceived import cam_type_names, read_crops, train_classifier
from bila_model.experiments.rules import HARD_P, HARD_REASONS, SWEPT_MARGIN, RuleView, hard_reasons, read_rules
from bila_model.experiments.swept import MIN_POINTS, SWEEP_LENGTH
from bila_model.metrics import HEADLINE_METRICS, CaptionScorer, GroundTruth, grounded_scores, stated_facts
from bila_sim import ConfigError, DatasetDir
from bila_sim.data import EpisodeSummary, baseline_captions, blind_choice, load_facts
from bila_sim.facts import TARGET_ID
from bila_sim.files import write_text
from bila_sim.language import MAJOR, codes, primary_object, template_caption

ROWS = ("oracle", "template", "majority", "geometric", "geometric_perceived", "swept", "mode_prior", "ceiling",
        "blind")
"""The base-rate rows, in the order the tables list them."""
CAPTION_ROWS = ("oracle", "template", "majority", "geometric", "geometric_perceived", "swept", "blind")
"""The rows that write a caption (n-gram and grounded scores); the others only forecast."""
ROW_INPUTS = {
    "oracle": "the nominal outcome list and the scene's geometry (the grammar's own caption)",
    "template": "the nominal outcome (true primary obstacle)",
    "majority": "the nominal outcome (true primary obstacle); caption/train's consequences",
    "geometric": "placement map + segmentation ids (true names)",
    "geometric_perceived": "placement map + segmentation masks (regions only); names from {perceiver}",
    "swept": "depth + segmentation ids (true names) + head-camera intrinsics/extrinsics + target's catalogue size "
             "+ planned placement pose and approach",
    "mode_prior": "placement mode (the policy's high/low choice)",
    "ceiling": "the other noisy rollouts of the episode (leave one out)",
    "blind": "caption/train's most common obstacle and consequence",
}
"""What each row reads beyond the target's name (``{perceiver}``: the classifier or the CAM run)."""
HARD = "hard"


def common_consequence(train: Sequence[EpisodeSummary]) -> tuple[str, str]:
    """The most common major consequence in ``train`` as (whose: "target" or "obstacle", kind), counting
    per episode the target's and the primary obstacle's tipping over, falling off and rolling away
    (ties by name; ("target", "tips_over") when none happens)."""
    counts: Counter[tuple[str, str]] = Counter()
    for e in train:
        outcomes = list(e.typed_outcomes)
        primary = primary_object(outcomes, e.names)
        for o in outcomes:
            if o.kind in MAJOR and o.kind != "knocks":
                whose = "target" if o.subject == TARGET_ID else "obstacle" if e.names[o.subject] == primary else ""
                if whose:
                    counts[whose, o.kind] += 1
    return min(counts, key=lambda c: (-counts[c], c)) if counts else ("target", "tips_over")


def base_rate_captions(test: Sequence[EpisodeSummary], train: Sequence[EpisodeSummary], seed: int,
                       named: Mapping[str, Mapping[int, str | None]]) -> dict[str, dict[str, dict[int, str]]]:
    """Language -> row of `CAPTION_ROWS` -> episode index -> caption; ``named[row][k]`` is the obstacle the
    rows ``geometric``, ``geometric_perceived`` and ``swept`` name in episode ``k`` (None: the blind one)."""
    obstacle, _ = blind_choice(train)
    whose, kind = common_consequence(train)
    made = baseline_captions(test, train, seed)
    for lang in codes():
        made[lang]["majority"] = {e.index: template_caption(
            lang, e.target, primary_object(list(e.typed_outcomes), e.names) or obstacle, kind, whose) for e in test}
        for row, names in named.items():
            made[lang][row] = {e.index: template_caption(lang, e.target, names[e.index] or obstacle, kind, whose)
                               for e in test}
    return {lang: {row: made[lang][row] for row in CAPTION_ROWS} for lang in codes()}


def perceived_names(data_dir: str | Path, views: Mapping[int, RuleView], train: str, cam_run: str | Path | None,
                    progress: bool) -> tuple[dict[int, str | None], dict]:
    """The perceived name of the obstacle the overlap rule picks in each episode, and how it was made and how
    often it is right: by a CAM run's type head, or by a `train_classifier` on the crops of the ``train`` part
    (``PIPELINE/train``)."""
    picked = {k: v.overlap_first for k, v in views.items() if v.overlap_first is not None}
    if cam_run is not None:
        names: dict[int, str | None] = {k: None for k in views} | cam_type_names(cam_run, data_dir, picked)
        info: dict = {"source": f"the type head of the CAM run {Path(cam_run).name}"}
    else:
        pipeline, part = train.split("/")
        crops = read_crops(data_dir, dict.fromkeys(DatasetDir(data_dir).splits()[pipeline][part]), progress,
                           "training crops")
        model = train_classifier(crops, progress=progress)
        with_crop = [k for k in picked if views[k].crop is not None]
        said = model.names(np.stack([views[k].crop for k in with_crop])) if with_crop else []
        names = {k: None for k in views} | dict(zip(with_crop, said, strict=True))
        test = read_crops(data_dir, dict.fromkeys(views), progress, "test crops")
        right = sum(a == b for a, b in zip(model.names(test.images), test.names, strict=True)) if test.names else 0
        info = {"source": "an image classifier of obstacle crops (bila_model.experiments.perceived)",
                "train_split": train, "train_crops": len(crops.names), "types": len(model.types),
                "test_crops": len(test.names), "test_accuracy": 100 * right / len(test.names) if test.names else None}
    truth = {k: views[k].names[i] for k, i in picked.items()}
    info["named_right"] = 100 * sum(names[k] == n for k, n in truth.items()) / len(truth) if truth else None
    return names, info


def _forecast(row: str, view: RuleView, caption: Forecast | None) -> Forecast:
    """What ``row`` forecasts of one episode (the module doc), ``caption`` being its caption's statements."""
    if row == "mode_prior":
        return Forecast(float(view.mode == "high"))
    if row in ("geometric", "geometric_perceived"):
        return Forecast(float(bool(view.overlap_touched)), dict.fromkeys(view.overlap_touched, 1.0),
                        caption.consequences)
    if row == "swept":
        return Forecast(float(view.swept.collision), dict.fromkeys(view.swept.met, 1.0), caption.consequences)
    return caption


def _row_scores(row: str, lang: str, episodes: Sequence[EpisodeSummary], captions: Mapping[int, str] | None,
                views: Mapping[int, RuleView], truths: Mapping[int, Sequence[GroundTruth]],
                scorer: CaptionScorer) -> tuple[dict[str, float | None], dict]:
    """Every metric of one row on ``episodes`` (None where it does not apply) and its reliability bins; the
    scores over rollouts on those of ``episodes`` that ``truths`` holds."""
    metrics: dict[str, float | None] = dict.fromkeys(SCORE_KEYS)
    nominal = {e.index: GroundTruth(list(e.typed_outcomes), e.names, e.collision) for e in episodes}
    said = {}
    if captions is not None:
        predictions = {str(e.index): captions[e.index] for e in episodes}
        references = {str(e.index): [t for lg, t in e.captions if lg == lang] for e in episodes}
        metrics.update(scorer.score(predictions, references, lang).corpus)
        grounded = grounded_scores(predictions, {str(k): t for k, t in nominal.items()}, lang)
        metrics.update({f"grounded_{k}": v for k, v in grounded.corpus.items()})
        said = {k: stated_facts(captions[k], lang, t.not_obstacles()) for k, t in nominal.items()}
    forecasts = {} if row == "ceiling" else {
        k: _forecast(row, views[k], caption_forecast(said[k], nominal[k].names) if said else None) for k in nominal}
    if forecasts:
        right = [(f.collision >= 0.5) == nominal[k].collision for k, f in forecasts.items()]
        metrics["nominal_collision"] = 100 * sum(right) / len(right)
    keys = [e.index for e in episodes if e.index in truths]
    if not keys:
        return metrics, {}
    if row == "ceiling":
        made = {k: leave_one_out(truths[k]) for k in keys}
        repeated, stated = {k: m[0] for k, m in made.items()}, {k: m[1] for k, m in made.items()}
    else:
        repeated = {k: [forecasts[k]] * len(truths[k]) for k in keys}
        stated = {k: [said[k]] * len(truths[k]) for k in keys} if said else {}
    chance = forecast_scores(repeated, {k: truths[k] for k in keys})
    metrics.update(chance.corpus)
    if stated:
        metrics.update(expected_grounded(stated, {k: truths[k] for k in keys})[0])
    return metrics, {kind: r.to_dict() for kind, r in chance.reliability.items()}


SCORE_KEYS = (*HEADLINE_METRICS, *(f"grounded_{k}" for k in ("obstacle_p", "obstacle_r", "consequence_p",
                                                               "consequence_r", "parsed")),
              "nominal_collision", *CHANCE_METRICS, *EXPECTED_METRICS)
"""Every metric a row has in the output (None where it does not apply)."""


def _subset_scores(episodes: Sequence[EpisodeSummary], made: Mapping[str, Mapping[str, Mapping[int, str]]],
                   views: Mapping[int, RuleView], truths: Mapping[int, Sequence[GroundTruth]],
                   scorer: CaptionScorer) -> tuple[dict, dict]:
    """(scores, reliability): language -> row -> `_row_scores` of ``episodes``."""
    scores: dict = {}
    curves: dict = {}
    for lang in codes():
        scores[lang], curves[lang] = {}, {}
        for row in ROWS:
            scores[lang][row], curves[lang][row] = _row_scores(row, lang, episodes, made[lang].get(row), views,
                                                               truths, scorer)
    return scores, curves


def _split(data_dir: str | Path, pipeline: str, split: str):
    facts = load_facts(Path(data_dir))
    if pipeline not in facts.splits or split not in facts.splits[pipeline]:
        known = ", ".join(f"{p}/{s}" for p, parts in facts.splits.items() for s in parts)
        raise ConfigError(f"{data_dir} has no split {pipeline}/{split}; choose one of {known}")
    by_index = {e.index: e for e in facts.episodes}
    test = [by_index[k] for k in facts.splits[pipeline][split]]
    if not test:
        raise ConfigError(f"{pipeline}/{split} of {data_dir} is empty; make a bigger dataset")
    return facts, test, [by_index[k] for k in facts.splits["caption"]["train"]]


def base_rates(data_dir: str | Path, pipeline: str = "caption", split: str = "test", progress: bool = True,
               cam_run: str | Path | None = None) -> dict:
    """Every metric of every row of `ROWS` on ``pipeline``/``split`` and on its hard split, per language, with
    what each row reads, the captions of the split's first episode and what the blind and majority rows say.
    ``cam_run``: name the perceived row's obstacles by that CAM's type head instead of training a classifier."""
    facts, test, train = _split(data_dir, pipeline, split)
    views = read_rules(data_dir, [e.index for e in test], progress=progress)
    perceived, perceiver = perceived_names(data_dir, views, f"{pipeline}/train", cam_run, progress)
    named = {"geometric": {k: v.names[v.overlap_first] if v.overlap_first is not None else None
                           for k, v in views.items()},
             "geometric_perceived": perceived,
             "swept": {k: v.names[v.swept.first] if v.swept.first is not None else None for k, v in views.items()}}
    made = base_rate_captions(test, train, facts.manifest["seed"], named)
    futures = dataset_futures(data_dir, [e.index for e in test])
    truths = {e.index: t for e in test if e.index in futures
              and len(t := rollout_truths(futures[e.index], e.names)) >= 2}
    p_collision = {k: sum(t.collision for t in ts) / len(ts) for k, ts in truths.items()}
    why = {e.index: r for e in test if (r := hard_reasons(views[e.index], e.typed_outcomes, p_collision.get(e.index)))}
    hard = [e for e in test if e.index in why]
    obstacle, consequence = blind_choice(train)
    result: dict = {
        "data": str(Path(data_dir).resolve()), "dataset_sha256": DatasetDir(data_dir).content_sha256(),
        "pipeline": pipeline, "split": split, "episodes": len(test), "collisions": sum(e.collision for e in test),
        "blind_obstacle": obstacle, "blind_consequence": consequence,
        "common_consequence": list(common_consequence(train)),
        "rows": {row: {"inputs": ROW_INPUTS[row].format(perceiver=perceiver["source"]),
                       "caption": row in CAPTION_ROWS} for row in ROWS},
        "perceived": perceiver,
        "swept": {"margin_m": SWEPT_MARGIN, "min_points": MIN_POINTS, "sweep_length_m": SWEEP_LENGTH},
        "futures": {"episodes": len(truths), "without": len(test) - len(truths),
                    "rollouts": sum(len(t) for t in truths.values()),
                    "stable": sum(futures[k].stable for k in truths),
                    "uncertain": sum(0 < p < 1 for p in p_collision.values())},
    }
    with CaptionScorer() as scorer:
        result["scores"], result["reliability"] = _subset_scores(test, made, views, truths, scorer)
        result[HARD] = {"p_collision_range": list(HARD_P), "episodes": [e.index for e in hard], "size": len(hard),
                        "collisions": sum(e.collision for e in hard),
                        "futures_episodes": sum(e.index in truths for e in hard),
                        "reasons": {r: sum(r in why[e.index] for e in hard) for r in HARD_REASONS},
                        "why": {str(e.index): why[e.index] for e in hard}, "scores": None, "reliability": None}
        if hard:
            result[HARD]["scores"], result[HARD]["reliability"] = _subset_scores(hard, made, views, truths, scorer)
    result["examples"] = {lang: {row: captions[test[0].index] for row, captions in made[lang].items()}
                          for lang in codes()}
    return result


def write_base_rates(result: dict, out_dir: str | Path) -> Path:
    """``base-rates-PIPELINE-SPLIT.json``, ``.md`` and, when some episode has rollouts, ``-reliability.png``
    (`bila_model.experiments.figures.reliability_figure` of the first language) in ``out_dir``; returns the
    Markdown's path."""
    from bila_model.experiments.figures import reliability_figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = out / f"base-rates-{result['pipeline']}-{result['split']}"
    write_text(stem.with_suffix(".json"), json.dumps(result, indent=1, ensure_ascii=False) + "\n")
    lang = codes()[0]
    figure = stem.parent / f"{stem.name}-reliability.png"
    if result["futures"]["episodes"]:
        reliability_figure(result["reliability"][lang], figure,
                           f"Reliability on {result['pipeline']}/{result['split']} ({result['futures']['episodes']} "
                           f"episodes with rollouts; {lang} captions)")
    else:
        figure.unlink(missing_ok=True)  # not one of another version of the dataset
    path = stem.with_suffix(".md")
    write_text(path, base_rates_markdown(result))
    return path
