"""The data card: a Markdown description of a generated dataset, written from the data alone.

A dataset is only usable by others when they can see what is in it without
opening HDF5 files: how it was made, how big each split is, which rooms,
objects and outcomes it covers, what its captions look like and what it can
not be trusted for. `write_card` reads the dataset's summaries
(`bila_sim.data.load_facts`) and writes that description (plus a few example
pictures, `bila_sim.report.strips`) so that no number in it is typed by hand
and none can drift from the data.

Its caption baselines section shows how much the references say beyond the obvious:
the captions of `bila_sim.data.baseline_captions` (the grammar itself, a fixed
template, a blind sentence) and, given the file ``bila-model base-rates`` writes
for caption/test, their scores. The card does not score them itself: the models'
scorer lives in bila_model, which bila_sim does not import, and one number per
baseline is only had by reading what that scorer wrote. The file is refused unless
it was made from this very dataset (its ``dataset_sha256``).

The card is deterministic: the same dataset (and base-rates file) gives the same bytes (no
timestamps, every table sorted, seeded draws), so a card can be committed and diffed.
"""

from __future__ import annotations

import json
import statistics
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bila_sim.data.schema import MANIFEST, SPLITS
from bila_sim.data.shards import DatasetDir
from bila_sim.data.splits import PARTS, PIPELINES, PROPORTIONS, leaks
from bila_sim.data.summary import (
    CARD_SEED_KEY,
    DatasetFacts,
    EpisodeSummary,
    baseline_captions,
    blind_choice,
    by_count,
    load_facts,
)
from bila_sim.errors import BilaError, MissingDependencyError
from bila_sim.facts import FOREARM_ID, HAND_ID, OUTCOME_KINDS, TARGET_ID
from bila_sim.language import (
    FIXED_CONSEQUENCE,
    codes,
    display_name,
    english_tokens,
    get,
    japanese_tokenizer_name,
    japanese_tokens,
)
from bila_sim.report.card_futures import futures_section
from bila_sim.report.strips import PANEL, PANELS, pick_examples, write_pictures
from bila_sim.world import catalog

EXAMPLE_CAPTIONS = 2
"""Reference captions shown per example episode and language."""
RANDOM_CAPTIONS = 20
"""Captions drawn at random per language for the card (seeded by the dataset's seed)."""
PAPER = ("T. Komatsu, M. Kambara, S. Hatanaka, H. Matsuo, T. Hirakawa, T. Yamashita, H. Fujiyoshi and "
         "K. Sugiura, *Nearest Neighbor Future Captioning: Generating Descriptions for Possible Collisions "
         "in Object Placement Tasks*, Advanced Robotics, 2024 (arXiv:2407.13186)")
BASE_RATES_SPLIT = ("caption", "test")
"""The split whose base rates the card shows (``bila-model base-rates --pipeline caption --split test``)."""
BASE_RATE_METRICS = ("CIDEr-D", "BLEU-4", "METEOR", "ROUGE-L")
"""The scores of a base-rates file the card shows (x100, as the file holds them)."""


@dataclass(frozen=True)
class Tokenizer:
    """How one language's sentences are cut into units for the length and vocabulary counts."""

    description: str
    unit: str
    split: Callable[[str], list[str]]


@dataclass(frozen=True)
class Baselines:
    """The caption baselines of the card: what they say on caption/test, and their scores if given."""

    episodes: int
    obstacle: str
    """The blind caption's obstacle: the most common primary obstacle of caption/train."""
    consequence: str
    """The blind caption's consequence: the most common change of state of an obstacle in caption/train."""
    examples: dict[str, dict[str, str]]
    """Language -> baseline -> its caption for the first test episode."""
    scores: dict[str, dict[str, dict[str, float]]] | None = None
    """Language -> row -> metric -> score (x100), as ``bila-model base-rates`` wrote them; None when not given."""


