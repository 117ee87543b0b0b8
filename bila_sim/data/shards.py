"""Shards: HDF5 files of episodes, written atomically and read back as typed records.

Shards are written to a temporary name and renamed when complete, so a shard
file that exists is whole. Each episode carries a sha256 over its arrays, so a
damaged file can be traced to the episode at fault. `ShardReader.record` and
`DatasetDir.record` return an `EpisodeRecord`: the one decoding of a stored
episode (depth in metres, outcome and event lists, instances, captions) that
every reader uses. A file or folder of another schema version is refused with one
line that says to regenerate it (`version_error`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from bila_sim.data.futures_files import FuturesReader
from bila_sim.data.schema import (
    FIXED,
    FORMAT,
    FUTURES,
    IMAGES,
    MANIFEST,
    SCALARS,
    SCHEMA_VERSION,
    SPLITS,
    STRINGS,
    TABLES,
    depth_from_mm,
    encode_str_list,
)
from bila_sim.data.tables import TableFile, episode_rows, rows_of, write_table
from bila_sim.episode.futures import Futures
from bila_sim.errors import ConfigError, DatasetError
from bila_sim.facts import ContactEvent, Outcome, Thing
from bila_sim.files import replacing
from bila_sim.language import Caption

_STR = h5py.string_dtype("utf-8")
_VLEN64F = h5py.vlen_dtype(np.float64)


def version_error(where: Path, version: object) -> DatasetError:
    """The one-line refusal of a dataset folder (or a shard in it) of another schema version."""
    folder = where if where.is_dir() else where.parent
    what = "" if where.is_dir() else f" ({where.name})"
    return DatasetError(f"{folder}{what} was written with schema version {version}; this bila_sim reads version "
                        f"{SCHEMA_VERSION}: delete it and regenerate it with `make dataset` (the default preset) "
                        f"or `bila-sim generate --out {folder} ...`")


@dataclass
class EncodedEpisode:
    """One episode as the arrays and rows a shard stores."""

    images: dict[str, np.ndarray]
    scalars: dict[str, object]
    strings: dict[str, str]
    fixed: dict[str, np.ndarray]
    initial_qpos: np.ndarray
    tables: dict[str, dict[str, list]]

    def digest(self) -> str:
        """sha256 over every field as stored (values cast to their schema dtypes first), so
        the digest of an episode read back from a shard equals the one computed when writing."""
        h = hashlib.sha256()

        def add(name: str, data: bytes) -> None:
            h.update(name.encode() + b"\0" + data)

        for name, (dtype, _) in IMAGES.items():
            add(name, np.ascontiguousarray(self.images[name], dtype).tobytes())
        for name, dtype in SCALARS.items():
            add(name, np.asarray(self.scalars[name], dtype).tobytes())
        for name in STRINGS:
            if name != "sha256":
                add(name, self.strings[name].encode())
        for name, (dtype, _) in FIXED.items():
            add(name, np.ascontiguousarray(self.fixed[name], dtype).tobytes())
        add("initial_qpos", np.ascontiguousarray(self.initial_qpos, np.float64).tobytes())
        for table, columns in TABLES.items():
            for name, spec in columns.items():
                values = self.tables[table][name]
                dtype = spec if isinstance(spec, str) else spec[0]
                if dtype == "str":
                    data = "\0".join(values).encode()
                elif dtype == "str_list":
                    data = "\0".join(encode_str_list(v) for v in values).encode()
                elif dtype == "vlen_int16":
                    data = b"|".join(np.asarray(v, np.int16).tobytes() for v in values)
                else:
                    data = np.asarray(values, dtype).tobytes()
                add(f"{table}/{name}", data)
        return h.hexdigest()


def write_shard(path: Path, episodes: list[EncodedEpisode], attrs: dict[str, object],
                image_size: int) -> None:
    """Write ``episodes`` to ``path`` atomically (`bila_sim.files.replacing`)."""
    n = len(episodes)
    with replacing(path) as tmp:
        with h5py.File(tmp, "w", track_order=False) as f:
            for key, value in attrs.items():
                f.attrs[key] = value
            for name, (dtype, channels) in IMAGES.items():
                shape = (n, image_size, image_size) + ((channels,) if channels else ())
                data = np.stack([e.images[name] for e in episodes]) if n else np.zeros(shape, dtype)
                f.create_dataset(name, data=data.astype(dtype, copy=False),
                                 chunks=(1, *shape[1:]) if n else None, compression="gzip",
                                 compression_opts=1, shuffle=True, track_times=False)
            for name, dtype in SCALARS.items():
                f.create_dataset(name, data=np.array([e.scalars[name] for e in episodes], dtype),
                                 track_times=False)
            for name in STRINGS:
                f.create_dataset(name, data=[e.strings[name] for e in episodes], dtype=_STR,
                                 track_times=False)
            for name, (dtype, shape) in FIXED.items():
                data = np.array([e.fixed[name] for e in episodes], dtype).reshape(n, *shape)
                f.create_dataset(name, data=data, track_times=False)
            qpos = f.create_dataset("initial_qpos", (n,), dtype=_VLEN64F, track_times=False)
            for i, e in enumerate(episodes):
                qpos[i] = e.initial_qpos
            for table, columns in TABLES.items():
                write_table(f.create_group(table, track_order=False), columns,
                             [e.tables[table] for e in episodes])


@dataclass(frozen=True)
class InstanceRecord:
    """One labelled instance of a stored scene (its id is its segmentation label)."""

    id: int
    name: str
    role: str
    box: tuple[float, float, float, float] | None
    """Pixel box (x1, y1, x2, y2; x2, y2 exclusive) in the head camera; None when not visible."""
    pixels: int
    position: tuple[float, float, float] | None
    """Bounding-box centre in the head camera frame (m; x right, y down, z forward) of the target
    and the obstacles (`bila_sim.facts.Thing`); None for the destination, hand and forearm."""
    board: int
    """Destination board an obstacle stands on (0 the lowest); -1 for every other instance."""
    edge_distance: float
    """Metres from an obstacle's footprint to the nearest open side of its board's top; inf for the others."""
    footprint: tuple[float, float, float] | None
    """Where the target or an obstacle stands (world x, y in m, yaw in rad); None for the others."""


@dataclass(frozen=True, eq=False)
class EpisodeRecord:
    """One stored episode, decoded once, the same way for every reader.

    Images are as stored except depth, which is in metres (float32, inf where
    nothing was hit) like a live `bila_sim.Observation`; the policy's attention
    is in [0, 1]. Tables become `InstanceRecord`, `ContactEvent`, `Outcome` and
    `Caption` lists; ``things`` are the target's and the obstacles' `Thing`
    geometry (from the instances table), what the grammar describes a scene by, so
    a stored episode can be captioned again:
    ``describe(record.outcomes, record.things, record.destination, record.placement_surface, rng)``.
    """

    index: int
    room: str
    destination: str
    target: str
    collision: bool
    rgb: np.ndarray
    depth: np.ndarray
    segmentation: np.ndarray
    target_rgb: np.ndarray
    target_depth: np.ndarray
    placement_map: np.ndarray
    attention: np.ndarray
    placement: np.ndarray
    """(x, y, z, yaw) of the planned placement, world frame."""
    placement_pixel: np.ndarray
    placement_score: float
    placement_surface: int
    placement_mode: str
    head_intrinsics: np.ndarray
    head_extrinsics: np.ndarray
    target_intrinsics: np.ndarray
    target_extrinsics: np.ndarray
    n_obstacles: int
    steps: int
    release_step: int
    first_hit_step: int
    instances: tuple[InstanceRecord, ...]
    things: tuple[Thing, ...]
    """Target and obstacles, in instance-id order."""
    events: tuple[ContactEvent, ...]
    outcomes: tuple[Outcome, ...]
    captions: tuple[Caption, ...]
    model_xml: str
    initial_qpos: np.ndarray
    futures: Futures | None = None
    """The episode's rollouts under the execution noise (`bila_sim.data.futures`); None where
    ``bila-sim futures`` gave it none. `DatasetDir.record` fills it, from the futures file."""

    @property
    def names(self) -> dict[int, str]:
        """Catalogue name of every instance id (hand and forearm as "hand" and "forearm")."""
        return {i.id: i.name for i in self.instances}

    @property
    def obstacles(self) -> list[InstanceRecord]:
        return [i for i in self.instances if i.role == "obstacle"]

    def texts(self, lang: str) -> list[str]:
        """The reference captions in ``lang``, in stored order."""
        return [c.text for c in self.captions if c.lang == lang]


THING_ROLES = ("target", "obstacle")
"""Roles of the instances that are `Thing` s (what captions describe)."""


def _finite(values) -> tuple[float, ...] | None:
    return tuple(float(x) for x in values) if np.all(np.isfinite(values)) else None


def _instances(inst: dict[str, list]) -> tuple[InstanceRecord, ...]:
    return tuple(
        InstanceRecord(int(i), n, r, _finite(b), int(px), _finite(pos), int(board), float(edge), _finite(foot))
        for i, n, r, b, px, pos, board, edge, foot in zip(inst["id"], inst["name"], inst["role"], inst["box"],
                                                          inst["pixels"], inst["position"], inst["board"],
                                                          inst["edge_distance"], inst["footprint"], strict=True))


def _things(inst: dict[str, list]) -> tuple[Thing, ...]:
    """The `Thing` of every target and obstacle instance (float32 as stored, widened)."""
    return tuple(Thing(i.id, i.name, i.position, i.board, i.edge_distance, i.pixels, i.footprint)
                 for i in _instances(inst) if i.role in THING_ROLES)


def _outcomes(oc: dict[str, list]) -> tuple[Outcome, ...]:
    return tuple(Outcome(k, int(s), int(o), int(st), int(c), int(ev), float(imp), float(sp))
                 for k, s, o, st, c, ev, imp, sp in zip(oc["kind"], oc["subject"], oc["object"], oc["step"],
                                                        oc["cause"], oc["evidence"], oc["impulse"], oc["speed"],
                                                        strict=True))


def _events(ev: dict[str, list]) -> tuple[ContactEvent, ...]:
    return tuple(ContactEvent(int(a), int(b), int(on), int(off), float(f), tuple(float(x) for x in loc), float(imp))
                 for a, b, on, off, f, loc, imp in zip(ev["a"], ev["b"], ev["onset"], ev["offset_step"],
                                                       ev["peak_force"], ev["location"], ev["impulse"], strict=True))


def _captions(caps: dict[str, list]) -> tuple[Caption, ...]:
    return tuple(Caption(lg, text, tuple(stated), tuple(facts))
                 for lg, text, stated, facts in zip(caps["lang"], caps["text"], caps["stated"], caps["facts"],
                                                    strict=True))


RECORD_FIELDS = tuple(f.name for f in dataclasses.fields(EpisodeRecord) if f.name != "futures")
"""The fields of an `EpisodeRecord` a shard holds, each readable alone with `ShardReader.read`."""
_TABLE_DECODERS = {"instances": _instances, "outcomes": _outcomes, "events": _events, "captions": _captions}
_DERIVED = {"things": ("instances", _things)}
"""Record fields decoded from another field's table."""


