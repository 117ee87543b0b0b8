"""The data card: a Markdown description of a generated dataset, written from the data alone.

A dataset is only usable by others when they can see what is in it without
opening HDF5 files: how it was made, how big each split is, which rooms,
objects and outcomes it covers, what its captions look like and what it can
not be trusted for. `write_card` reads the manifest, the splits and every
shard, and writes that description (plus a few example pictures) so that no
number in it is typed by hand and none can drift from the data.

It also measures how much the references say beyond the obvious (`caption_baselines`):
on the caption test split, CIDEr-D and BLEU-4 of the grammar itself (the *oracle*: a
fresh caption from the stored facts, another random draw), of a *fixed template* filled
with the true target and the true obstacle, and of a *blind* sentence that sees only the
target. A template that scores near the oracle means references that need no grounding.

The card is deterministic: the same dataset gives the same bytes (no
timestamps, every table sorted, seeded draws), so a card can be committed and diffed.
"""

from __future__ import annotations

import json
import statistics
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from bila_sim.data.schema import FORMAT, MANIFEST, SCHEMA_VERSION, SPLITS
from bila_sim.data.shards import (
    DatasetError,
    EpisodeRecord,
    ShardReader,
    decode_rows,
    sha256_file,
    version_error,
)
from bila_sim.data.splits import PARTS, PIPELINES, PROPORTIONS, leaks
from bila_sim.errors import BilaError, MissingDependencyError
from bila_sim.facts import FIRST_OBSTACLE_ID, OUTCOME_KINDS, STATES, Outcome, Thing
from bila_sim.language import LANGS, describe, display_name, english_tokens, japanese_tokenizer_name, japanese_tokens
from bila_sim.language.parse import primary_object
from bila_sim.viz import colorize_depth, colorize_segmentation, label, write_png
from bila_sim.world import catalog

MAX_PICTURES = 6
PANEL = 112
"""Edge (px) of each picture panel: half the default 224, enough to see the scene, small on disk."""
PANELS = "destination RGB | depth | instance segmentation | target close-up | placement (red) over RGB"
EXAMPLE_CAPTIONS = 2
"""Reference captions shown per example episode and language."""
RANDOM_CAPTIONS = 20
"""Captions drawn at random per language for the card (seeded by the dataset's seed)."""
CARD_SEED_KEY = 9_999
"""Spawn key (with the episode index for the oracle) of the card's draws, distinct from every
episode index and from the splits' key."""
TEMPLATE = {"en": "The {target} being placed will hit the {obstacle} and {consequence}.",
            "ja": "把持している{target}は{obstacle}に当たって{consequence}でしょう。"}
"""The fixed template of the baselines, per language (display names filled in)."""
OBSTACLE_TEMPLATE = {"en": "The {target} being placed will hit the {obstacle}, which will {consequence}.",
                     "ja": "把持している{target}は{obstacle}に当たって、その{obstacle}は{consequence}でしょう。"}
"""`TEMPLATE` with the consequence said of the obstacle (`TEMPLATE` says it of the target)."""
CONSEQUENCES = {"en": {"tips_over": "tip over", "falls_off": "fall off", "rolls": "roll away",
                       "pushed": "slide away"},
                "ja": {"tips_over": "倒れる", "falls_off": "落ちる", "rolls": "転がる", "pushed": "ずれる"}}
"""How the template says each consequence; the fixed template always says ``tips_over``."""
FIXED_CONSEQUENCE = "tips_over"
PAPER = ("T. Komatsu, M. Kambara, S. Hatanaka, H. Matsuo, T. Hirakawa, T. Yamashita, H. Fujiyoshi and "
         "K. Sugiura, *Nearest Neighbor Future Captioning: Generating Descriptions for Possible Collisions "
         "in Object Placement Tasks*, Advanced Robotics, 2024 (arXiv:2407.13186)")


@dataclass(frozen=True)
class EpisodeSummary:
    """What the card needs of one episode (everything but its images)."""

    shard: str
    row: int
    index: int
    collision: bool
    room: str
    destination: str
    target: str
    placement_mode: str
    placement_surface: int
    """The destination board the target was placed on (0 the lowest)."""
    obstacles: tuple[str, ...]
    outcomes: tuple[str, ...]
    captions: tuple[tuple[str, str], ...]
    typed_outcomes: tuple[Outcome, ...]
    things: tuple[Thing, ...]
    names: dict[int, str]
    """Catalogue name of every instance id (what outcome subjects and objects refer to)."""