def write_card(data_dir: Path, out: Path, base_rates: Path | None = None) -> None:
    """Write the data card of the dataset in ``data_dir`` to Markdown file ``out``.

    The example pictures go to the folder ``<out without suffix>_files`` next
    to it. ``base_rates`` is the ``base-rates-caption-test.json`` of
    ``bila-model base-rates`` on this dataset; its scores fill the baselines
    table (without it the card shows the baselines' captions and says how to
    score them). Raises `DatasetError` when ``data_dir`` is not a finished
    dataset and `BilaError` when the folder of ``out`` does not exist or
    ``base_rates`` is missing, unreadable or made from another dataset.
    """
    data_dir, out = Path(data_dir), Path(out)
    if not out.parent.is_dir():
        raise BilaError(f"cannot write {out}: folder {out.parent} does not exist; create it first")
    facts = load_facts(data_dir)
    rates = read_base_rates(Path(base_rates), data_dir) if base_rates is not None else None
    tokenizers = {"en": english_tokenizer(), "ja": japanese_tokenizer()}
    baselines = caption_baselines(facts, caption_scores(rates) if rates is not None else None)
    files = Path(str(out.with_suffix("")) + "_files")
    pictures = write_pictures(data_dir, pick_examples(facts.episodes), files)
    links = [f"{files.name}/{p.name}" for p in pictures]
    text = render_card(facts, links, tokenizers, baselines, rates)
    out.write_text(text, encoding="utf-8")


# ---------------------------------------------------------------- tokenizers


def english_tokenizer() -> Tokenizer:
    """`bila_sim.language.english_tokens`: lower-cased words, punctuation and digits dropped."""
    return Tokenizer("lower-cased, split on non-letters (apostrophes kept inside words)", "tokens",
                     english_tokens)


def japanese_tokenizer() -> Tokenizer:
    """`bila_sim.language.japanese_tokens` (SudachiPy mode C) when installed, else characters, saying so."""
    try:
        name = japanese_tokenizer_name()
    except MissingDependencyError as error:
        return Tokenizer(f"**not tokenized: {error}**; lengths and vocabulary count characters (whitespace "
                         "and punctuation dropped), not words", "characters",
                         lambda text: [c for c in text if c.isalnum()])
    return Tokenizer(name, "tokens", japanese_tokens)


# ---------------------------------------------------------------- baselines


def _base_rates_command(data_dir: Path) -> str:
    pipeline, split = BASE_RATES_SPLIT
    return f"bila-model base-rates --data {data_dir} --pipeline {pipeline} --split {split} --out DIR"


def read_base_rates(path: Path, data_dir: Path) -> dict:
    """The base-rates file ``path`` (what ``bila-model base-rates`` wrote), refused unless it scores
    caption/test of the dataset in ``data_dir`` (its ``dataset_sha256`` is
    `bila_sim.data.DatasetDir.content_sha256` of that dataset)."""
    again = f"re-run `{_base_rates_command(data_dir)}` and give its base-rates-caption-test.json"
    try:
        result = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BilaError(f"--base-rates {path} does not exist; write it: {again}") from None
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as error:
        raise BilaError(f"--base-rates {path} is unreadable ({error}); {again}") from None
    if not isinstance(result, dict) or not isinstance(result.get("scores"), dict):
        raise BilaError(f"--base-rates {path} is not a file of `bila-model base-rates`; {again}")
    if "dataset_sha256" not in result:
        raise BilaError(f"--base-rates {path} does not say which dataset it scores (no dataset_sha256: an older "
                        f"bila-model wrote it); {again}")
    if result["dataset_sha256"] != DatasetDir(data_dir).content_sha256():
        raise BilaError(f"--base-rates {path} scores another dataset than {data_dir} (its dataset_sha256 differs); "
                        f"{again}")
    if not all(isinstance(result.get(key), dict) for key in ("rows", "futures", "hard")):
        raise BilaError(f"--base-rates {path} has no foresight rows (rows, futures, hard: an older bila-model wrote "
                        f"it); {again}")
    if (result.get("pipeline"), result.get("split")) != BASE_RATES_SPLIT:
        raise BilaError(f"--base-rates {path} scores {result.get('pipeline')}/{result.get('split')}, the card shows "
                        f"{'/'.join(BASE_RATES_SPLIT)}; {again}")
    caption_scores(result, f"--base-rates {path}", again)  # scores of the wrong shape are refused now
    return result


