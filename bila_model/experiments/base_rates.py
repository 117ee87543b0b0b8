"""Base rates: what captions that learn nothing score, to stand beside every model's numbers.

A model's score means little until it is set against the dumbest thing that scores
well. On one split of a dataset this scores, with the very code that scores the
models (`bila_model.metrics`: the n-gram metrics and the grounded scores):

* ``oracle``, ``template``, ``blind``: the data card's captions
  (`bila_sim.data.baseline_captions`): a fresh grammar caption of the true
  facts (the ceiling), the fixed template with the true target and the true primary
  obstacle, and the template with the true target and what caption/train makes most
  likely (its most common primary obstacle and obstacle consequence);
* ``majority``: the true target and primary obstacle, and the most common major
  consequence of caption/train (`common_consequence`: the target's or the obstacle's
  tipping over, falling off or rolling away): what knowing the obstacle but not its
  fate gives;
* ``geometric``: a rule with no training: the true target, the obstacle whose pixels
  in the head camera's segmentation carry the most of the planned placement's map (the
  blind obstacle where none does), and the most common major consequence.

The captions are deterministic (the oracle's draws are seeded by the dataset's seed),
so the same dataset gives the same file. ``bila-model base-rates`` writes
``base-rates-PIPELINE-SPLIT.md`` and ``.json``; the JSON's ``dataset_sha256``
(`bila_sim.DatasetDir.content_sha256`) lets a reader such as the data card check that
the file is of its dataset.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from tqdm import tqdm

from bila_model.metrics import HEADLINE_METRICS, CaptionScorer, GroundTruth, grounded_scores
from bila_sim import ConfigError, DatasetDir
from bila_sim.data import EpisodeSummary, ShardReader, baseline_captions, blind_choice, load_facts
from bila_sim.facts import TARGET_ID
from bila_sim.files import write_text
from bila_sim.language import MAJOR, codes, primary_object, template_caption

ROWS = ("oracle", "template", "majority", "geometric", "blind")
"""The base-rate captioners, in the order the table lists them."""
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


def overlap_obstacle(placement_map: np.ndarray, segmentation: np.ndarray, obstacles: dict[int, str]) -> str | None:
    """The catalogue name of the obstacle whose pixels carry the most of the placement map
    (``None`` when no obstacle pixel has any): the geometric rule."""
    weight = {i: float(placement_map[segmentation == i].sum()) for i in obstacles}
    best = max(weight, key=lambda i: (weight[i], -i), default=None)
    return None if best is None or weight[best] == 0 else obstacles[best]


def geometric_obstacles(data_dir: str | Path, episodes: Sequence[int], progress: bool = True) -> dict[int, str | None]:
    """`overlap_obstacle` of each episode, from its stored placement map and segmentation."""
    data = DatasetDir(data_dir)
    wanted = set(episodes)
    out: dict[int, str | None] = {}
    bar = tqdm(total=len(wanted), unit="ep", desc="geometric rule", disable=not progress)
    for shard in data.manifest["shards"]:
        with ShardReader(data.path / shard["file"]) as reader:
            for row, k in enumerate(reader.column("index").tolist()):
                if k in wanted:
                    record = reader.record(row)
                    out[k] = overlap_obstacle(record.placement_map, record.segmentation,
                                              {o.id: o.name for o in record.obstacles})
                    bar.update(1)
    bar.close()
    return out


def base_rate_captions(test: Sequence[EpisodeSummary], train: Sequence[EpisodeSummary], seed: int,
                       geometric: dict[int, str | None]) -> dict[str, dict[str, dict[int, str]]]:
    """Language -> row of `ROWS` -> episode index -> caption."""
    obstacle, _ = blind_choice(train)
    whose, kind = common_consequence(train)
    made = baseline_captions(test, train, seed)
    for lang in codes():
        made[lang]["majority"] = {e.index: template_caption(
            lang, e.target, primary_object(list(e.typed_outcomes), e.names) or obstacle, kind, whose) for e in test}
        made[lang]["geometric"] = {e.index: template_caption(lang, e.target, geometric[e.index] or obstacle,
                                                             kind, whose) for e in test}
    return {lang: {row: made[lang][row] for row in ROWS} for lang in codes()}


def base_rates(data_dir: str | Path, pipeline: str = "caption", split: str = "test",
               progress: bool = True) -> dict:
    """Every metric of every base-rate row on ``pipeline``/``split``, per language, with the captions
    of the split's first episode and what the blind and majority rows say."""
    facts = load_facts(Path(data_dir))
    if pipeline not in facts.splits or split not in facts.splits[pipeline]:
        known = ", ".join(f"{p}/{s}" for p, parts in facts.splits.items() for s in parts)
        raise ConfigError(f"{data_dir} has no split {pipeline}/{split}; choose one of {known}")
    by_index = {e.index: e for e in facts.episodes}
    test = [by_index[k] for k in facts.splits[pipeline][split]]
    train = [by_index[k] for k in facts.splits["caption"]["train"]]
    if not test:
        raise ConfigError(f"{pipeline}/{split} of {data_dir} is empty; make a bigger dataset")
    made = base_rate_captions(test, train, facts.manifest["seed"],
                              geometric_obstacles(data_dir, [e.index for e in test], progress))
    truth = {str(e.index): GroundTruth(list(e.typed_outcomes), e.names, e.collision) for e in test}
    obstacle, consequence = blind_choice(train)
    result: dict = {"data": str(Path(data_dir).resolve()),
                    "dataset_sha256": DatasetDir(data_dir).content_sha256(),
                    "pipeline": pipeline, "split": split,
                    "episodes": len(test), "collisions": sum(e.collision for e in test),
                    "blind_obstacle": obstacle, "blind_consequence": consequence,
                    "common_consequence": list(common_consequence(train)), "scores": {}, "examples": {}}
    with CaptionScorer() as scorer:
        for lang in codes():
            references = {str(e.index): [t for lg, t in e.captions if lg == lang] for e in test}
            result["scores"][lang] = {}
            for row, captions in made[lang].items():
                predictions = {str(k): v for k, v in captions.items()}
                ngram = scorer.score(predictions, references, lang)
                grounded = grounded_scores(predictions, truth, lang)
                result["scores"][lang][row] = {**ngram.corpus, **{f"grounded_{k}": v for k, v in
                                                                   grounded.corpus.items()}}
            result["examples"][lang] = {row: captions[test[0].index] for row, captions in made[lang].items()}
    return result