@dataclass(frozen=True)
class DatasetFacts:
    """Everything the card says, gathered once from the manifest, the splits and the shards."""

    manifest: dict
    splits: dict[str, dict[str, list[int]]]
    episodes: tuple[EpisodeSummary, ...]
    attempts: int
    rejected: tuple[tuple[int, str], ...]
    provenance: dict[str, tuple[str, ...]]
    """Provenance JSON -> the shards that carry it (several after a resume with another install)."""
    bytes_on_disk: int


@dataclass(frozen=True)
class Tokenizer:
    """How one language's sentences are cut into units for the length and vocabulary counts."""

    description: str
    unit: str
    split: Callable[[str], list[str]]


def write_card(data_dir: Path, out: Path) -> None:
    """Write the data card of the dataset in ``data_dir`` to Markdown file ``out``.

    The example pictures go to the folder ``<out without suffix>_files`` next
    to it. Raises `DatasetError` when ``data_dir`` is not a finished dataset
    and `BilaError` when the folder of ``out`` does not exist.
    """
    data_dir, out = Path(data_dir), Path(out)
    if not out.parent.is_dir():
        raise BilaError(f"cannot write {out}: folder {out.parent} does not exist; create it first")
    facts = load_facts(data_dir)
    tokenizers = {"en": english_tokenizer(), "ja": japanese_tokenizer()}
    baselines = caption_baselines(facts, tokenizers)
    files = Path(str(out.with_suffix("")) + "_files")
    pictures = write_pictures(data_dir, pick_examples(facts.episodes), files)
    links = [f"{files.name}/{p.name}" for p in pictures]
    text = render_card(facts, links, tokenizers, baselines)
    out.write_text(text, encoding="utf-8")


# ---------------------------------------------------------------- reading the data


def load_facts(data_dir: Path) -> DatasetFacts:
    """Read the manifest, check the splits against it and summarise every shard."""
    manifest = _read_manifest(data_dir)
    splits_path = data_dir / SPLITS
    if not splits_path.is_file() or sha256_file(splits_path) != manifest.get("splits_sha256"):
        raise DatasetError(f"{splits_path} is missing or does not match the manifest's checksum; "
                           "run `bila-sim generate` again to rewrite the index")
    episodes: list[EpisodeSummary] = []
    rejected: list[tuple[int, str]] = []
    provenance: dict[str, list[str]] = {}
    attempts, size = 0, splits_path.stat().st_size + (data_dir / MANIFEST).stat().st_size
    for entry in manifest["shards"]:
        path = data_dir / entry["file"]
        if not path.is_file():
            raise DatasetError(f"{path} is listed in the manifest but missing; "
                               "run `bila-sim generate` again to rebuild it")
        size += path.stat().st_size
        with ShardReader(path) as reader:
            episodes += _shard_episodes(reader)
            attrs = reader.attrs
        attempts += int(attrs["attempts"])
        rejected += [(int(r["index"]), str(r["reason"])) for r in json.loads(attrs["rejected"])]
        provenance.setdefault(attrs["provenance"], []).append(path.name)
    return DatasetFacts(manifest, json.loads(splits_path.read_text(encoding="utf-8")),
                        tuple(sorted(episodes, key=lambda e: e.index)), attempts, tuple(sorted(rejected)),
                        {k: tuple(v) for k, v in sorted(provenance.items())}, size)


def _read_manifest(data_dir: Path) -> dict:
    path = data_dir / MANIFEST
    if not path.is_file():
        raise DatasetError(f"{data_dir} has no {MANIFEST}: it is not a finished dataset; "
                           f"run `bila-sim generate --out {data_dir}` first")
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise DatasetError(f"{path} is not valid JSON ({error}); run `bila-sim generate` again "
                           "to rewrite it") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT or "shards" not in manifest:
        raise DatasetError(f"{path} is not a bila dataset manifest; run `bila-sim generate` to make one")
    if manifest.get("schema_version") != SCHEMA_VERSION:
        raise version_error(data_dir, manifest.get("schema_version"))
    return manifest