def caption_scores(rates: dict, what: str = "the base-rates file", again: str = "re-run `bila-model base-rates`"
                   ) -> dict[str, dict[str, dict[str, float]]]:
    """Language -> caption row -> metric -> score (x100) of a base-rates file (`read_base_rates`); the rows
    that write no caption (a forecast, the ceiling) have no n-gram scores and are left out."""
    def kept(metrics: dict) -> dict[str, float]:
        return {m: float(v) for m, v in metrics.items() if m in BASE_RATE_METRICS and v is not None}

    try:
        return {lang: {row: kept(metrics) for row, metrics in rows.items() if kept(metrics)}
                for lang, rows in rates["scores"].items()}
    except (AttributeError, TypeError, ValueError):
        raise BilaError(f"{what}: its scores are not language -> row -> metric -> number; {again}") from None


def caption_baselines(facts: DatasetFacts, scores: dict[str, dict[str, dict[str, float]]] | None = None
                      ) -> Baselines:
    """The baselines of caption/test (`bila_sim.data.baseline_captions`): what they say of its first
    episode, with ``scores`` (`read_base_rates`) when given."""
    by_index = {e.index: e for e in facts.episodes}
    train = [by_index[i] for i in facts.splits["caption"]["train"]]
    test = [by_index[i] for i in facts.splits["caption"]["test"]]
    obstacle, consequence = blind_choice(train)
    made = baseline_captions(test[:1], train, facts.manifest["seed"]) if test else {}
    examples = {lang: {name: captions[test[0].index] for name, captions in baselines.items()}
                for lang, baselines in made.items()}
    return Baselines(len(test), obstacle, consequence, examples, scores)


# ---------------------------------------------------------------- the Markdown


def render_card(facts: DatasetFacts, pictures: Sequence[str], tokenizers: dict[str, Tokenizer],
                baselines: Baselines, rates: dict | None = None) -> str:
    """The whole card as Markdown text (``rates``: the base-rates file, `read_base_rates`)."""
    sections = [_title(facts), _purpose(), _generation(facts), _sizes(facts), _distributions(facts),
                _outcomes(facts), futures_section(facts, _table, rates), _language(facts, tokenizers),
                _baselines(baselines), _examples(facts), _random_captions(facts), _pictures(pictures),
                _limitations(facts), _license(), _checksum(facts)]
    return "\n".join(line for section in sections for line in [*section, ""]).rstrip("\n") + "\n"


def _table(headers: Sequence[str], rows: Iterable[Sequence[object]]) -> list[str]:
    cells = lambda values: "| " + " | ".join(str(v).replace("|", "\\|") for v in values) + " |"  # noqa: E731
    return [cells(headers), "|" + "|".join("---" for _ in headers) + "|", *(cells(r) for r in rows)]


def _share(part: float, whole: float) -> str:
    return f"{part / whole:.1%}" if whole else "n/a"


def _title(facts: DatasetFacts) -> list[str]:
    n = len(facts.episodes)
    colliding = sum(e.collision for e in facts.episodes)
    return ["# Data card: bila collision-captioning episodes", "",
            f"{n} episodes ({colliding} colliding, {n - colliding} safe) generated by `bila_sim` with seed "
            f"{facts.manifest['seed']}. Every number on this card is computed from the dataset itself "
            "by `bila_sim.report.card.write_card`."]


def _purpose() -> list[str]:
    return ["## Purpose", "",
            "Collision-related *future captioning*: before a robot places the object it holds, say in a "
            "sentence what the placement will do to the objects already there (\"the grasped mug will hit "
            "the vase and knock it off the desk\"). The dataset mimics BILA-caption 2.0, the dataset of "
            f"{PAPER}: a robot hand is about to put a grasped *target* object on a destination (desk, "
            "shelf, ...) crowded with *obstacles*.", "",
            "Each episode holds what the robot sees *before* it acts (head-camera RGB, metric depth and "
            "instance segmentation of the destination, a close-up of the target in the hand, the planned "
            "placement and its collision attention map), what then happened in simulation (contact events "
            "and outcomes), and several reference captions in English and Japanese, each grounded in the "
            "outcomes it states. Models are to be trained to predict the captions from the before-images."]


