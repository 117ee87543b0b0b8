"""The futures files' format: one HDF5 file per shard, the rollouts of its episodes in its rows.

`write_futures` writes what `encode_futures` gives for each episode (`bila_sim.data.schema.FUTURE_TABLES`),
through `bila_sim.files.replacing`; `FuturesReader` reads it back as `bila_sim.episode.futures.Futures`.
The stored outcomes of a rollout keep what decides its facts and its replay (kind, instances, step,
cause, evidence), not the impulses and speeds that only the captions of the nominal one need.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from bila_sim.data.schema import FUTURE_SCALARS, FUTURE_TABLES, FUTURES_FORMAT, SCHEMA_VERSION
from bila_sim.data.tables import TableFile, episode_rows, rows_of, write_table
from bila_sim.episode.futures import Futures, Rollout
from bila_sim.errors import DatasetError
from bila_sim.facts import Outcome, is_collision
from bila_sim.files import replacing
from bila_sim.language import Caption


def encode_futures(futures: Futures) -> tuple[dict[str, object], dict[str, dict[str, list]]]:
    """The scalars and table rows a futures file stores for one episode."""
    rollouts = {"rollout": [], "noise": [], "status": [], "collision": [], "steps": []}
    outcomes = {name: [] for name in FUTURE_TABLES["outcomes"]}
    for r in futures.rollouts:
        rollouts["rollout"].append(r.index)
        rollouts["noise"].append(list(r.noise))
        rollouts["status"].append(r.status)
        rollouts["collision"].append(is_collision(r.outcomes))
        rollouts["steps"].append(r.steps)
        for o in r.outcomes:
            for name, value in (("rollout", r.index), ("kind", o.kind), ("subject", o.subject), ("object", o.object),
                                ("step", o.step), ("cause", o.cause), ("evidence", o.evidence)):
                outcomes[name].append(value)
    probs = futures.probabilities
    tables = {"rollouts": rollouts, "outcomes": outcomes,
              "probabilities": {"kind": [k for k, _, _ in probs], "subject": [s for _, s, _ in probs],
                                "object": [o for _, _, o in probs], "p": list(probs.values())},
              "captions": {"lang": [c.lang for c in futures.captions], "text": [c.text for c in futures.captions],
                           "stated": [tuple(c.stated) for c in futures.captions],
                           "facts": [tuple(c.facts) for c in futures.captions]}}
    return {"index": futures.index, "stable": futures.stable}, tables


def write_futures(path: Path, episodes: list[Futures], attrs: dict[str, object]) -> None:
    """Write the futures of one shard's episodes (in its row order) to ``path`` atomically."""
    encoded = [encode_futures(f) for f in episodes]
    with replacing(path) as tmp:
        with h5py.File(tmp, "w", track_order=False) as f:
            for key, value in attrs.items():
                f.attrs[key] = value
            for name, dtype in FUTURE_SCALARS.items():
                f.create_dataset(name, data=np.array([s[name] for s, _ in encoded], dtype), track_times=False)
            for table, columns in FUTURE_TABLES.items():
                write_table(f.create_group(table, track_order=False), columns, [t[table] for _, t in encoded])


class FuturesReader(TableFile):
    """Read access to one futures file; episodes by their row (the same as in their shard)."""

    format = FUTURES_FORMAT

    def unreadable(self, error: Exception) -> DatasetError:
        return DatasetError(f"{self.path}: not a readable futures file ({error}); delete it and run "
                            "`bila-sim futures` again to remake it")

    def foreign(self) -> DatasetError:
        return DatasetError(f"{self.path}: not a bila futures file; delete it and run `bila-sim futures`")

    def outdated(self, version: int) -> DatasetError:
        return DatasetError(f"{self.path} was written with schema version {version}; this bila_sim reads "
                            f"{SCHEMA_VERSION}: delete the futures folder and run `bila-sim futures` again")

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        if missing := [table for table in FUTURE_TABLES if table not in self.file]:
            self.close()
            raise DatasetError(f"{self.path} has no {missing[0]} table: an earlier bila_sim wrote it; delete it and "
                               "run `bila-sim futures` again to remake it")

    def __enter__(self) -> FuturesReader:
        return self

    def stored(self) -> list[tuple[dict[str, object], dict[str, dict[str, list]]]]:
        """Every episode's scalars and table rows as stored (what `encode_futures` gave)."""
        scalars = {name: self.file[name][()].tolist() for name in FUTURE_SCALARS}
        tables = {table: episode_rows(self.file[table], FUTURE_TABLES[table]) for table in FUTURE_TABLES}
        return [({name: scalars[name][k] for name in FUTURE_SCALARS}, {t: tables[t][k] for t in FUTURE_TABLES})
                for k in range(len(self))]

    def all(self) -> list[Futures]:
        """Every episode's `Futures`, in row order."""
        return [decode_futures(scalars, tables) for scalars, tables in self.stored()]

    def episode(self, row: int) -> Futures:
        """The `Futures` of the episode at ``row`` alone."""
        if not 0 <= row < len(self):
            raise DatasetError(f"{self.path}: no episode row {row} (it has {len(self)})")
        scalars = {name: self.file[name][row].item() for name in FUTURE_SCALARS}
        return decode_futures(scalars, {t: rows_of(self.file[t], FUTURE_TABLES[t], row) for t in FUTURE_TABLES})


def decode_futures(scalars: dict[str, object], tables: dict[str, dict[str, list]]) -> Futures:
    """One episode's `Futures` from its stored rows (outcomes without impulse and speed)."""
    by_rollout: dict[int, list[Outcome]] = {}
    oc = tables["outcomes"]
    for r, kind, subject, obj, step, cause, evidence in zip(oc["rollout"], oc["kind"], oc["subject"], oc["object"],
                                                             oc["step"], oc["cause"], oc["evidence"], strict=True):
        by_rollout.setdefault(int(r), []).append(Outcome(kind, int(subject), int(obj), int(step), int(cause),
                                                         int(evidence)))
    ro = tables["rollouts"]
    rollouts = tuple(Rollout(int(r), np.asarray(noise, np.float64), status, tuple(by_rollout.get(int(r), ())),
                             int(steps))
                     for r, noise, status, steps in zip(ro["rollout"], ro["noise"], ro["status"], ro["steps"],
                                                        strict=True))
    caps = tables["captions"]
    captions = tuple(Caption(lang, text, tuple(stated), tuple(facts)) for lang, text, stated, facts in
                     zip(caps["lang"], caps["text"], caps["stated"], caps["facts"], strict=True))
    return Futures(int(scalars["index"]), rollouts, captions)