def decode_rows(name: str, tables: dict[str, dict[str, list]]) -> Any:
    """Record field ``name`` (a table's, or ``things``) decoded from one episode's rows of the tables, as
    `ShardReader.table` or `ShardReader.episode_rows` give them (keyed by table name)."""
    if name in _DERIVED:
        table, decode = _DERIVED[name]
        return decode(tables[table])
    return _TABLE_DECODERS[name](tables[name])


class ShardReader(TableFile):
    """Read access to one shard; episodes are addressed by their row in the shard.

    Use as a context manager, or call `close`. Opening a file that is not a
    complete shard of this schema raises `DatasetError` naming the file.
    """

    format = FORMAT

    def unreadable(self, error: Exception) -> DatasetError:
        return DatasetError(f"{self.path.name}: not a readable HDF5 shard ({error}); it is truncated "
                            "or damaged: delete it and run `bila-sim generate` again to rebuild it")

    def foreign(self) -> DatasetError:
        return DatasetError(f"{self.path.name}: not a bila episode shard")

    def outdated(self, version: int) -> DatasetError:
        return version_error(self.path, version)

    def __enter__(self) -> ShardReader:
        return self

    def column(self, name: str) -> np.ndarray:
        """A whole per-episode column (scalars, strings decoded, or fixed arrays)."""
        data = self.file[name][()]
        if name in STRINGS:
            return np.array([s.decode() if isinstance(s, bytes) else s for s in data], dtype=object)
        return data

    def table(self, table: str, row: int) -> dict[str, list]:
        """Rows of ``table`` belonging to the episode at ``row``."""
        return rows_of(self.file[table], TABLES[table], row)

    def episode_rows(self, table: str) -> list[dict[str, list]]:
        """What `table` gives for each episode of the shard, in row order, read one column at a time (a few
        reads per shard, not per episode), for tools that go over every episode (validation, the data card)."""
        return episode_rows(self.file[table], TABLES[table])

    def record(self, row: int) -> EpisodeRecord:
        """The episode at ``row``, decoded (see `EpisodeRecord`)."""
        return EpisodeRecord(**self.read(row, RECORD_FIELDS))

    def read(self, row: int, names: Iterable[str]) -> dict[str, Any]:
        """The named `RECORD_FIELDS` of the episode at ``row``, decoded as in `EpisodeRecord`; only
        those are read (an image not asked for is never decompressed)."""
        if not 0 <= row < len(self):
            raise DatasetError(f"{self.path.name}: no episode row {row} (it has {len(self)})")
        f, out = self.file, {}
        tables: dict[str, dict[str, list]] = {}  # each table read once (instances give two fields)
        for name in names:
            if name in _TABLE_DECODERS or name in _DERIVED:
                table = _DERIVED[name][0] if name in _DERIVED else name
                if table not in tables:
                    tables[table] = self.table(table, row)
                out[name] = decode_rows(name, tables)
            elif name in ("depth", "target_depth"):
                out[name] = depth_from_mm(f[name][row])
            elif name == "attention":
                out[name] = f[name][row].astype(np.float32) / 255.0
            elif name in SCALARS:
                out[name] = f[name][row].item()
            elif name in STRINGS:
                value = f[name][row]
                out[name] = value.decode() if isinstance(value, bytes) else value
            elif name == "initial_qpos":
                out[name] = np.asarray(f[name][row])
            elif name in IMAGES or name in FIXED:
                out[name] = f[name][row]
            else:
                raise DatasetError(f"{name!r} is not a stored episode field; fields are: {', '.join(RECORD_FIELDS)}")
        return out

    def outcomes(self, row: int) -> tuple[Outcome, ...]:
        """The outcomes of the episode at ``row`` alone (no images read: fast over a whole split)."""
        return self.read(row, ["outcomes"])["outcomes"]

    def instances(self, row: int) -> tuple[InstanceRecord, ...]:
        """The instances of the episode at ``row`` alone (no images read)."""
        return self.read(row, ["instances"])["instances"]

    def _fields(self, row: int) -> dict:
        """Every field of the episode at ``row`` as stored (images as arrays, tables as column lists)."""
        if not 0 <= row < len(self):
            raise DatasetError(f"{self.path.name}: no episode row {row} (it has {len(self)})")
        out: dict = {name: self.file[name][row] for name in (*IMAGES, *FIXED)}
        for name in SCALARS:
            out[name] = self.file[name][row].item()
        for name in STRINGS:
            value = self.file[name][row]
            out[name] = value.decode() if isinstance(value, bytes) else value
        out["initial_qpos"] = np.asarray(self.file["initial_qpos"][row])
        for table in TABLES:
            out[table] = self.table(table, row)
        return out

    def encoded(self, row: int) -> EncodedEpisode:
        """The episode at ``row`` in the form it was written (to recompute its digest)."""
        e = self._fields(row)
        return EncodedEpisode(
            images={name: e[name] for name in IMAGES}, scalars={name: e[name] for name in SCALARS},
            strings={name: e[name] for name in STRINGS}, fixed={name: e[name] for name in FIXED},
            initial_qpos=e["initial_qpos"], tables={t: e[t] for t in TABLES})


