"""Flat per-episode tables in HDF5, the layout shards and futures files share.

A table is a group of equally long columns, one row per item (an instance, an event, a
rollout), and an ``offset`` column: the rows of a file's k-th episode are
``offset[k]:offset[k + 1]``. Column dtypes are names (`bila_sim.data.schema`): numpy
dtypes, with ``str`` (UTF-8), ``vlen_int16`` and ``str_list`` (a JSON array in a string)
stored the way h5py holds them.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from bila_sim.data.schema import SCHEMA_VERSION, decode_str_list, encode_str_list
from bila_sim.errors import DatasetError

_STR = h5py.string_dtype("utf-8")
_VLEN16 = h5py.vlen_dtype(np.int16)


def write_table(group: h5py.Group, columns: dict, per_episode: list[dict[str, list]]) -> None:
    """Write a flat table (`bila_sim.data.schema.TABLES`) of per-episode rows into ``group``, with its offsets."""
    counts = [len(next(iter(rows.values()))) if rows else 0 for rows in per_episode]
    group.create_dataset("offset", data=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
                         track_times=False)
    for name, spec in columns.items():
        dtype, shape = (spec, ()) if isinstance(spec, str) else spec
        values = [v for rows in per_episode for v in rows[name]]
        if dtype == "vlen_int16":
            ds = group.create_dataset(name, (len(values),), dtype=_VLEN16, track_times=False)
            for i, v in enumerate(values):
                ds[i] = np.asarray(v, np.int16)
        elif dtype == "str":
            group.create_dataset(name, data=values, dtype=_STR, track_times=False)
        elif dtype == "str_list":
            group.create_dataset(name, data=[encode_str_list(v) for v in values], dtype=_STR, track_times=False)
        else:
            data = np.array(values, dtype).reshape(len(values), *shape)
            group.create_dataset(name, data=data, track_times=False)


def decode_column(values: np.ndarray, spec) -> list:
    """A table column as read from HDF5, decoded to Python values (`ShardReader.table`)."""
    if spec == "str":
        return [v.decode() if isinstance(v, bytes) else v for v in values]
    if spec == "vlen_int16":
        return [tuple(int(x) for x in v) for v in values]
    if spec == "str_list":
        return [decode_str_list(v.decode() if isinstance(v, bytes) else v) for v in values]
    return values.tolist()


def episode_rows(group: h5py.Group, columns: dict) -> list[dict[str, list]]:
    """Each episode's rows of the table in ``group``, read one column at a time (a few reads per file)."""
    offsets = group["offset"][()]
    decoded = {name: decode_column(group[name][()], spec) for name, spec in columns.items()}
    return [{name: column[offsets[k]:offsets[k + 1]] for name, column in decoded.items()}
            for k in range(len(offsets) - 1)]


def rows_of(group: h5py.Group, columns: dict, row: int) -> dict[str, list]:
    """The rows of the table in ``group`` that belong to the episode at ``row``."""
    lo, hi = (int(x) for x in group["offset"][row:row + 2])
    return {name: decode_column(group[name][lo:hi], spec) for name, spec in columns.items()}


class TableFile:
    """One HDF5 file of per-episode rows (a shard, a futures file), open for reading: a context manager.

    Opening checks its ``format`` attribute and schema version; each kind of file says in its own
    words what to do about a damaged, foreign or outdated one (`unreadable`, `foreign`, `outdated`)."""

    format = ""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self.file = h5py.File(self.path, "r")
        except (OSError, ValueError) as error:
            raise self.unreadable(error) from None
        if self.file.attrs.get("format") != self.format:
            self.close()
            raise self.foreign()
        version = int(self.file.attrs.get("schema_version", -1))
        if version != SCHEMA_VERSION:
            self.close()
            raise self.outdated(version)

    def unreadable(self, error: Exception) -> DatasetError:
        return DatasetError(f"{self.path}: not a readable HDF5 file ({error})")

    def foreign(self) -> DatasetError:
        return DatasetError(f"{self.path}: not a file of format {self.format!r}")

    def outdated(self, version: int) -> DatasetError:
        return DatasetError(f"{self.path} was written with schema version {version}; this bila_sim reads "
                            f"{SCHEMA_VERSION}")

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.file.close()

    def __len__(self) -> int:
        return int(self.file["index"].shape[0])

    @property
    def attrs(self) -> dict:
        return {k: (v.decode() if isinstance(v, bytes) else v) for k, v in self.file.attrs.items()}
