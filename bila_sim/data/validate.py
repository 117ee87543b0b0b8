"""``bila-sim validate``: is a dataset folder whole, consistent and what its manifest says?

Checks, in order, stopping at the first fault with a `DatasetError` that names
the file (and the episode) at fault: the manifest; every shard's presence,
sha256 and schema; per-episode checksums when a shard's sha256 is wrong (to
name the damaged episode); counts against the manifest; the splits file's
checksum, that split members exist, that the parts of a split do not overlap,
that caption splits hold only collision episodes, and that held-out splits
keep their room or obstacle types out of training.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bila_sim.data.shards import DatasetDir, DatasetError, ShardReader, check_schema, sha256_file
from bila_sim.data.splits import PARTS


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
            first, attempts = shard["first_index"], shard["attempts"]
            if np.any((index < first) | (index >= first + attempts)) or len(set(index.tolist())) != len(index):
                raise DatasetError(f"{shard['file']}: episode indices outside [{first}, {first + attempts}) "
                                   "or duplicated")
            offsets = reader.file["instances/offset"][()]
            names = [n.decode() for n in reader.file["instances/name"][()]]
            roles = [r.decode() for r in reader.file["instances/role"][()]]
            for row, k in enumerate(index.tolist()):
                obstacles = tuple(names[i] for i in range(offsets[row], offsets[row + 1]) if roles[i] == "obstacle")
                infos[k] = (bool(collision[row]), str(room[row]), obstacles)
    if len(infos) != manifest["episodes"]:
        raise DatasetError(f"the shards hold {len(infos)} episodes, the manifest says {manifest['episodes']}")
    if sha256_file(data.path / "splits.json") != manifest["splits_sha256"]:
        raise DatasetError("splits.json: sha256 differs from the manifest; re-run the generate command to rewrite it")
    splits = data.splits()
    _check_splits(splits, infos, manifest["config"]["dataset"])
    return [f"{data.path}: {len(manifest['shards'])} shards, {len(infos)} episodes "
            f"({sum(c for c, _, _ in infos.values())} colliding), checksums and schema valid",
            *(f"split {name}: " + " / ".join(f"{p} {len(parts[p])}" for p in PARTS) + ": consistent"
              for name, parts in splits.items())]


def _check_splits(splits: dict, infos: dict[int, tuple[bool, str, tuple[str, ...]]], options: dict) -> None:
    for name, parts in splits.items():
        seen: set[int] = set()
        for part in PARTS:
            members = set(parts[part])
            if missing := sorted(members - infos.keys())[:3]:
                raise DatasetError(f"splits.json: {name}/{part} names episodes that do not exist: {missing}")
            if overlap := sorted(members & seen)[:3]:
                raise DatasetError(f"splits.json: {name}/{part} shares episodes with another part: {overlap}")
            seen |= members
            if name != "cam" and (safe := [k for k in sorted(members) if not infos[k][0]][:3]):
                raise DatasetError(f"splits.json: {name}/{part} holds episodes without a collision: {safe}")
    room = options["unseen_room"]
    held = set(options["unseen_obstacles"])
    for part in ("train", "val"):
        if any(infos[k][1] == room for k in splits["unseen_room"][part]):
            raise DatasetError(f"splits.json: unseen_room/{part} holds episodes of the held-out room {room}")
        if any(held & set(infos[k][2]) for k in splits["unseen_objects"][part]):
            raise DatasetError(f"splits.json: unseen_objects/{part} holds episodes with held-out obstacles")
    if any(infos[k][1] != room for k in splits["unseen_room"]["test"]):
        raise DatasetError(f"splits.json: unseen_room/test holds episodes of rooms other than {room}")
