"""A map-style dataset over a bila folder, for PyTorch's ``DataLoader`` (and anything like it).

`EpisodeDataset(root, split, part, fields)` holds the episodes of one part of one split
(or every stored episode) and returns each as a dict of the chosen fields: numpy arrays
and Python scalars, strings and lists, decoded as `bila_sim.EpisodeRecord` decodes them
(depth in metres, attention in [0, 1], typed outcome / instance / event / caption lists).
It never imports torch: a map-style dataset only needs ``__len__`` and ``__getitem__``.

Workers: the object holds paths and row numbers only. Shard files are opened lazily, by
the process that reads them (a process id check), so a ``DataLoader(num_workers=N)``
works under fork, spawn and forkserver alike: pickling it (spawn, forkserver) carries
no open file, and a forked worker never touches the HDF5 handles its parent opened.

Batching: fixed-size fields batch with torch's ``default_collate``; the variable-length
ones (`VARIABLE_FIELDS`) do not, so pass ``collate_fn=bila_sim.data.collate`` (or
``dataset.collate``), which keeps those as per-episode lists. docs/loading.md has the
example.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bila_sim.data.futures_files import FuturesReader
from bila_sim.data.schema import FIXED, IMAGES, SCALARS
from bila_sim.data.shards import DatasetDir, DatasetError, ShardReader
from bila_sim.data.splits import PARTS
from bila_sim.episode.futures import Futures
from bila_sim.errors import ConfigError

IMAGE_FIELDS = tuple(IMAGES)
"""rgb, depth (m, float32, inf: nothing hit), segmentation, target_rgb, target_depth (m),
placement_map (uint8, 255 inside), attention (float32 in [0, 1]): (H, W[, 3]) arrays."""
SCALAR_FIELDS = tuple(SCALARS)
"""index, collision, n_obstacles, steps, release_step, first_hit_step, placement_score,
placement_surface: Python bool / int / float."""
STRING_FIELDS = ("room", "destination", "target", "placement_mode", "model_xml")
ARRAY_FIELDS = tuple(FIXED)
"""placement (x, y, z, yaw), placement_pixel (u, v), head/target intrinsics (3, 3) and
extrinsics (4, 4): fixed-shape arrays."""
VARIABLE_FIELDS = ("initial_qpos", "instances", "things", "events", "outcomes", "captions", "captions_en",
                   "captions_ja", "hedged_captions_en", "hedged_captions_ja", "futures")
"""Fields whose length varies by episode: `InstanceRecord`, `Thing` (target and obstacles),
`ContactEvent`, `Outcome` and `Caption` tuples, the caption texts of one language, the
settled state."""
FUTURE_FIELDS = ("p_collision", "hedged_captions_en", "hedged_captions_ja", "futures")
"""From the futures files (``bila-sim futures``): p(collision) over the noisy rollouts (float, NaN for an
episode without futures), the hedged references of one language (texts; empty without) and the
`bila_sim.episode.futures.Futures` (None without)."""
FIELDS = tuple(dict.fromkeys((*IMAGE_FIELDS, *SCALAR_FIELDS, *STRING_FIELDS, *ARRAY_FIELDS, *VARIABLE_FIELDS,
                              *FUTURE_FIELDS)))
"""Every field an `EpisodeDataset` can return, by the `EpisodeRecord` attribute it matches."""
DEFAULT_FIELDS = ("index", "rgb", "depth", "segmentation", "target_rgb", "collision", "captions_en")

_INHERITED: list[dict[str, ShardReader | FuturesReader | None]] = []
"""Readers a forked process inherited from its parent: kept referenced and never used or
closed in the child (HDF5 handles must not cross a fork)."""


def episode_locations(data: DatasetDir) -> dict[int, tuple[str, int]]:
    """Shard file name and row of every stored episode of ``data``, by episode index."""
    out: dict[int, tuple[str, int]] = {}
    for shard in data.manifest["shards"]:
        with ShardReader(data.path / shard["file"]) as reader:
            for row, index in enumerate(reader.column("index").tolist()):
                out[int(index)] = (shard["file"], row)
    return out


def split_indices(data: DatasetDir, split: str | None, part: str | None) -> list[int]:
    """Episode indices of ``split``/``part`` as splits.json lists them (``split=None``: every
    stored episode, by index); a `ConfigError` naming the valid choices otherwise."""
    if split is None:
        return sorted(i for s in data.manifest["shards"] for i in _shard_indices(data, s["file"]))
    splits = data.splits()
    if split not in splits:
        raise ConfigError(f"unknown split {split!r}; {data.path} has the splits: {', '.join(sorted(splits))} "
                          "(or split=None for every episode)")
    if part not in splits[split]:
        raise ConfigError(f"unknown part {part!r} of split {split!r}; valid parts are: {', '.join(PARTS)}")
    return [int(i) for i in splits[split][part]]


def _shard_indices(data: DatasetDir, file: str) -> list[int]:
    with ShardReader(data.path / file) as reader:
        return [int(i) for i in reader.column("index").tolist()]


def check_fields(fields: Iterable[str]) -> tuple[str, ...]:
    """``fields`` as a tuple, or a `ConfigError` naming the first unknown one and the valid ones."""
    if isinstance(fields, str):
        fields = (fields,)
    fields = tuple(fields)
    for name in fields:
        if name not in FIELDS:
            raise ConfigError(f"unknown field {name!r}; valid fields are: {', '.join(FIELDS)}")
    if not fields:
        raise ConfigError(f"no fields asked for; name at least one of: {', '.join(FIELDS)}")
    return fields


class EpisodeDataset:
    """Episodes of one part of one split of a bila dataset folder, as dicts of ``fields``.

    ``split`` is a key of splits.json (``caption``, ``cam``, ``unseen_room``,
    ``unseen_objects``) and ``part`` one of train / val / test; ``split=None`` takes every
    stored episode by index. Item ``i`` is episode ``dataset.indices[i]``; ``transform``
    (picklable, for worker processes) is applied to each item's dict.
    """

    def __init__(self, root: str | Path, split: str | None = "caption", part: str | None = "train",
                 fields: Sequence[str] = DEFAULT_FIELDS,
                 transform: Callable[[dict[str, Any]], Any] | None = None) -> None:
        self.fields = check_fields(fields)
        data = DatasetDir(root)
        self.root = data.path
        self.split, self.part = split, part
        self.indices = split_indices(data, split, part)
        where = episode_locations(data)
        missing = [i for i in self.indices if i not in where]
        if missing:
            raise DatasetError(f"{data.path}: splits.json lists episodes {missing[:5]} that no shard holds; "
                               f"run `bila-sim validate {data.path}` and regenerate the missing shards")
        self._where = [where[i] for i in self.indices]
        self.transform = transform
        self._data = data
        self._pid: int | None = None
        self._readers: dict[str, ShardReader] = {}
        self._futures: dict[str, FuturesReader | None] = {}

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, i: int) -> Any:
        if not -len(self) <= i < len(self):
            raise IndexError(f"item {i} out of range: this dataset has {len(self)} episodes")
        file, row = self._where[i]
        item = read_fields(self._reader(file), row, [f for f in self.fields if f not in FUTURE_FIELDS])
        if any(f in FUTURE_FIELDS for f in self.fields):
            futures = self._futures_of(file, row)
            values = {"futures": futures, "p_collision": futures.p("collision") if futures else math.nan,
                      **{f"hedged_captions_{lang}": [c.text for c in futures.captions if c.lang == lang] if futures
                         else [] for lang in ("en", "ja")}}
            item = {name: item[name] if name in item else values[name] for name in self.fields}
        return self.transform(item) if self.transform is not None else item

    def _reader(self, file: str) -> ShardReader:
        pid = os.getpid()
        if self._pid != pid:  # first read in this process (a fresh object, or a forked copy)
            if self._readers or self._futures:
                _INHERITED.append({**self._readers, **{f"futures/{k}": v for k, v in self._futures.items()}})
            self._readers, self._futures, self._pid = {}, {}, pid
        reader = self._readers.get(file)
        if reader is None:
            reader = self._readers[file] = ShardReader(self.root / file)
        return reader

    def _futures_of(self, file: str, row: int) -> Futures | None:
        """The futures of the episode at ``row`` of shard ``file`` (None without); `_reader` runs first."""
        if file not in self._futures:
            self._futures[file] = self._data.futures_reader(file)
        reader = self._futures[file]
        futures = reader.episode(row) if reader is not None else None
        return futures if futures is not None and futures.rollouts else None

    def close(self) -> None:
        """Close the shard files this process opened (they reopen on the next read)."""
        if self._pid == os.getpid():
            for reader in [*self._readers.values(), *self._futures.values()]:
                if reader is not None:
                    reader.close()
        self._readers, self._futures, self._pid = {}, {}, None

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_readers"], state["_futures"], state["_pid"] = {}, {}, None  # open files never travel
        return state

    @staticmethod
    def collate(batch: list[dict[str, Any]]) -> dict[str, Any]:
        """`collate` as a method, for ``DataLoader(..., collate_fn=dataset.collate)``."""
        return collate(batch)

    def __repr__(self) -> str:
        where = "every episode" if self.split is None else f"{self.split}/{self.part}"
        return f"EpisodeDataset({str(self.root)!r}, {where}: {len(self)} episodes, fields={list(self.fields)})"


def read_fields(reader: ShardReader, row: int, fields: Sequence[str]) -> dict[str, Any]:
    """The named fields of the episode at ``row`` of a shard, decoded like `EpisodeRecord`
    (`ShardReader.read`: only those fields are read), plus ``captions_en`` / ``captions_ja``."""
    by_lang = [name for name in fields if name in ("captions_en", "captions_ja")]
    stored = [name for name in fields if name not in by_lang]
    decoded = reader.read(row, stored + (["captions"] if by_lang and "captions" not in stored else []))
    for name in by_lang:
        lang = name.rsplit("_", 1)[1]
        decoded[name] = [c.text for c in decoded["captions"] if c.lang == lang]
    return {name: decoded[name] for name in fields}


def collate(batch: list[dict[str, Any]]) -> dict[str, Any]:
    """Batch `EpisodeDataset` items: each variable-length field (`VARIABLE_FIELDS`) becomes a
    list with one entry per episode; the other fields go through torch's ``default_collate``
    (tensors, lists of strings) when torch is loaded, as it is in a ``DataLoader`` and its
    workers, and are stacked as numpy arrays otherwise. This function does not import torch."""
    if not batch:
        return {}
    variable = {name: [item[name] for item in batch] for name in batch[0] if name in VARIABLE_FIELDS}
    fixed = [{k: v for k, v in item.items() if k not in VARIABLE_FIELDS} for item in batch]
    torch_data = sys.modules.get("torch.utils.data")
    if torch_data is not None and fixed[0]:
        out = dict(torch_data.default_collate(fixed))
    else:
        out = {name: (np.stack([item[name] for item in fixed]) if isinstance(fixed[0][name], np.ndarray)
                      else [item[name] for item in fixed] if isinstance(fixed[0][name], str)
                      else np.array([item[name] for item in fixed]))
               for name in fixed[0]}
    out.update(variable)
    return {name: out[name] for name in batch[0]}