def check_schema(reader: ShardReader) -> None:
    """Raise `DatasetError` naming the first missing or malformed field of a shard."""
    f, n = reader.file, len(reader)
    expected = {**{k: np.dtype(v[0]) for k, v in IMAGES.items()}, **{k: np.dtype(v) for k, v in SCALARS.items()},
                **{k: np.dtype(v[0]) for k, v in FIXED.items()}}
    for name, dtype in expected.items():
        if name not in f:
            raise DatasetError(f"{reader.path.name}: missing field {name!r}")
        if f[name].dtype != dtype or f[name].shape[0] != n:
            raise DatasetError(f"{reader.path.name}: field {name!r} is {f[name].dtype}{f[name].shape}, "
                               f"expected {dtype} with {n} rows")
    for name in (*STRINGS, "initial_qpos"):
        if name not in f or f[name].shape != (n,):
            raise DatasetError(f"{reader.path.name}: missing or malformed field {name!r}")
    for table, columns in TABLES.items():
        for name in ("offset", *columns):
            if f"{table}/{name}" not in f:
                raise DatasetError(f"{reader.path.name}: missing field {table}/{name}")
        if f[f"{table}/offset"].shape != (n + 1,):
            raise DatasetError(f"{reader.path.name}: {table}/offset has {f[f'{table}/offset'].shape[0]} "
                               f"entries, expected {n + 1}")


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def content_sha256(episode_digests: dict[int, str], splits: bytes) -> str:
    """One sha256 of what a dataset holds: every episode's digest in index order, then the bytes of
    ``splits.json``. Unlike the shards' own sha256, it leaves out the provenance (git revision,
    versions) and the sharding, so the same seed and configuration give the same value on any
    machine and at any commit that generates the same episodes (docs/reproducibility.md)."""
    h = hashlib.sha256()
    for k in sorted(episode_digests):
        h.update(f"{k} {episode_digests[k]}\n".encode())
    h.update(splits)
    return h.hexdigest()


