"""The futures of a dataset's episodes (``bila-sim futures``): rollouts under the execution noise.

Each shard ``shard-XXXXX.h5`` gets a futures file ``futures/shard-XXXXX.h5`` with the
rollouts of its episodes, in the same rows (`bila_sim.data.schema.FUTURE_TABLES`):
rollout 0, the nominal plan (checked to reproduce the stored outcome), then the noisy
ones (`bila_sim.episode.futures`), and the hedged references they make likely. How many noisy
rollouts an episode gets: the config's counts (`bila_sim.episode.futures.FuturesOptions`:
``rollouts`` for cam's validation and test parts, ``other_rollouts`` for the other splits',
``train_rollouts`` for the rest), or ``--rollouts K`` for the episodes asked for (``--split``). A count only
grows: an episode keeps the rollouts it has and gets the missing ones, which are the
same whenever and wherever they are run (`bila_sim.episode.futures.rollout_rng`).

Like generation, the work is whole files, written through `bila_sim.files.replacing` by
the local pool or by Ray actors (returned as bytes and written here), so a kill at any
moment leaves whole files, a re-run finishes the rest, and the bytes depend on neither
the workers nor the backend. ``futures/manifest.json`` indexes the files and is written last.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from bila_sim.config import GeneratorConfig
from bila_sim.data import pool
from bila_sim.data.futures_files import FuturesReader, write_futures
from bila_sim.data.replay import PLAN_FIELDS, made_with, rollout_outcomes, settled_scene, stored_plan
from bila_sim.data.schema import FUTURES, FUTURES_FORMAT, MANIFEST, SCHEMA_VERSION
from bila_sim.data.shards import DatasetDir, DatasetError, ShardReader, sha256_file
from bila_sim.episode.futures import FUTURES_KEY, Futures, rollout_noise, run_rollout
from bila_sim.errors import ConfigError
from bila_sim.files import write_bytes, write_text
from bila_sim.language import describe
from bila_sim.version import __version__


def wanted_rollouts(data: DatasetDir, rollouts: int | None, selections: Iterable[str] = ()) -> dict[int, int]:
    """The noisy rollouts asked for, by episode index: ``rollouts`` for the ``selections`` (or for
    every episode), or by default the config's counts (`bila_sim.episode.futures.FuturesOptions`)."""
    selections = list(selections)
    if rollouts is not None and not 0 <= rollouts <= 256:
        raise ConfigError(f"--rollouts {rollouts}: need 0 to 256 noisy rollouts per episode")
    options, splits = made_with(data).futures, data.splits()
    if selections:
        return dict.fromkeys(sorted(set().union(*(data.select(s) for s in selections))),
                             options.rollouts if rollouts is None else rollouts)
    every = {k for parts in splits.values() for ks in parts.values() for k in ks}
    if rollouts is not None:
        return dict.fromkeys(sorted(every), rollouts)
    wanted = dict.fromkeys(every, options.train_rollouts)
    for name, parts in splits.items():
        count = options.rollouts if name == "cam" else options.other_rollouts
        for k in (*parts.get("val", ()), *parts.get("test", ())):
            wanted[k] = max(wanted[k], count)
    return dict(sorted(wanted.items()))


CAPTIONS_KEY = 1 << 20
"""Last spawn key of the hedged references' generator, beyond every rollout number (at most 257)."""


# ---- making the futures of one shard ----------------------------------------------------------------------


@dataclass(frozen=True)
class _Job:
    root: str
    shard: str
    shard_sha256: str
    wanted: tuple[int, ...]
    """Rollouts (the nominal one included) wanted for each episode of the shard, in row order (at least
    what it has; 0: no futures)."""
    seed: int


@dataclass
class FuturesStats:
    """What a run of `futures` made (also what its manifest sums up)."""

    rollouts: int = 0
    """Rollouts simulated now (the nominal ones included)."""
    rejected: dict[str, int] = field(default_factory=dict)

    def add(self, other: FuturesStats) -> None:
        self.rollouts += other.rollouts
        self.rejected = dict(Counter(self.rejected) + Counter(other.rejected))


