"""``bila-sim validate``: is a dataset folder whole, consistent and what its manifest says?

Checks, in order, stopping at the first fault with a `DatasetError` that names
the file (and the episode) at fault: the manifest (its schema version: a
version-1 folder is refused with one line that says to regenerate it); every
shard's presence, sha256 and schema; per-episode checksums when a shard's
sha256 is wrong (to name the damaged episode); counts against the manifest;
each episode's tables (`check_tables`: outcome causes and evidence, caption
statements and facts, the target's and obstacles' geometry); that every caption
is true (`check_captions`: its text parses back to exactly its facts, and every
fact holds of the episode's outcomes, objects and placement); the splits file's
checksum, that split members exist, that the parts of a split do not overlap,
that the paper's caption splits hold only collision episodes, that held-out
splits keep their room or obstacle types out of training, and that every
captioning split is nested in the CAM split that feeds it (`PIPELINES`); and the
futures, where ``bila-sim futures`` made them (`check_futures`).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from bila_sim.data.futures_files import decode_futures
from bila_sim.data.replay import made_with, rollout_outcomes
from bila_sim.data.schema import FUTURES, MANIFEST, TABLES
from bila_sim.data.shards import (
    THING_ROLES,
    DatasetDir,
    DatasetError,
    ShardReader,
    check_schema,
    content_sha256,
    decode_rows,
    sha256_file,
)
from bila_sim.data.splits import COLLISION_ONLY, PARTS, PIPELINES, leaks
from bila_sim.episode.futures import Futures, FuturesOptions, rollout_noise
from bila_sim.facts import TARGET_ID, is_collision
from bila_sim.language import Caption, codes
from bila_sim.language.parse import CaptionParseError, caption_facts
from bila_sim.language.truth import false_facts


def _damaged_episode(path: Path) -> str:
    """Which episode of a shard with a wrong sha256 is damaged (by per-episode digests)."""
    with ShardReader(path) as reader:
        check_schema(reader)
        index = reader.column("index")
        stored = reader.column("sha256")
        for row in range(len(reader)):
            try:
                digest = reader.encoded(row).digest()
            except (OSError, ValueError, KeyError) as error:
                return f"episode {int(index[row])} (row {row}) cannot be read: {error}"
            if digest != stored[row]:
                return f"episode {int(index[row])} (row {row}) does not match its checksum"
    return "the file's metadata is damaged (every episode's own checksum still matches)"


def validate(data_dir: str | Path) -> list[str]:
    """Validate the dataset in ``data_dir``; returns a short report, raises `DatasetError`."""
    data = DatasetDir(data_dir)
    manifest = data.manifest
    infos: dict[int, tuple[bool, str, tuple[str, ...]]] = {}
    digests: dict[int, str] = {}
    for shard in manifest["shards"]:
        path = data.path / shard["file"]
        if not path.exists():
            raise DatasetError(f"{shard['file']}: missing; re-run the generate command to rebuild it")
        if sha256_file(path) != shard["sha256"]:
            raise DatasetError(f"{shard['file']}: sha256 differs from the manifest: {_damaged_episode(path)}; "
                               "delete the shard and re-run the generate command to rebuild it")
        with ShardReader(path) as reader:
            check_schema(reader)
            if len(reader) != shard["episodes"]:
                raise DatasetError(f"{shard['file']}: {len(reader)} episodes, the manifest says {shard['episodes']}")
            index, collision, room = reader.column("index"), reader.column("collision"), reader.column("room")
            destination, board = reader.column("destination"), reader.column("placement_surface")
            digests.update(zip(index.tolist(), reader.column("sha256").tolist(), strict=True))
            first, attempts = shard["first_index"], shard["attempts"]
            if np.any((index < first) | (index >= first + attempts)) or len(set(index.tolist())) != len(index):
                raise DatasetError(f"{shard['file']}: episode indices outside [{first}, {first + attempts}) "
                                   "or duplicated")
            tables = {table: reader.episode_rows(table) for table in TABLES}
            for row, k in enumerate(index.tolist()):
                rows = {table: per_episode[row] for table, per_episode in tables.items()}
                fault = check_tables(rows) or check_captions(rows, str(destination[row]), int(board[row]))
                if fault:
                    raise DatasetError(f"{shard['file']}: episode {k}: {fault}; regenerate the dataset")
                inst = rows["instances"]
                obstacles = tuple(n for n, r in zip(inst["name"], inst["role"], strict=True) if r == "obstacle")
                infos[k] = (bool(collision[row]), str(room[row]), obstacles)
    if len(infos) != manifest["episodes"]:
        raise DatasetError(f"the shards hold {len(infos)} episodes, the manifest says {manifest['episodes']}")
    splits_bytes = (data.path / "splits.json").read_bytes()
    if hashlib.sha256(splits_bytes).hexdigest() != manifest["splits_sha256"]:
        raise DatasetError("splits.json: sha256 differs from the manifest; re-run the generate command to rewrite it")
    splits = data.splits()
    _check_splits(splits, infos, manifest["config"]["dataset"])
    futures_lines = check_futures(data)
    return [f"{data.path}: {len(manifest['shards'])} shards, {len(infos)} episodes "
            f"({sum(c for c, _, _ in infos.values())} colliding), checksums and schema valid",
            f"content sha256 (episodes and splits, without provenance): {content_sha256(digests, splits_bytes)}",
            *futures_lines,
            *(f"split {name}: " + " / ".join(f"{p} {len(parts[p])}" for p in PARTS) + ": consistent"
              for name, parts in splits.items())]


def check_futures(data: DatasetDir) -> list[str]:
    """Check the futures files against their manifest, their shards and the noise model; the report lines.

    Each file must be the manifest's bytes and belong to its shard's (its rows the shard's episodes); each
    episode's rollouts are numbered 0, 1, ... with the noise `rollout_noise` draws (stored as float32),
    rollout 0 (no noise) has exactly the stored outcome, a rollout's collision flag and the episode's
    probabilities and stability are what its rollouts give, and the manifest's counts are the files'."""
    folder = data.path / FUTURES
    if not folder.exists():
        return [f"futures: none (run `bila-sim futures {data.path}` to simulate the rollouts)"]
    try:
        index = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        raise DatasetError(f"{folder / MANIFEST} is missing or unreadable: the futures run was interrupted; "
                           f"re-run `bila-sim futures {data.path}`") from None
    config = made_with(data)
    options, captions = config.futures, config.dataset.captions_per_episode
    shards = {s["file"]: s for s in data.manifest["shards"]}
    with_futures = noisy = stable = 0
    for entry in index["files"]:
        path = data.path / entry["file"]
        name = Path(entry["file"]).name
        if not path.exists() or sha256_file(path) != entry["sha256"]:
            raise DatasetError(f"{entry['file']}: missing, or its sha256 differs from {FUTURES}/{MANIFEST}; delete it "
                               f"and re-run `bila-sim futures {data.path}`")
        with ShardReader(data.path / name) as shard:
            indices, destination, board = (shard.column(c) for c in ("index", "destination", "placement_surface"))
            indices = indices.tolist()
            tables = {table: shard.episode_rows(table) for table in ("outcomes", "instances")}
        reader = data.futures_reader(name)
        assert reader is not None and name in shards
        with reader:
            stored = reader.stored()
        episodes = [decode_futures(*rows) for rows in stored]
        if [f.index for f in episodes] != indices:
            raise DatasetError(f"{entry['file']}: its rows are not the episodes of {name}; re-run `bila-sim futures`")
        for row, ((scalars, stored_tables), futures) in enumerate(zip(stored, episodes, strict=True)):
            rows = {table: per_episode[row] for table, per_episode in tables.items()}
            fault = (_futures_fault(futures, scalars, stored_tables, rows["outcomes"], data.seed, options)
                     or _hedged_fault(futures, rows, str(destination[row]), int(board[row]), captions))
            if fault:
                raise DatasetError(f"{entry['file']}: episode {futures.index}: {fault}; delete the file and re-run "
                                   f"`bila-sim futures {data.path}`")
            if futures.rollouts:
                with_futures += 1
                noisy += len(futures.rollouts) - 1
                stable += futures.stable
    if (index["episodes"], index["noisy_rollouts"], index["stable"]) != (with_futures, noisy, stable):
        raise DatasetError(f"{FUTURES}/{MANIFEST}: its counts differ from the files'; re-run `bila-sim futures`")
    return [f"futures: {with_futures} episodes, {noisy} noisy rollouts ({options.position_sd * 1000:g} mm, "
            f"{options.yaw_sd:g} degrees, release {options.release_sd * 1000:g} mm); the nominal rollout reproduces "
            f"the stored outcome in all {with_futures}; probabilities, stability and hedged captions true; "
            f"{stable} stable"]


def _hedged_fault(futures: Futures, rows: dict[str, dict[str, list]], destination: str, board: int,
                  per_language: int) -> str | None:
    """The first fault of one episode's hedged references, or None: ``per_language`` per language when it
    has noisy rollouts (none otherwise), each true of the episode and the rollouts' probabilities."""
    wanted = per_language * len(codes()) if futures.noisy else 0
    if len(futures.captions) != wanted:
        return f"it has {len(futures.captions)} hedged captions, {wanted} expected"
    return caption_fault(futures.captions, rows, destination, board, futures.probabilities) if wanted else None


def _futures_fault(futures: Futures, scalars: dict, tables: dict, outcome_rows: dict, seed: int,
                   options: FuturesOptions) -> str | None:
    """The first inconsistency of one episode's stored futures, or None."""
    rollouts = futures.rollouts
    if [r.index for r in rollouts] != list(range(len(rollouts))):
        return "its rollouts are not numbered 0, 1, ..."
    if not rollouts:
        return None
    for r in rollouts:
        drawn = np.float32(rollout_noise(seed, futures.index, r.index, options)).astype(np.float64)
        if not np.array_equal(r.noise, drawn):
            return f"rollout {r.index} stores noise {r.noise.tolist()}, the noise model draws {drawn.tolist()}"
        if not r.ok and r.outcomes:
            return f"rollout {r.index} was rejected ({r.status}) but has outcomes"
    if set(tables["outcomes"]["rollout"]) - {r.index for r in rollouts}:
        return "an outcome names a rollout that is not stored"
    if [bool(c) for c in tables["rollouts"]["collision"]] != [is_collision(r.outcomes) for r in rollouts]:
        return "a rollout's collision flag is not what its outcomes say"
    nominal, stored_outcomes = rollouts[0], decode_rows("outcomes", {"outcomes": outcome_rows})
    if not nominal.ok or rollout_outcomes(nominal.outcomes) != rollout_outcomes(stored_outcomes):
        return "its nominal rollout (0) does not have the stored outcome"
    probs = futures.probabilities
    pr = tables["probabilities"]
    stored = {(k, int(s), int(o)): float(p) for k, s, o, p in zip(pr["kind"], pr["subject"], pr["object"], pr["p"],
                                                                  strict=True)}
    if stored != {key: float(np.float32(p)) for key, p in probs.items()}:
        return "its stored probabilities are not the frequencies of its noisy rollouts"
    if bool(scalars["stable"]) != futures.stable:
        return f"it is stored as {'stable' if scalars['stable'] else 'unstable'}, its rollouts say otherwise"
    return None


def check_tables(rows: dict[str, dict[str, list]]) -> str | None:
    """The first inconsistency among one episode's tables (as `ShardReader.table` gives them), or None.

    Outcome causes index the outcomes; evidence indexes the contact events, and
    the event it names began no later than the outcome and involves its subject,
    with the impulse the outcome stores (no evidence: impulse 0); a caption's
    ``stated`` indexes the outcomes and its ``facts`` are not empty; the target
    and every obstacle have a finite head-camera position and footprint, the target on no
    board (-1, edge distance inf), each obstacle on a board (>= 0, a finite edge
    distance); the other instances have no geometry (NaN, -1, inf).
    """
    ev, oc, caps, inst = rows["events"], rows["outcomes"], rows["captions"], rows["instances"]
    n_events, n_outcomes = len(ev["a"]), len(oc["kind"])
    for k in range(n_outcomes):
        cause, evidence, impulse = oc["cause"][k], oc["evidence"][k], oc["impulse"][k]
        if not -1 <= cause < n_outcomes:
            return f"outcome {k} names cause {cause}, not one of its {n_outcomes} outcomes"
        if evidence == -1:
            if impulse != 0.0:
                return f"outcome {k} has impulse {impulse} but no evidence"
            continue
        if not 0 <= evidence < n_events:
            return f"outcome {k} names evidence {evidence}, not one of its {n_events} contact events"
        if oc["subject"][k] not in (ev["a"][evidence], ev["b"][evidence]) or ev["onset"][evidence] > oc["step"][k]:
            return (f"outcome {k} ({oc['kind'][k]} of instance {oc['subject'][k]} at step {oc['step'][k]}) names "
                    f"evidence {evidence}, a contact of {ev['a'][evidence]} and {ev['b'][evidence]} from step "
                    f"{ev['onset'][evidence]}")
        if impulse != ev["impulse"][evidence]:
            return f"outcome {k} stores impulse {impulse}, its evidence {evidence} has {ev['impulse'][evidence]}"
    for k, (stated, facts) in enumerate(zip(caps["stated"], caps["facts"], strict=True)):
        if not set(stated) <= set(range(n_outcomes)):
            return f"caption {k} states outcomes {list(stated)}, the episode has {n_outcomes}"
        if not facts:
            return f"caption {k} ({caps['text'][k]!r}) has no facts"
    for i, role, position, board, edge, foot in zip(inst["id"], inst["role"], inst["position"], inst["board"],
                                                    inst["edge_distance"], inst["footprint"], strict=True):
        located, placed = (all(math.isfinite(x) for x in values) for values in (position, foot))
        finite = located and placed
        if role not in THING_ROLES:
            if located or placed or board != -1 or edge != math.inf:
                return f"instance {i} ({role}) has a position, board or edge distance; only objects have them"
        elif not finite:
            return f"instance {i} ({role}) has no head-camera position or footprint"
        elif role == "target" and (i != TARGET_ID or board != -1 or edge != math.inf):
            return f"the target (instance {i}) must be instance {TARGET_ID}, on board -1 with edge distance inf"
        elif role == "obstacle" and (board < 0 or not math.isfinite(edge)):
            return f"obstacle {i} is on board {board} with edge distance {edge}; it must stand on a board"
    return None


def check_captions(rows: dict[str, dict[str, list]], destination: str, board: int) -> str | None:
    """The first caption of one episode that is not verifiably true, or None (`caption_fault`)."""
    return caption_fault(decode_rows("captions", rows), rows, destination, board)


def caption_fault(captions: Sequence[Caption], rows: dict[str, dict[str, list]], destination: str, board: int,
                  likelihood: Mapping[tuple[str, int, int], float] | None = None) -> str | None:
    """The first of ``captions`` that is not verifiably true of the episode of ``rows``, or None: its text must
    parse back to exactly its stored facts (`caption_facts`), and each fact must hold of the episode
    (`false_facts`: the outcomes, the head camera's things, the destination and ``board``; with a
    ``likelihood``, a hedged caption's bands too)."""
    outcomes, things = decode_rows("outcomes", rows), decode_rows("things", rows)
    what = "caption" if likelihood is None else "hedged caption"
    for k, caption in enumerate(captions):
        try:
            parsed = caption_facts(caption.text, caption.lang)
        except CaptionParseError as error:
            return f"{what} {k} ({caption.text!r}) does not parse: {error}"
        if parsed != caption.facts:
            return (f"{what} {k} ({caption.text!r}) reads as {sorted(set(parsed) ^ set(caption.facts))} "
                    "differently from its stored facts")
        if wrong := false_facts(caption.facts, outcomes, things, destination, board, likelihood):
            return f"{what} {k} ({caption.text!r}) states what did not happen: {', '.join(wrong)}"
    return None


def _check_splits(splits: dict, infos: dict[int, tuple[bool, str, tuple[str, ...]]], options: dict) -> None:
    for name in (*PIPELINES, *PIPELINES.values()):
        if name not in splits:
            raise DatasetError(f"splits.json has no split {name!r}; re-run the generate command to rewrite it")
    for name, parts in splits.items():
        seen: set[int] = set()
        for part in PARTS:
            members = set(parts[part])
            if missing := sorted(members - infos.keys())[:3]:
                raise DatasetError(f"splits.json: {name}/{part} names episodes that do not exist: {missing}")
            if overlap := sorted(members & seen)[:3]:
                raise DatasetError(f"splits.json: {name}/{part} shares episodes with another part: {overlap}")
            seen |= members
            if name in COLLISION_ONLY and (safe := [k for k in sorted(members) if not infos[k][0]][:3]):
                raise DatasetError(f"splits.json: {name}/{part} holds episodes without a collision: {safe}")
    room = options["unseen_room"]
    held = set(options["unseen_obstacles"])
    for name in ("unseen_room", "cam_unseen_room", "unseen_objects", "cam_unseen_objects"):
        for part in ("train", "val"):
            if "room" in name and any(infos[k][1] == room for k in splits[name][part]):
                raise DatasetError(f"splits.json: {name}/{part} holds episodes of the held-out room {room}")
            if "objects" in name and any(held & set(infos[k][2]) for k in splits[name][part]):
                raise DatasetError(f"splits.json: {name}/{part} holds episodes with held-out obstacles")
        if "room" in name and any(infos[k][1] != room for k in splits[name]["test"]):
            raise DatasetError(f"splits.json: {name}/test holds episodes of rooms other than {room}")
    if leak := leaks(splits):
        raise DatasetError(f"splits.json: {leak[0]} (a captioner would be evaluated on episodes its CAM "
                           "was trained on); re-run the generate command to rewrite it")