def _flatten(config: dict, prefix: str = "") -> list[tuple[str, str]]:
    rows: list[tuple[str, str]] = []
    for key, value in sorted(config.items()):
        if isinstance(value, dict):
            rows += _flatten(value, f"{prefix}{key}.")
        else:
            rows.append((f"`{prefix}{key}`", f"`{json.dumps(value)}`"))
    return rows


def _generation(facts: DatasetFacts) -> list[str]:
    m = facts.manifest
    cfg = m["config"]
    lines = ["## How it was generated", "",
             "Command (the number of workers does not change the content; episode *k* draws from "
             "`SeedSequence(seed, spawn_key=(k,))`):", "", "```bash",
             f"bila-sim generate --out DIR --episodes {facts.attempts} --seed {m['seed']} --config config.json",
             "```", "", "with `config.json`:", "", "```json", json.dumps(cfg, indent=1, sort_keys=True), "```",
             "", f"In words: shards of {cfg['dataset']['shard_size']} episode attempts; the placement policy "
             f"scores {cfg['policy']['candidates']} candidate placements with the "
             f"`{cfg['attention']['provider']}` attention provider (sigma {cfg['attention']['sigma']} m) and "
             f"sends a share `risk_mix` = {cfg['policy']['risk_mix']} of placements to high-attention spots "
             f"(softmax temperature {cfg['policy']['temperature']}); the hand approaches at "
             f"{cfg['motion']['approach_speed']} m/s and the scene settles for "
             f"{cfg['motion']['settle_seconds']} s after the retract.", "",
             *_table(("setting", "value"), _flatten(cfg)), ""]
    for provenance, shards in facts.provenance.items():
        versions = json.loads(provenance)
        which = ("every shard" if len(facts.provenance) == 1 else
                 f"{len(shards)} shard(s): " + ", ".join(f"`{s}`" for s in shards))
        lines += [f"Software (shard `provenance` attribute; {which}):", "",
                  *_table(("package", "version"), sorted(versions.items())), ""]
    return lines[:-1]


def _sizes(facts: DatasetFacts) -> list[str]:
    n = len(facts.episodes)
    colliding = sum(e.collision for e in facts.episodes)
    reasons = Counter(reason for _, reason in facts.rejected)
    lines = ["## Sizes and splits", "",
             *_table(("quantity", "value"), [
                 ("episode attempts", facts.attempts), ("episodes written", n),
                 ("colliding episodes", f"{colliding} ({_share(colliding, n)})"),
                 ("safe episodes", f"{n - colliding} ({_share(n - colliding, n)})"),
                 ("rejected attempts", len(facts.rejected)), ("shards", len(facts.manifest["shards"])),
                 ("bytes on disk (shards, manifest, splits)",
                  f"{facts.bytes_on_disk} ({facts.bytes_on_disk / 1e6:.1f} MB)")]), "",
             "Rejected attempts (physics glitches: the attempt is dropped, its index stays unused):", ""]
    if reasons:
        lines += _table(("reason", "attempts", "episode indices"),
                        [(r, c, ", ".join(str(i) for i, why in facts.rejected if why == r))
                         for r, c in by_count(reasons)])
    else:
        lines.append("none.")
    return [*lines, "", *_split_table(facts)]