class DatasetDir:
    """A generated dataset folder: its manifest, splits and shards, episodes by index."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        manifest = self.path / MANIFEST
        if not self.path.is_dir():
            raise DatasetError(f"{self.path} is not a folder; give the folder `bila-sim generate --out` wrote")
        try:
            self.manifest = json.loads(manifest.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise DatasetError(f"{self.path} has no {MANIFEST}: run `bila-sim generate --out {self.path}` "
                               "(again, if it was interrupted) to finish it") from None
        except (OSError, json.JSONDecodeError) as error:
            raise DatasetError(f"{manifest} is unreadable ({error}); re-run the generate command") from None
        if self.manifest.get("format") != FORMAT:
            raise DatasetError(f"{manifest} is not a bila dataset manifest; run `bila-sim generate` to make one")
        if self.manifest.get("schema_version") != SCHEMA_VERSION:
            raise version_error(self.path, self.manifest.get("schema_version"))

    @property
    def seed(self) -> int:
        return int(self.manifest["seed"])

    def splits(self) -> dict[str, dict[str, list[int]]]:
        try:
            return json.loads((self.path / SPLITS).read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as error:
            raise DatasetError(f"{self.path / SPLITS} is missing or unreadable ({error}); "
                               "re-run the generate command to rewrite it") from None

    def select(self, selection: str, option: str = "--split") -> set[int]:
        """The episodes of split ``NAME`` or of its part ``NAME/PART`` (e.g. ``cam/test``); a `ConfigError`
        naming the valid choices (as command-line ``option``) otherwise."""
        splits = self.splits()
        name, _, part = selection.partition("/")
        if name not in splits or (part and part not in splits[name]):
            valid = [f"{n}/{p}" for n, parts in splits.items() for p in parts]
            raise ConfigError(f"{option} {selection!r} is not a split of {self.path}, and no such split part is "
                              f"either; valid ones are: {', '.join([*splits, *valid])}")
        return {int(k) for p, ks in splits[name].items() if not part or p == part for k in ks}

    def episode_digests(self) -> dict[int, str]:
        """Every stored episode's sha256 (`EncodedEpisode.digest`), by episode index."""
        out: dict[int, str] = {}
        for shard in self.manifest["shards"]:
            with ShardReader(self.path / shard["file"]) as reader:
                out.update(zip(reader.column("index").tolist(), reader.column("sha256").tolist(), strict=True))
        return out

    def content_sha256(self) -> str:
        """`content_sha256` of this dataset's episodes and ``splits.json``."""
        return content_sha256(self.episode_digests(), (self.path / SPLITS).read_bytes())

    def locate(self, index: int) -> tuple[Path, int]:
        """The shard and row of episode ``index``; a clear error if it does not exist."""
        for shard in self.manifest["shards"]:
            first, attempts = shard["first_index"], shard["attempts"]
            if first <= index < first + attempts:
                path = self.path / shard["file"]
                with ShardReader(path) as reader:
                    rows = np.flatnonzero(reader.column("index") == index)
                    if len(rows):
                        return path, int(rows[0])
                    rejected = {r["index"]: r["reason"] for r in json.loads(reader.attrs["rejected"])}
                raise DatasetError(f"episode {index} was rejected during generation "
                                   f"({rejected.get(index, 'unknown reason')}); pick another episode")
        last = max((s["first_index"] + s["attempts"] for s in self.manifest["shards"]), default=0)
        raise DatasetError(f"episode {index} is out of range: this dataset has episodes 0 to {last - 1}")

    def record(self, index: int) -> EpisodeRecord:
        """Stored episode ``index``, decoded (see `EpisodeRecord`), with its futures."""
        path, row = self.locate(index)
        with ShardReader(path) as reader:
            record = reader.record(row)
        return dataclasses.replace(record, futures=self._futures_at(path, row))

    def read_episodes(self, indices: Iterable[int], names: Sequence[str]) -> Iterator[tuple[int, dict[str, Any]]]:
        """(index, the named `RECORD_FIELDS` decoded as in `EpisodeRecord`) of each episode of ``indices``
        that the shards hold, in the shards' order, reading only those fields (`ShardReader.read`)."""
        wanted = set(indices)
        for shard in self.manifest["shards"]:
            with ShardReader(self.path / shard["file"]) as reader:
                for row, k in enumerate(reader.column("index").tolist()):
                    if k in wanted:
                        yield k, reader.read(row, names)

    def futures(self, index: int) -> Futures | None:
        """Episode ``index``'s futures (`bila_sim.episode.futures.Futures`); None if it has none."""
        return self._futures_at(*self.locate(index))

    def futures_reader(self, shard: str) -> FuturesReader | None:
        """The futures file of shard file ``shard``, checked to belong to its bytes; None if there is none."""
        path = self.path / FUTURES / shard
        if not path.exists():
            return None
        reader = FuturesReader(path)
        expected = next(s["sha256"] for s in self.manifest["shards"] if s["file"] == shard)
        if reader.attrs.get("shard_sha256") != expected:
            reader.close()
            raise DatasetError(f"{path} was made for other bytes of {shard}: run `bila-sim futures {self.path}` "
                               "to remake it")
        return reader

    def _futures_at(self, path: Path, row: int) -> Futures | None:
        reader = self.futures_reader(path.name)
        if reader is None:
            return None
        with reader:
            futures = reader.episode(row)
        return futures if futures.rollouts else None