def _shard_episodes(reader: ShardReader) -> list[EpisodeSummary]:
    columns = {name: reader.column(name) for name in
               ("index", "collision", "room", "destination", "target", "placement_mode", "placement_surface")}
    tables = {name: reader.episode_rows(name) for name in ("instances", "outcomes", "captions")}
    out = []
    for row in range(len(reader)):
        rows = {name: per_episode[row] for name, per_episode in tables.items()}
        inst, outcomes = rows["instances"], decode_rows("outcomes", rows)
        out.append(EpisodeSummary(
            reader.path.name, row, int(columns["index"][row]), bool(columns["collision"][row]),
            str(columns["room"][row]), str(columns["destination"][row]), str(columns["target"][row]),
            str(columns["placement_mode"][row]), int(columns["placement_surface"][row]),
            tuple(n for n, r in zip(inst["name"], inst["role"], strict=True) if r == "obstacle"),
            tuple(o.kind for o in outcomes),
            tuple(zip(rows["captions"]["lang"], rows["captions"]["text"], strict=True)),
            outcomes, decode_rows("things", rows), dict(zip(inst["id"], inst["name"], strict=True))))
    return out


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


@dataclass(frozen=True)
class Baselines:
    """The baseline captions' scores on the caption test split (`caption_baselines`)."""

    episodes: int
    obstacle: str
    """The blind caption's obstacle: the most common primary obstacle of caption/train."""
    consequence: str
    """The blind caption's consequence: the most common change of state of an obstacle in caption/train."""
    scores: dict[str, dict[str, tuple[float, float]]]
    """Language -> baseline ("oracle", "template", "blind") -> (CIDEr-D, BLEU-4), x100."""
    examples: dict[str, dict[str, str]]
    """Language -> baseline -> its caption for the first test episode."""


def _scorers():
    """pycocoevalcap's ``Cider`` (CIDEr-D) and ``Bleu`` classes, imported when a card is written."""
    try:
        from pycocoevalcap.bleu.bleu import Bleu
        from pycocoevalcap.cider.cider import Cider
    except ImportError:
        raise MissingDependencyError("the data card's caption baselines need pycocoevalcap: "
                                     "pip install -e '.[model]' (or pip install pycocoevalcap)") from None
    return Cider, Bleu


def score_captions(hypotheses: dict[int, str], references: dict[int, list[str]], tokenizer: Tokenizer
                   ) -> tuple[float, float]:
    """Corpus CIDEr-D and BLEU-4 (x100) of one caption per key against its references, every sentence
    cut by ``tokenizer`` (no Java: pycocoevalcap's scorers get the tokens joined by spaces)."""
    cider, bleu = _scorers()
    cut = lambda text: " ".join(tokenizer.split(text))  # noqa: E731
    gts = {k: [cut(r) for r in refs] for k, refs in references.items()}
    res = {k: [cut(hypotheses[k])] for k in references}
    cider_score, _ = cider().compute_score(gts, res)
    bleu_scores, _ = bleu(4).compute_score(gts, res, verbose=0)
    return 100 * float(cider_score), 100 * float(bleu_scores[3])


def template_caption(lang: str, target: str, obstacle: str, consequence: str = FIXED_CONSEQUENCE,
                     whose: str = "target") -> str:
    """`TEMPLATE` (``consequence`` befalls the target) or, with ``whose="obstacle"``, `OBSTACLE_TEMPLATE`,
    in ``lang``, filled with display names and the phrase for ``consequence``."""
    template = {"target": TEMPLATE, "obstacle": OBSTACLE_TEMPLATE}[whose]
    return template[lang].format(target=display_name(target, lang), obstacle=display_name(obstacle, lang),
                                 consequence=CONSEQUENCES[lang][consequence])