def _split_table(facts: DatasetFacts) -> list[str]:
    d = facts.manifest["config"]["dataset"]
    held = ", ".join(f"`{o}`" for o in d["unseen_obstacles"])
    about = {"caption": "colliding episodes only (the paper's), stratified by (room, destination); in `cam`",
             "cam": "every episode, stratified by (room, destination, collision)",
             "caption_mixed": "safe and colliding episodes up to the last `caption` one, each in its `cam` part",
             "unseen_room": f"colliding episodes; room `{d['unseen_room']}` is the whole test set; "
                            "in `cam_unseen_room`",
             "cam_unseen_room": f"every episode; room `{d['unseen_room']}` is the whole test set",
             "unseen_objects": f"colliding episodes; test scenes hold one of {held}, no other scene does; "
                               "in `cam_unseen_objects`",
             "cam_unseen_objects": f"every episode; test scenes hold one of {held}, no other scene does"}
    rows = [(f"`{name}`", *(len(parts.get(p, [])) for p in PARTS), sum(len(v) for v in parts.values()),
             about.get(name, ""))
            for name, parts in sorted(facts.splits.items())]
    nesting = [(f"`{caption}`", f"`{cam}`",
                len((set(facts.splits[caption]["val"]) | set(facts.splits[caption]["test"]))
                    & set(facts.splits[cam]["train"])))
               for caption, cam in PIPELINES.items()]
    leaked = leaks(facts.splits)
    return [f"Splits (`{SPLITS}`; proportions {' : '.join(map(str, PROPORTIONS))} as in the paper, exact "
            "totals by largest remainder):", "", *_table(("split", *PARTS, "total", "what"), rows), "",
            "Each captioning split is nested in the CAM split whose model feeds it (`bila_sim.data.splits."
            "PIPELINES`): its train, val and test parts lie in that split's train, val and test parts, so no "
            "captioner is evaluated on an episode its CAM was trained on:", "",
            *_table(("captioning split", "CAM split", "its val and test episodes in the CAM's train part"),
                    nesting), "",
            "Nesting: " + ("every part inside its CAM part." if not leaked else "; ".join(leaked) + ".")]


def _distributions(facts: DatasetFacts) -> list[str]:
    eps = facts.episodes
    ja = {e.name: display_name(e.name, "ja") for e in (*catalog.ROOMS, *catalog.DESTINATIONS, *catalog.OBJECTS)}
    lines = ["## Distributions", ""]
    for title, key in (("Rooms", "room"), ("Destinations", "destination"), ("Targets", "target")):
        lines += [f"{title} (episodes):", "",
                  *_table((key, "Japanese", "episodes", "colliding"),
                          [(f"`{name}`", ja.get(name, ""), count,
                            sum(e.collision for e in eps if getattr(e, key) == name))
                           for name, count in by_count(Counter(getattr(e, key) for e in eps))]), ""]
    held = set(facts.manifest["config"]["dataset"]["unseen_obstacles"])
    placed = Counter(o for e in eps for o in e.obstacles)
    scenes = Counter(o for e in eps for o in set(e.obstacles))
    lines += ["Obstacles (how many were placed, in how many scenes; * held out by `unseen_objects`):", "",
              *_table(("obstacle", "Japanese", "instances", "scenes"),
                      [(f"`{name}`{' *' if name in held else ''}", ja.get(name, ""), count, scenes[name])
                       for name, count in by_count(placed)]), ""]
    return [*lines, *_histograms(eps)]


def _outcomes(facts: DatasetFacts) -> list[str]:
    eps = facts.episodes
    kinds = Counter(k for e in eps for k in e.outcomes)
    episodes = Counter(k for e in eps for k in set(e.outcomes))
    order = [*OUTCOME_KINDS, *sorted(set(kinds) - set(OUTCOME_KINDS))]
    sets = Counter(", ".join(f"`{k}`" for k in order if k in e.outcomes) or "none" for e in eps)
    evidenced = sum(o.evidenced for e in eps for o in e.typed_outcomes)
    caused = sum(o.cause >= 0 for e in eps for o in e.typed_outcomes)
    doubled = sum(len(set(e.obstacles)) < len(e.obstacles) for e in eps)
    return ["## Outcomes", "",
            "Outcome kinds (`outcomes` table, `bila_sim.facts`) and their base rates (share of episodes with "
            "the kind at least once):", "",
            *_table(("kind", "outcomes", "episodes with it", "base rate"),
                    [(f"`{k}`", kinds[k], episodes[k], _share(episodes[k], len(eps))) for k in order]), "",
            f"Of {caused} outcomes with a recorded cause, {evidenced} ({_share(evidenced, caused)}) have the "
            "contact that shows it stored (`evidence`, with its impulse): only those are said with a causal "
            "word (\"so\", ので).", "",
            *_causers(eps), "",
            f"Scenes with two obstacles of one type (`scene.duplicate_share`; their captions must tell the two "
            f"apart): {doubled} of {len(eps)} ({_share(doubled, len(eps))}).", "",
            "Outcome sets (the set of kinds that happened in an episode; base rate = share of episodes):", "",
            *_table(("outcome set", "episodes", "base rate"),
                    [(name, n, _share(n, len(eps))) for name, n in by_count(sets)]), "",
            *_shape_table(eps)]