def make_futures(job: _Job, tick: Callable[[int], None] | None = None) -> tuple[list[Futures], dict, FuturesStats]:
    """The futures of one shard's episodes: the stored rollouts kept, the missing ones simulated."""
    data = DatasetDir(job.root)
    config = made_with(data)
    path = Path(job.root) / FUTURES / job.shard
    have = _reusable(path, job)
    out, stats, done = [], FuturesStats(), 0
    with ShardReader(Path(job.root) / job.shard) as reader:
        for row, index in enumerate(reader.column("index").tolist()):
            kept = have[row].rollouts if have is not None else ()
            todo = range(len(kept), job.wanted[row])
            rollouts = list(kept)
            if not job.wanted[row]:
                out.append(Futures(index, ()))
                continue
            fields = reader.read(row, (*PLAN_FIELDS, "initial_qpos", "outcomes", "things", "destination"))
            if len(todo):
                scene, _ = settled_scene(job.seed, index, config, fields["initial_qpos"])
                try:
                    plan = stored_plan(SimpleNamespace(**fields))
                    for r in todo:
                        rollouts.append(run_rollout(scene, plan, config.motion, r,
                                                    rollout_noise(job.seed, index, r, config.futures)))
                        done += 1
                        if tick is not None:
                            tick(done)
                finally:
                    scene.close()
                nominal = rollouts[0]
                if not nominal.ok or rollout_outcomes(nominal.outcomes) != rollout_outcomes(fields["outcomes"]):
                    raise DatasetError(f"episode {index}: its nominal rollout does not reproduce the stored outcome; "
                                       "the code or assets changed since the dataset was generated (compare the "
                                       "git revision in the shard provenance), so regenerate it")
                stats.rollouts += len(todo)
                stats.rejected = dict(Counter(stats.rejected) + Counter(r.status for r in rollouts[len(kept):]
                                                                        if not r.ok))
            out.append(hedged(Futures(index, tuple(rollouts)), fields, job.seed, config))
    attrs = {"format": FUTURES_FORMAT, "schema_version": SCHEMA_VERSION, "seed": job.seed, "shard": job.shard,
             "shard_sha256": job.shard_sha256, "futures": json.dumps(config.futures.__dict__, sort_keys=True)}
    return out, attrs, stats


def hedged(futures: Futures, fields: dict, seed: int, config: GeneratorConfig) -> Futures:
    """``futures`` with its hedged references (`Futures.captions`): the stored outcomes told with the bands
    of the rollouts' probabilities, drawn from `caption_rng`; none without noisy rollouts."""
    if not futures.noisy:
        return futures
    captions = describe(list(fields["outcomes"]), fields["things"], fields["destination"],
                        int(fields["placement_surface"]), caption_rng(seed, futures.index),
                        config.dataset.captions_per_episode, likelihood=futures.probabilities)
    return dataclasses.replace(futures, captions=tuple(captions))


def caption_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of episode ``index``'s hedged references: a spawn key no rollout uses."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index, FUTURES_KEY, CAPTIONS_KEY)))


def _reusable(path: Path, job: _Job) -> list[Futures] | None:
    """The futures already stored for the shard of ``job``, if made for its bytes; None otherwise."""
    if not path.exists():
        return None
    with FuturesReader(path) as reader:
        if reader.attrs.get("shard_sha256") != job.shard_sha256 or len(reader) != len(job.wanted):
            return None
        return reader.all()


def _run_file(job: _Job) -> FuturesStats:
    """Make and write one futures file (a local pool worker)."""
    futures, attrs, stats = make_futures(job, pool.tick)
    write_futures(Path(job.root) / FUTURES / job.shard, futures, attrs)
    return stats


def futures_bytes(job: _Job, workdir: Path, tick: Callable[[int], None] | None = None
                  ) -> tuple[FuturesStats, bytes, str]:
    """Make one futures file and return its bytes and their sha256 (a Ray actor's job). The actor reads the
    dataset from ``job.root``, so the nodes must see it (a shared filesystem)."""
    futures, attrs, stats = make_futures(job, tick)
    path = workdir / f"futures-{job.shard}"
    write_futures(path, futures, attrs)
    try:
        data = path.read_bytes()
    finally:
        path.unlink()
    return stats, data, hashlib.sha256(data).hexdigest()


# ---- the command ------------------------------------------------------------------------------------------


@dataclass
class FuturesSummary:
    """The closing report of `futures`."""

    stats: FuturesStats
    seconds: float
    files: int
    manifest: dict
    notes: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        m, s = self.manifest, self.stats
        speed = s.rollouts / self.seconds if self.seconds > 0 else 0.0
        out = [f"rollouts simulated now: {s.rollouts} over {self.files} files ({speed:.1f} rollouts/s, "
               f"{self.seconds:.0f} s); rejected now: "
               + (", ".join(f"{k} {v}" for k, v in sorted(s.rejected.items())) or "none"),
               f"futures of {m['episodes']} episodes: {m['noisy_rollouts']} noisy rollouts "
               f"({m['rollout_counts']}), nominal outcome reproduced in all",
               f"stable (every noisy rollout has the nominal's facts): {m['stable']} of {m['with_noise']} episodes "
               f"with noisy rollouts; 0 < p(collision) < 1 in {m['uncertain_collision']}"]
        return out + self.notes