def _cell(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.1f}"


def base_rates_markdown(result: dict) -> str:
    """The base rates as a Markdown page: one table per language, then the example captions."""
    columns = [*HEADLINE_METRICS, "grounded_obstacle_p", "grounded_obstacle_r", "grounded_consequence_p",
               "grounded_consequence_r", "grounded_parsed"]
    lines = [f"# Base rates on {result['pipeline']}/{result['split']} ({result['episodes']} episodes, "
             f"{result['collisions']} colliding)", "",
             "Written by `bila-model base-rates` (`bila_model/experiments/base_rates.py`, where each row is "
             "defined) with the code that scores the models: n-gram metrics x100, grounded scores in %. "
             f"caption/train's most common primary obstacle: {result['blind_obstacle']}; its most common obstacle "
             f"consequence (the blind row's): {result['blind_consequence']}; its most common major consequence "
             "(the majority and geometric rows'): the {} {}.".format(*result["common_consequence"]), ""]
    for lang, rows in result["scores"].items():
        lines += [f"## {lang}", "", "| row | " + " | ".join(c.removeprefix("grounded_") for c in columns) + " |",
                  "|---" * (len(columns) + 1) + "|"]
        lines += [f"| {row} | " + " | ".join(_cell(scores[c]) for c in columns) + " |" for row, scores in rows.items()]
        lines += ["", f"The first episode's captions ({lang}):", ""]
        lines += [f"- {row}: {text}" for row, text in result["examples"][lang].items()]
        lines.append("")
    return "\n".join(lines)


def write_base_rates(result: dict, out_dir: str | Path) -> Path:
    """``base-rates-PIPELINE-SPLIT.json`` and ``.md`` in ``out_dir``; returns the Markdown's path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = out / f"base-rates-{result['pipeline']}-{result['split']}"
    write_text(stem.with_suffix(".json"), json.dumps(result, indent=1, ensure_ascii=False) + "\n")
    path = stem.with_suffix(".md")
    write_text(path, base_rates_markdown(result))
    return path