def _causers(eps: Sequence[EpisodeSummary]) -> list[str]:
    """Who causes the evidenced outcomes: the subject of the causing interaction (the strongest push)."""
    who = {TARGET_ID: "the target", HAND_ID: "the robot's hand", FOREARM_ID: "the robot's forearm"}
    counts: Counter = Counter()
    for e in eps:
        for o in e.typed_outcomes:
            if o.evidenced:
                counts[who.get(e.typed_outcomes[o.cause].subject, "another obstacle")] += 1
    total = sum(counts.values())
    return ["Who causes the evidenced outcomes (the subject of the interaction whose contact pushed hardest, "
            "`bila_sim.episode.events.strongest_cause`):", "",
            *_table(("cause's subject", "outcomes", "share"),
                    [(name, n, _share(n, total)) for name, n in by_count(counts)])]


SUBJECT_SHAPES = {o.name: o.shape for o in catalog.OBJECTS}
"""Catalogue shape of every object (`bila_sim.world.catalog.SHAPES`); hand and forearm have none."""


def _shape_table(eps: Sequence[EpisodeSummary]) -> list[str]:
    counts: Counter = Counter()
    for e in eps:
        for o in e.typed_outcomes:
            counts[SUBJECT_SHAPES.get(e.names.get(o.subject, ""), "(hand, forearm)"), o.kind] += 1
    shapes = [*catalog.SHAPES, *sorted({s for s, _ in counts} - set(catalog.SHAPES))]
    return ["Outcomes per shape of their subject (catalogue `shape`; the hand and forearm have none):", "",
            *_table(("shape", *(f"`{k}`" for k in OUTCOME_KINDS)),
                    [(shape, *(counts[shape, k] for k in OUTCOME_KINDS)) for shape in shapes])]


def _histograms(eps: Sequence[EpisodeSummary]) -> list[str]:
    obstacles = Counter(len(e.obstacles) for e in eps)
    modes = Counter(e.placement_mode for e in eps)
    per_lang = {lang: Counter(sum(1 for lg, _ in e.captions if lg == lang) for e in eps)
                for lang in sorted({lg for e in eps for lg, _ in e.captions})}
    sizes = sorted({n for counts in per_lang.values() for n in counts})
    return ["Obstacles per scene:", "",
            *_table(("obstacles", "episodes"), sorted(obstacles.items())), "",
            "Captions per episode:", "",
            *_table(("captions", *per_lang), [(n, *(c[n] for c in per_lang.values())) for n in sizes]), "",
            "Placement policy draws (`placement_mode`: low or high collision attention):", "",
            *_table(("mode", "episodes", "colliding"),
                    [(f"`{m}`", c, sum(e.collision for e in eps if e.placement_mode == m))
                     for m, c in sorted(modes.items())])]


def language_stats(texts: Sequence[str], tokenizer: Tokenizer) -> dict[str, float]:
    """Caption count, distinct sentences, vocabulary and sentence lengths of one language."""
    lengths, vocabulary = [], set()
    for text in texts:
        units = tokenizer.split(text)
        lengths.append(len(units))
        vocabulary.update(units)
    return {"captions": len(texts), "distinct": len(set(texts)), "vocabulary": len(vocabulary),
            "mean": statistics.fmean(lengths) if lengths else 0.0,
            "median": statistics.median(lengths) if lengths else 0.0, "max": max(lengths, default=0)}


