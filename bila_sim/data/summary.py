"""A dataset read into summaries, and the captions that learn nothing made from them.

`load_facts` reads the manifest, checks the splits against it and summarises
every shard (`EpisodeSummary`: what an episode is, without its images), once:
the data card (`bila_sim.report.card`) describes a dataset from it, and
bila_model's base rates and CAM report read the same summaries.

The baseline captions (`baseline_captions`) are what a captioner that learns
nothing would say on a test split: the grammar itself (the *oracle*: a fresh
caption of the stored facts, another random draw), a *fixed template* filled with
the true target and the true obstacle, and a *blind* sentence that sees only the
target. They are scored by ``bila-model base-rates`` with the models' own scorer;
the card shows those scores and these captions.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bila_sim.data.futures_files import FuturesReader
from bila_sim.data.schema import FORMAT, FUTURES, MANIFEST, SCHEMA_VERSION, SPLITS
from bila_sim.data.shards import DatasetError, ShardReader, decode_rows, sha256_file, version_error
from bila_sim.episode.futures import Futures
from bila_sim.facts import FIRST_OBSTACLE_ID, STATES, Outcome, Thing
from bila_sim.language import FIXED_CONSEQUENCE, codes, describe, primary_object, template_caption

CARD_SEED_KEY = 9_999
"""Spawn key (with the episode index for the oracle) of the baseline captions' draws (the card's and
the base rates'), distinct from every episode index and from the splits' key."""


@dataclass(frozen=True)
class EpisodeSummary:
    """What the card and the base rates need of one episode (everything but its images)."""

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
    futures: Futures | None = None
    """Its rollouts under the execution noise (`bila_sim.data.futures`); None without."""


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
            episodes += _shard_episodes(reader, _shard_futures(data_dir, entry))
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


def _shard_futures(data_dir: Path, entry: dict) -> list[Futures | None] | None:
    """The futures of a shard's episodes by row (None for one without), or None if the shard has no futures file."""
    path = data_dir / FUTURES / entry["file"]
    if not path.is_file():
        return None
    with FuturesReader(path) as reader:
        if reader.attrs.get("shard_sha256") != entry["sha256"]:
            raise DatasetError(f"{path} was made for other bytes of {entry['file']}: run `bila-sim futures "
                               f"{data_dir}` to remake it")
        return [f if f.rollouts else None for f in reader.all()]


def _shard_episodes(reader: ShardReader, futures: list[Futures | None] | None) -> list[EpisodeSummary]:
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
            outcomes, decode_rows("things", rows), dict(zip(inst["id"], inst["name"], strict=True)),
            futures[row] if futures is not None else None))
    return out


def by_count(counts: Counter) -> list[tuple[str, int]]:
    """Most frequent first, ties by name: a stable order for every count table."""
    return sorted(counts.items(), key=lambda nc: (-nc[1], nc[0]))


# ---------------------------------------------------------------- baseline captions


def oracle_captions(episode: EpisodeSummary, seed: int) -> dict[str, str]:
    """A fresh caption per language from the episode's stored facts (`describe`, one reference each),
    drawn from ``SeedSequence(seed, spawn_key=(CARD_SEED_KEY, index))``, not the generator's draw."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(CARD_SEED_KEY, episode.index)))
    captions = describe(list(episode.typed_outcomes), episode.things, episode.destination,
                        episode.placement_surface, rng, n_refs=1)
    return {lang: next(c.text for c in captions if c.lang == lang) for lang in codes()}


def _obstacle_states(episode: EpisodeSummary) -> set[str]:
    return {o.kind for o in episode.typed_outcomes if o.kind in STATES and o.subject >= FIRST_OBSTACLE_ID}


def blind_choice(train: Sequence[EpisodeSummary]) -> tuple[str, str]:
    """What a captioner that sees only the target would say of ``train``'s episodes: (the most common
    primary obstacle, or "" when none collides; the most common change of state of an obstacle,
    counted once per episode, or "tips_over" when there is none)."""
    primaries = Counter(p for e in train if (p := primary_object(list(e.typed_outcomes), e.names)))
    states = Counter(k for e in train for k in _obstacle_states(e))
    return (by_count(primaries)[0][0] if primaries else "",
            by_count(states)[0][0] if states else FIXED_CONSEQUENCE)


def baseline_captions(test: Sequence[EpisodeSummary], train: Sequence[EpisodeSummary], seed: int
                      ) -> dict[str, dict[str, dict[int, str]]]:
    """Language -> baseline -> episode index -> caption, for the ``test`` episodes:

    * ``oracle``: `oracle_captions` (the grammar's own ceiling: how alike two true captions are);
    * ``template``: the fixed template (`bila_sim.language.template_caption`) with the true target
      and the true primary obstacle (`bila_sim.language.primary_object`; the blind one where nothing
      is hit) and the fixed consequence "tip over";
    * ``blind``: that template with the true target and `blind_choice` of ``train``.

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
        for lang in codes()}