def oracle_captions(episode: EpisodeSummary, seed: int) -> dict[str, str]:
    """A fresh caption per language from the episode's stored facts (`describe`, one reference each),
    drawn from ``SeedSequence(seed, spawn_key=(CARD_SEED_KEY, index))``, not the generator's draw."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(CARD_SEED_KEY, episode.index)))
    captions = describe(list(episode.typed_outcomes), episode.things, episode.destination,
                        episode.placement_surface, rng, n_refs=1)
    return {lang: next(c.text for c in captions if c.lang == lang) for lang in LANGS}


def _obstacle_states(episode: EpisodeSummary) -> set[str]:
    return {o.kind for o in episode.typed_outcomes if o.kind in STATES and o.subject >= FIRST_OBSTACLE_ID}


def blind_choice(train: Sequence[EpisodeSummary]) -> tuple[str, str]:
    """What a captioner that sees only the target would say of ``train``'s episodes: (the most common
    primary obstacle, or "" when none collides; the most common change of state of an obstacle,
    counted once per episode, or "tips_over" when there is none)."""
    primaries = Counter(p for e in train if (p := primary_object(list(e.typed_outcomes), e.names)))
    states = Counter(k for e in train for k in _obstacle_states(e))
    return (_by_count(primaries)[0][0] if primaries else "",
            _by_count(states)[0][0] if states else FIXED_CONSEQUENCE)


def baseline_captions(test: Sequence[EpisodeSummary], train: Sequence[EpisodeSummary], seed: int
                      ) -> dict[str, dict[str, dict[int, str]]]:
    """Language -> baseline -> episode index -> caption, for the ``test`` episodes:

    * ``oracle``: `oracle_captions` (the grammar's own ceiling: how alike two true captions are);
    * ``template``: `TEMPLATE` with the true target and the true primary obstacle
      (`bila_sim.language.parse.primary_object`; the blind one where nothing is hit) and the
      fixed consequence "tip over";
    * ``blind``: `TEMPLATE` with the true target and `blind_choice` of ``train``.

    ``seed`` is the dataset's (the oracle's draws). Empty when ``train`` has no collision."""
    obstacle, consequence = blind_choice(train)
    if not obstacle:
        return {}
    oracle = {e.index: oracle_captions(e, seed) for e in test}
    return {lang: {
        "oracle": {k: captions[lang] for k, captions in oracle.items()},
        "template": {e.index: template_caption(lang, e.target, primary_object(list(e.typed_outcomes), e.names)
                                               or obstacle) for e in test},
        "blind": {e.index: template_caption(lang, e.target, obstacle, consequence) for e in test}}
        for lang in LANGS}


def caption_baselines(facts: DatasetFacts, tokenizers: dict[str, Tokenizer]) -> Baselines:
    """CIDEr-D and BLEU-4 of `baseline_captions` on caption/test against its stored references."""
    by_index = {e.index: e for e in facts.episodes}
    train = [by_index[i] for i in facts.splits["caption"]["train"]]
    test = [by_index[i] for i in facts.splits["caption"]["test"]]
    obstacle, consequence = blind_choice(train)
    made = baseline_captions(test, train, facts.manifest["seed"]) if test else {}
    scores: dict[str, dict[str, tuple[float, float]]] = {}
    examples: dict[str, dict[str, str]] = {}
    for lang, baselines in made.items():
        references = {e.index: [t for lg, t in e.captions if lg == lang] for e in test}
        tokenizer = tokenizers.get(lang) or english_tokenizer()
        scores[lang] = {name: score_captions(captions, references, tokenizer) for name, captions in baselines.items()}
        examples[lang] = {name: captions[test[0].index] for name, captions in baselines.items()}
    return Baselines(len(test), obstacle, consequence, scores, examples)


# ---------------------------------------------------------------- pictures


def pick_examples(episodes: Sequence[EpisodeSummary], count: int = MAX_PICTURES) -> list[EpisodeSummary]:
    """A varied handful: one episode per destination, colliding and safe in turn, then the lowest indices.

    Within a destination the lowest index of the wanted kind is taken, so the
    choice depends on the data only.
    """
    chosen: list[EpisodeSummary] = []
    for k, dest in enumerate(sorted({e.destination for e in episodes})):
        of_dest = [e for e in episodes if e.destination == dest]
        wanted = [e for e in of_dest if e.collision == (k % 2 == 0)] or of_dest
        chosen.append(wanted[0])
    chosen += [e for e in episodes if e not in chosen]
    return sorted(chosen[:count], key=lambda e: e.index)


def write_pictures(data_dir: Path, examples: Sequence[EpisodeSummary], folder: Path) -> list[Path]:
    """Write one strip per example into ``folder``; drops strips of episodes no longer shown."""
    folder.mkdir(exist_ok=True)
    paths = [folder / f"episode-{e.index:06d}.png" for e in examples]
    for stale in sorted(set(folder.glob("episode-*.png")) - set(paths)):
        stale.unlink()
    for example, path in zip(examples, paths, strict=True):
        with ShardReader(data_dir / example.shard) as reader:
            episode = reader.record(example.row)
        write_png(path, episode_strip(episode, example))
    return paths


def episode_strip(episode: EpisodeRecord, record: EpisodeSummary) -> np.ndarray:
    """The five panels of an episode side by side, a title line and its first English caption under them."""
    placed = episode.placement_map[..., None] > 0
    overlay = np.where(placed, 0.4 * episode.rgb + [150, 10, 10], 0.4 * episode.rgb).astype(np.uint8)
    panels = [_shrink(episode.rgb), _shrink(colorize_depth(episode.depth)),
              _shrink(colorize_segmentation(episode.segmentation), cv2.INTER_NEAREST),
              _shrink(episode.target_rgb), _shrink(overlay)]
    strip = np.concatenate(panels, axis=1)
    outcome = ", ".join(sorted(set(record.outcomes))) or "no outcome"
    title = (f"episode {record.index}: {record.destination} in {record.room}, target {record.target}; "
             f"{'colliding' if record.collision else 'safe'} ({outcome})")
    english = next((text for lang, text in record.captions if lang == "en"), "(no English caption)")
    for line in [*_wrap(title, strip.shape[1]), *_wrap(english, strip.shape[1])]:
        strip = label(strip, line)
    return strip


def _shrink(image: np.ndarray, interpolation: int = cv2.INTER_AREA) -> np.ndarray:
    return cv2.resize(image, (PANEL, PANEL), interpolation=interpolation)


def _wrap(text: str, width: int) -> list[str]:
    """``text`` (made ASCII: OpenCV's fonts draw nothing else) in lines that fit ``width`` pixels."""
    words = text.encode("ascii", "replace").decode().split()
    lines: list[str] = []
    for word in words:
        candidate = f"{lines[-1]} {word}" if lines else word
        if lines and _text_width(candidate) <= width - 8:
            lines[-1] = candidate
        else:
            lines.append(word)
    return lines


def _text_width(text: str) -> int:
    (w, _), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)
    return w