def _language(facts: DatasetFacts, tokenizers: dict[str, Tokenizer]) -> list[str]:
    rows = []
    for lang in sorted({lang for e in facts.episodes for lang, _ in e.captions}):
        tokenizer = tokenizers.get(lang) or english_tokenizer()  # a language without its own: split on letters
        s = language_stats([t for e in facts.episodes for lg, t in e.captions if lg == lang], tokenizer)
        rows.append((lang, s["captions"], s["distinct"], s["vocabulary"], tokenizer.unit, f"{s['mean']:.1f}",
                     f"{s['median']:g}", s["max"], tokenizer.description))
    return ["## Language", "",
            "Captions are future-tense predictions (English \"will ...\", Japanese non-past forms), several "
            "references per episode; sentence length and vocabulary are counted in the unit named:", "",
            *_table(("language", "captions", "distinct sentences", "vocabulary", "unit", "mean length",
                     "median length", "max length", "tokenizer"), rows)]


def _template(lang: str) -> str:
    """The fixed template of `bila_sim.language.template_caption` in ``lang``, its slots left open."""
    templates = get(lang).templates
    return templates.target.format(target="{target}", obstacle="{obstacle}",
                                   consequence=templates.consequences[FIXED_CONSEQUENCE])


def _baselines(b: Baselines) -> list[str]:
    lines = ["## Caption baselines", "",
             f"Captions that learn nothing, on the {b.episodes} episodes of `caption/test` "
             "(`bila_sim.data.baseline_captions`):", "",
             "- *oracle*: a fresh caption from the episode's stored facts (`describe` with another random draw, "
             "its first caption per language): how alike two true captions are;",
             "- *fixed template*: " + " / ".join(f'"{_template(lang)}"' for lang in codes())
             + " with the true target and the true primary obstacle (the one every caption names);",
             f"- *blind*: that template with the true target, the most common primary obstacle of `caption/train` "
             f"(`{b.obstacle}`) and its most common change of state of an obstacle (`{b.consequence}`).", ""]
    if not b.examples:
        return [*lines, "No baselines: the caption test split is empty (or caption/train names no obstacle)."]
    if b.scores is None:
        lines.append("No scores on this card: `bila-model base-rates` scores these captions with the code that "
                     "scores the models (`bila-model base-rates --data DIR --pipeline caption --split test --out "
                     "RESULTS`); write the card with `--base-rates RESULTS/base-rates-caption-test.json` to show "
                     "them here.")
    else:
        rows = []
        for lang, scores in b.scores.items():
            oracle = scores.get("oracle", {}).get("CIDEr-D")
            for name, metrics in scores.items():
                cider = metrics.get("CIDEr-D")
                rows.append((lang, name, *(f"{metrics[m]:.1f}" if m in metrics else "n/a" for m in BASE_RATE_METRICS),
                             _share(cider, oracle) if cider is not None and oracle else "n/a"))
        lines += ["Their scores (x100) as `bila-model base-rates` wrote them (`base-rates-caption-test.json` of "
                  "this dataset), with the code that scores the models, against the stored references; its "
                  "*majority* and *geometric* rows are rules of its own (`bila_model/experiments/base_rates.py`):",
                  "", *_table(("language", "baseline", *BASE_RATE_METRICS, "CIDEr-D / oracle"), rows)]
    lines += ["", "The three captions of the first test episode:", ""]
    for lang, examples in b.examples.items():
        lines += [f"- {lang} {name}: {text}" for name, text in examples.items()]
    return lines