def futures(root: str | Path, rollouts: int | None = None, selections: Iterable[str] = (),
            workers: int | None = None, progress: bool = True, ray_address: str | None = None) -> FuturesSummary:
    """Give the episodes of the dataset in ``root`` their rollouts (see the module docstring); resumable."""
    data = DatasetDir(root)
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers {workers}: need at least one worker")
    wanted = wanted_rollouts(data, rollouts, selections)
    folder = data.path / FUTURES
    folder.mkdir(exist_ok=True)
    for stale in folder.glob("*.tmp-*"):
        stale.unlink(missing_ok=True)
    (folder / MANIFEST).unlink(missing_ok=True)  # rewritten when every file is done
    jobs, items = [], 0
    for shard in data.manifest["shards"]:
        with ShardReader(data.path / shard["file"]) as reader:
            indices = reader.column("index").tolist()
        have = _stored_counts(folder / shard["file"], shard["sha256"], len(indices))
        # n noisy rollouts are n + 1 with the nominal one; none are none.
        counts = tuple(max(wanted.get(k, 0) + 1 if wanted.get(k, 0) else 0, h) for k, h in zip(indices, have,
                                                                                             strict=True))
        if counts == tuple(have):
            continue
        jobs.append(_Job(str(data.path), shard["file"], shard["sha256"], counts, data.seed))
        items += sum(counts) - sum(have)
    start, total, notes = time.perf_counter(), FuturesStats(), []
    if ray_address is None:
        for stats in pool.run_local(_run_file, jobs, workers or os.cpu_count() or 1, items, progress, "rollout"):
            total.add(stats)
    else:
        notes = _run_ray(jobs, folder, workers, items, progress, ray_address, total)
    seconds = time.perf_counter() - start
    manifest = write_futures_index(data)
    return FuturesSummary(total, seconds, len(jobs), manifest, notes)


def _stored_counts(path: Path, shard_sha256: str, rows: int) -> list[int]:
    """Rollouts stored for each row of a shard (the nominal one included; 0 for none)."""
    if not path.exists():
        return [0] * rows
    with FuturesReader(path) as reader:
        if reader.attrs.get("shard_sha256") != shard_sha256 or len(reader) != rows:
            return [0] * rows
        offsets = reader.file["rollouts/offset"][()]
    return [int(n) for n in np.diff(offsets)]


def _run_ray(jobs: list[_Job], folder: Path, workers: int | None, items: int, progress: bool, address: str,
             total: FuturesStats) -> list[str]:
    """The futures files of ``jobs`` made by Ray actors (`futures_bytes`), written here into ``folder``."""
    from tqdm import tqdm

    from bila_sim.data import ray_backend, ray_cluster
    from bila_sim.data.generate import fingerprint

    if not jobs:
        return []
    with (ray_cluster.connect_ray(address, workers or os.cpu_count() or 1) as ray,
          ray_backend.ActorPool(ray, min(workers or len(jobs), len(jobs)), fingerprint) as actors):
        bar = tqdm(total=items, unit="rollout", disable=not progress, smoothing=0.05)
        for job, (stats, data, digest) in actors.run(futures_bytes, jobs, lambda n: bar.update(min(n, items) - bar.n)):
            if hashlib.sha256(data).hexdigest() != digest:
                raise DatasetError(f"futures of {job.shard}: the bytes received differ from the ones its Ray actor "
                                   "wrote; re-run the same command")
            write_bytes(folder / job.shard, data)
            total.add(stats)
        bar.update(items - bar.n)
        bar.close()
        return [actors.report.line()]


def write_futures_index(data: DatasetDir) -> dict:
    """Write ``futures/manifest.json`` for the futures files present (atomically) and return it."""
    folder = data.path / FUTURES
    files, counts = [], Counter()
    stable = with_noise = uncertain = 0
    for shard in data.manifest["shards"]:
        path = folder / shard["file"]
        if not path.exists():
            continue
        with FuturesReader(path) as reader:
            if reader.attrs.get("shard_sha256") != shard["sha256"]:
                raise DatasetError(f"{path} was made for other bytes of {shard['file']}; run `bila-sim futures "
                                   f"{data.path}` to remake it")
            episodes = [f for f in reader.all() if f.rollouts]  # those with futures
        noisy = [len(f.rollouts) - 1 for f in episodes]
        counts.update(noisy)
        for f in episodes:
            with_noise += bool(f.noisy)
            stable += f.stable
            uncertain += bool(f.noisy) and 0.0 < f.p("collision") < 1.0
        files.append({"file": f"{FUTURES}/{shard['file']}", "sha256": sha256_file(path), "episodes": len(episodes),
                      "noisy_rollouts": sum(noisy)})
    manifest = {"format": FUTURES_FORMAT, "schema_version": SCHEMA_VERSION, "bila_version": __version__,
                "seed": data.seed,
                "futures": made_with(data).futures.__dict__, "files": files,
                "episodes": sum(f["episodes"] for f in files),
                "noisy_rollouts": sum(f["noisy_rollouts"] for f in files),
                "rollout_counts": {str(k): v for k, v in sorted(counts.items())},
                "with_noise": with_noise, "stable": stable, "uncertain_collision": uncertain}
    write_text(folder / MANIFEST, json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    return manifest