# ---------------------------------------------------------------- the Markdown


def render_card(facts: DatasetFacts, pictures: Sequence[str], tokenizers: dict[str, Tokenizer],
                baselines: Baselines) -> str:
    """The whole card as Markdown text."""
    sections = [_title(facts), _purpose(), _generation(facts), _sizes(facts), _distributions(facts),
                _outcomes(facts), _language(facts, tokenizers), _baselines(baselines), _examples(facts),
                _random_captions(facts), _pictures(pictures), _limitations(facts), _license(), _checksum(facts)]
    return "\n".join(line for section in sections for line in [*section, ""]).rstrip("\n") + "\n"


def _table(headers: Sequence[str], rows: Iterable[Sequence[object]]) -> list[str]:
    cells = lambda values: "| " + " | ".join(str(v).replace("|", "\\|") for v in values) + " |"  # noqa: E731
    return [cells(headers), "|" + "|".join("---" for _ in headers) + "|", *(cells(r) for r in rows)]


def _share(part: int, whole: int) -> str:
    return f"{part / whole:.1%}" if whole else "n/a"


def _title(facts: DatasetFacts) -> list[str]:
    n = len(facts.episodes)
    colliding = sum(e.collision for e in facts.episodes)
    return ["# Data card: bila collision-captioning episodes", "",
            f"{n} episodes ({colliding} colliding, {n - colliding} safe) generated by `bila_sim` with seed "
            f"{facts.manifest['seed']}. Every number on this card is computed from the dataset itself "
            "by `bila_sim.data.card.write_card`."]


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
                         for r, c in _by_count(reasons)])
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


def _by_count(counts: Counter) -> list[tuple[str, int]]:
    """Most frequent first, ties by name: a stable order for every count table."""
    return sorted(counts.items(), key=lambda nc: (-nc[1], nc[0]))


def _distributions(facts: DatasetFacts) -> list[str]:
    eps = facts.episodes
    ja = {e.name: e.name_ja for e in (*catalog.ROOMS, *catalog.DESTINATIONS, *catalog.OBJECTS)}
    lines = ["## Distributions", ""]
    for title, key in (("Rooms", "room"), ("Destinations", "destination"), ("Targets", "target")):
        lines += [f"{title} (episodes):", "",
                  *_table((key, "Japanese", "episodes", "colliding"),
                          [(f"`{name}`", ja.get(name, ""), count,
                            sum(e.collision for e in eps if getattr(e, key) == name))
                           for name, count in _by_count(Counter(getattr(e, key) for e in eps))]), ""]
    held = set(facts.manifest["config"]["dataset"]["unseen_obstacles"])
    placed = Counter(o for e in eps for o in e.obstacles)
    scenes = Counter(o for e in eps for o in set(e.obstacles))
    lines += ["Obstacles (how many were placed, in how many scenes; * held out by `unseen_objects`):", "",
              *_table(("obstacle", "Japanese", "instances", "scenes"),
                      [(f"`{name}`{' *' if name in held else ''}", ja.get(name, ""), count, scenes[name])
                       for name, count in _by_count(placed)]), ""]
    return [*lines, *_histograms(eps)]