def _random_captions(facts: DatasetFacts) -> list[str]:
    rng = np.random.default_rng(np.random.SeedSequence(facts.manifest["seed"], spawn_key=(CARD_SEED_KEY,)))
    lines = ["## Random captions", "",
             f"{RANDOM_CAPTIONS} captions per language drawn at random (seeded by the dataset's seed) from every "
             "episode's references:", ""]
    for lang in codes():
        pool = [(e.index, text) for e in facts.episodes for lg, text in e.captions if lg == lang]
        chosen = sorted(rng.choice(len(pool), min(RANDOM_CAPTIONS, len(pool)), replace=False).tolist())
        lines += [f"{lang}:", "", *(f"{n}. (episode {pool[k][0]}) {pool[k][1]}" for n, k in enumerate(chosen, 1)),
                  ""]
    return lines[:-1]


def _examples(facts: DatasetFacts) -> list[str]:
    lines = ["## Example captions", ""]
    for e in pick_examples(facts.episodes):
        outcome = ", ".join(f"`{k}`" for k in e.outcomes) or "none"
        lines += [f"Episode {e.index} ({e.destination} in {e.room}, target {e.target}; "
                  f"{'colliding' if e.collision else 'safe'}; outcomes: {outcome}):", ""]
        for lang in codes():
            lines += [f"- {lang}: {text}" for lg, text in e.captions if lg == lang][:EXAMPLE_CAPTIONS]
        lines.append("")
    return lines[:-1]


def _pictures(pictures: Sequence[str]) -> list[str]:
    return ["## Example pictures", "",
            f"Each strip: {PANELS} ({PANEL} px panels, downscaled), then the episode and its first English "
            "caption.", "", *(f"![{Path(p).stem}]({p})" for p in pictures)]


def _limitations(facts: DatasetFacts) -> list[str]:
    cfg = facts.manifest["config"]
    return ["## Known limitations", "",
            "- **Simulated.** Everything is MuJoCo physics and OpenGL rendering (no camera noise, motion "
            "blur or real lighting); contact outcomes depend on the solver settings and MuJoCo version above, "
            "and a different MuJoCo minor version gives different episodes.",
            "- **Procedural assets.** Objects are simple procedural meshes with uniform colours and plausible "
            "but invented masses and friction; rooms and furniture are boxes. Visual and physical variety is "
            "far below that of real homes.",
            "- **Generated captions.** References come from a grammar (`bila_sim.language.grammar`) driven by the "
            "simulated outcomes: they are truthful to the simulation but are not written by people, so "
            "vocabulary and sentence structures are limited (see the distinct-sentence counts above), and "
            "language metrics on this data do not measure agreement with human descriptions.",
            f"- **Geometric attention policy.** Placements are chosen with the `{cfg['attention']['provider']}` "
            "attention map computed from segmentation and depth, not a learned collision-attention model; "
            f"a share `risk_mix` = {cfg['policy']['risk_mix']} is deliberately sent to risky spots, so the "
            "collision rate is a design choice, not a property of any real robot.",
            "- **Kinematic hand.** The hand is a mocap body that moves on its path whatever it meets (it "
            "cannot be pushed back); forces it exerts are not those of a real arm.",
            "- **No travel.** The hand is put at the pre-placement pose directly; the travel there is assumed "
            "collision-free and is not simulated, so collisions on the way are never in the data.",
            "- **One action, one camera.** A single straight approach and release per episode, one head "
            "camera view; occluded obstacles can still be hit and named in captions.",
            "- **Outcome thresholds.** Tipping, falling, rolling and pushing are fixed geometric thresholds "
            "(`bila_sim.episode.events`), so borderline motions are labelled by rule, not by judgement.",
            "- **Rejected attempts.** Attempts whose physics glitched are dropped (see the table above), "
            "which may under-represent the most violent contacts."]


def _license() -> list[str]:
    return ["## License", "",
            "The `bila` code is MIT licensed. This dataset was generated by its user with that code; its "
            "licence is theirs to choose, and CC BY 4.0 is suggested (credit the dataset's maker and cite "
            "the paper above when comparing with it)."]


def _checksum(facts: DatasetFacts) -> list[str]:
    return ["## Checksum", "", f"`{SPLITS}` sha256 (from `{MANIFEST}`): `{facts.manifest['splits_sha256']}`"]