def _outcomes(facts: DatasetFacts) -> list[str]:
    eps = facts.episodes
    kinds = Counter(k for e in eps for k in e.outcomes)
    episodes = Counter(k for e in eps for k in set(e.outcomes))
    order = [*OUTCOME_KINDS, *sorted(set(kinds) - set(OUTCOME_KINDS))]
    sets = Counter(", ".join(f"`{k}`" for k in order if k in e.outcomes) or "none" for e in eps)
    evidenced = sum(o.evidenced for e in eps for o in e.typed_outcomes)
    caused = sum(o.cause >= 0 for e in eps for o in e.typed_outcomes)
    return ["## Outcomes", "",
            "Outcome kinds (`outcomes` table, `bila_sim.facts`) and their base rates (share of episodes with "
            "the kind at least once):", "",
            *_table(("kind", "outcomes", "episodes with it", "base rate"),
                    [(f"`{k}`", kinds[k], episodes[k], _share(episodes[k], len(eps))) for k in order]), "",
            f"Of {caused} outcomes with a recorded cause, {evidenced} ({_share(evidenced, caused)}) have the "
            "contact that shows it stored (`evidence`, with its impulse): only those are said with a causal "
            "word (\"so\", ので).", "",
            "Outcome sets (the set of kinds that happened in an episode; base rate = share of episodes):", "",
            *_table(("outcome set", "episodes", "base rate"),
                    [(name, n, _share(n, len(eps))) for name, n in _by_count(sets)]), "",
            *_shape_table(eps)]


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


def _baselines(b: Baselines) -> list[str]:
    lines = ["## Caption baselines", "",
             f"CIDEr-D and BLEU-4 (x100, pycocoevalcap's `Cider` and `Bleu`, sentences cut by the tokenizers "
             f"above) on the {b.episodes} episodes of `caption/test`, against their stored references:", "",
             "- *oracle*: a fresh caption from the episode's stored facts (`describe` with another random draw, "
             "its first caption per language): how alike two true captions are;",
             "- *fixed template*: \"" + TEMPLATE["en"].format(target="{target}", obstacle="{obstacle}",
                                                               consequence=CONSEQUENCES["en"][FIXED_CONSEQUENCE])
             + "\" / \"" + TEMPLATE["ja"].format(target="{target}", obstacle="{obstacle}",
                                                consequence=CONSEQUENCES["ja"][FIXED_CONSEQUENCE])
             + "\" with the true target and the true primary obstacle (the one every caption names);",
             f"- *blind*: that template with the true target, the most common primary obstacle of `caption/train` "
             f"(`{b.obstacle}`) and its most common change of state of an obstacle (`{b.consequence}`).", ""]
    if not b.scores:
        return [*lines, "No scores: the caption test split is empty (or caption/train names no obstacle)."]
    rows = []
    for lang, scores in b.scores.items():
        oracle = scores["oracle"][0]
        for name in ("oracle", "template", "blind"):
            cider, bleu = scores[name]
            rows.append((lang, name, f"{cider:.1f}", f"{bleu:.1f}", _share(cider, oracle) if oracle else "n/a"))
    lines += [*_table(("language", "baseline", "CIDEr-D", "BLEU-4", "CIDEr-D / oracle"), rows), "",
              "The three captions of the first test episode:", ""]
    for lang, examples in b.examples.items():
        lines += [f"- {lang} {name}: {text}" for name, text in examples.items()]
    return lines


def _random_captions(facts: DatasetFacts) -> list[str]:
    rng = np.random.default_rng(np.random.SeedSequence(facts.manifest["seed"], spawn_key=(CARD_SEED_KEY,)))
    lines = ["## Random captions", "",
             f"{RANDOM_CAPTIONS} captions per language drawn at random (seeded by the dataset's seed) from every "
             "episode's references:", ""]
    for lang in LANGS:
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
        for lang in ("en", "ja"):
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
