"""Parallel, resumable dataset generation (``bila-sim generate``).

Episode ``k`` always draws from ``SeedSequence(seed, spawn_key=(k,))``, so its
content depends on (seed, k, config) only, never on the number of workers or
on which worker ran it. Shard ``s`` holds the accepted episodes of indices
``[s * shard_size, (s + 1) * shard_size)``; workers (one process, one GL
context each) take whole shards. Re-running the same command after an
interruption (even ``kill -9``) skips the shards that exist and redoes the
rest, so nothing is lost or duplicated. The manifest and splits are written last.

Two backends make the shards, with the same code: `make_shard` runs a shard's
episodes and encodes them, and `bila_sim.data.shards.write_shard` writes the
HDF5 file (temporary name, fsync, rename), so both give the same bytes.

- The local pool (default): ``workers`` processes of this machine, each
  writing its shards straight into the output folder.
- Ray (``ray_address``, ``--ray [ADDRESS]``; `bila_sim.data.ray_backend`):
  one actor per CPU of the cluster. An actor writes its shard with
  `write_shard` into a private folder of its own node and returns the bytes;
  the driver (this process) writes them into the output folder under a
  temporary name and renames them (`bila_sim.files.replacing`). So the nodes need no
  shared filesystem, and a shard file in the output folder is whole whoever
  made it. Byte identity with the local pool holds where the actors render
  and simulate as this machine does (same packages, same CPU kind, llvmpipe):
  a node that renders on a GPU makes other pixels, as it would locally.

``part`` = (i, n) makes only the shards ``s`` with ``s % n == i``: the
low-level primitive for schedulers without Ray (a SLURM array of n tasks on
shared storage). The part that finishes and finds every shard of the dataset
present writes the index itself (atomically; two parts doing so at once write
the same bytes), so no gather step is left to a person.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import mujoco
import numpy as np
from tqdm import tqdm

from bila_sim.config import GeneratorConfig
from bila_sim.data import pool
from bila_sim.data.schema import FORMAT, MANIFEST, SCHEMA_VERSION, SPLITS, depth_to_mm
from bila_sim.data.shards import DatasetError, EncodedEpisode, ShardReader, sha256_file, write_shard
from bila_sim.data.splits import PIPELINES, EpisodeInfo, make_splits
from bila_sim.episode.run import Episode, EpisodeRejected, run_episode
from bila_sim.errors import ConfigError, SceneSamplingError
from bila_sim.files import write_bytes, write_text
from bila_sim.version import __version__


def episode_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of episode ``index`` of a dataset with base ``seed``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index,)))


def encode_episode(episode: Episode) -> EncodedEpisode:
    """The arrays and table rows a shard stores for ``episode``."""
    obs, scene, plan = episode.observation, episode.scene, episode.plan
    boxes = episode.boxes
    pixels = np.bincount(obs.segmentation.ravel(), minlength=256)
    things = {t.id: t for t in episode.things}
    instances = {"id": [], "name": [], "role": [], "box": [], "pixels": [], "position": [], "board": [],
                 "edge_distance": [], "footprint": []}
    for inst in scene.instances:
        thing = things.get(inst.id)  # the target and the obstacles; NaN / -1 / inf for the others
        instances["id"].append(inst.id)
        instances["name"].append(inst.name)
        instances["role"].append(inst.role)
        instances["box"].append(list(boxes.get(inst.id, (np.nan,) * 4)))
        instances["pixels"].append(int(pixels[inst.id]))
        instances["position"].append(list(thing.position) if thing else [np.nan] * 3)
        instances["board"].append(thing.board if thing else -1)
        instances["edge_distance"].append(thing.edge_distance if thing else np.inf)
        instances["footprint"].append(list(thing.footprint) if thing else [np.nan] * 3)
    encoded = EncodedEpisode(
        images={"rgb": obs.rgb, "depth": depth_to_mm(obs.depth), "segmentation": obs.segmentation,
                "target_rgb": obs.target_rgb, "target_depth": depth_to_mm(obs.target_depth),
                "placement_map": plan.placement_map,
                "attention": np.round(episode.attention * 255).astype(np.uint8)},
        scalars={"index": episode.index, "collision": episode.collision, "n_obstacles": len(scene.obstacles),
                 "steps": episode.steps, "release_step": episode.release_step,
                 "first_hit_step": episode.first_hit_step, "placement_score": plan.score,
                 "placement_surface": plan.surface},
        strings={"room": scene.room.name, "destination": scene.destination.name,
                 "target": scene.target.name, "placement_mode": plan.mode,
                 "model_xml": scene.spec.to_xml(), "sha256": ""},
        fixed={"placement": np.array([*plan.position, plan.yaw], np.float64),
               "placement_pixel": np.asarray(plan.pixel, np.float32),
               "head_intrinsics": obs.head_camera.intrinsics.astype(np.float32),
               "head_extrinsics": obs.head_camera.extrinsics.astype(np.float32),
               "target_intrinsics": obs.target_camera.intrinsics.astype(np.float32),
               "target_extrinsics": obs.target_camera.extrinsics.astype(np.float32)},
        initial_qpos=episode.initial_qpos,
        tables={"instances": instances,
                "events": {"a": [e.a for e in episode.events], "b": [e.b for e in episode.events],
                           "onset": [e.onset for e in episode.events],
                           "offset_step": [e.offset for e in episode.events],
                           "peak_force": [e.peak_force for e in episode.events],
                           "location": [list(e.location) for e in episode.events],
                           "impulse": [e.impulse for e in episode.events]},
                "outcomes": {"kind": [o.kind for o in episode.outcomes],
                             "subject": [o.subject for o in episode.outcomes],
                             "object": [o.object for o in episode.outcomes],
                             "step": [o.step for o in episode.outcomes],
                             "cause": [o.cause for o in episode.outcomes],
                             "evidence": [o.evidence for o in episode.outcomes],
                             "impulse": [o.impulse for o in episode.outcomes],
                             "speed": [o.speed for o in episode.outcomes]},
                "captions": {"lang": [c.lang for c in episode.captions], "text": [c.text for c in episode.captions],
                             "stated": [tuple(c.stated) for c in episode.captions],
                             "facts": [tuple(c.facts) for c in episode.captions]}})
    encoded.strings["sha256"] = encoded.digest()
    return encoded


def shard_name(shard: int) -> str:
    return f"shard-{shard:05d}.h5"


def provenance() -> dict[str, str]:
    """Package versions and the git revision, recorded in every shard (``-dirty`` appended when the
    tracked files differ from that revision: the data was then made by code no commit holds)."""
    def git(*args: str) -> str:
        return subprocess.run(["git", *args], capture_output=True, text=True, check=True,
                              cwd=Path(__file__).resolve().parent, timeout=10).stdout.strip()
    try:
        rev = git("rev-parse", "HEAD") + ("-dirty" if git("status", "--porcelain", "--untracked-files=no") else "")
    except (OSError, subprocess.SubprocessError):
        rev = "unknown"
    return {**fingerprint(), "python": sys.version.split()[0], "git_revision": rev}


def fingerprint() -> dict[str, str]:
    """The package versions a shard's bytes depend on (`provenance` without python and git): a Ray actor
    must have the driver's, since its shards carry the driver's provenance."""
    return {"bila": __version__, "mujoco": mujoco.__version__, "numpy": np.__version__, "h5py": h5py.__version__}


@dataclass
class ShardStats:
    """What a shard holds, for the summary (also stored in the shard's attributes)."""

    attempts: int = 0
    episodes: int = 0
    collisions: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    outcomes: dict[str, int] = field(default_factory=dict)

    def add(self, other: ShardStats) -> None:
        self.attempts += other.attempts
        self.episodes += other.episodes
        self.collisions += other.collisions
        self.rejected = dict(Counter(self.rejected) + Counter(other.rejected))
        self.outcomes = dict(Counter(self.outcomes) + Counter(other.outcomes))


@dataclass(frozen=True)
class _Job:
    out: str
    shard: int
    first: int
    count: int
    seed: int
    config: GeneratorConfig
    attrs: dict


def make_shard(job: _Job, tick: Callable[[int], None] | None = None
               ) -> tuple[list[EncodedEpisode], dict[str, object], ShardStats]:
    """Run the episodes of one shard: the encoded episodes, the shard's attributes and its stats (what
    `write_shard` writes; both backends call this). ``tick(n)`` is called after the n-th attempt."""
    cfg = job.config
    provider = cfg.attention.provider_instance()
    encoded, rejected, stats = [], [], ShardStats(attempts=job.count)
    outcomes: Counter = Counter()
    for done, index in enumerate(range(job.first, job.first + job.count), 1):
        try:
            episode = run_episode(index, episode_rng(job.seed, index), cfg.scene, cfg.policy, cfg.motion,
                                  provider, cfg.dataset.captions_per_episode)
        except EpisodeRejected as error:
            rejected.append({"index": index, "reason": error.reason})
        except SceneSamplingError as error:
            rejected.append({"index": index, "reason": "scene", "detail": str(error)})
        else:
            encoded.append(encode_episode(episode))
            stats.collisions += episode.collision
            outcomes.update(o.kind for o in episode.outcomes)
        if tick is not None:
            tick(done)
    stats.episodes = len(encoded)
    stats.rejected = dict(Counter(r["reason"] for r in rejected))
    stats.outcomes = dict(sorted(outcomes.items()))
    attrs = {**job.attrs, "shard_index": job.shard, "first_index": job.first, "attempts": job.count,
             "rejected": json.dumps(rejected), "stats": json.dumps(stats.__dict__, sort_keys=True)}
    return encoded, attrs, stats


def _run_shard(job: _Job) -> ShardStats:
    """Run the episodes of one shard and write it into the output folder (a local pool worker)."""
    encoded, attrs, stats = make_shard(job, pool.tick)
    write_shard(Path(job.out) / shard_name(job.shard), encoded, attrs, job.config.scene.image_size)
    return stats


def shard_bytes(job: _Job, workdir: Path, tick: Callable[[int], None] | None = None
                ) -> tuple[ShardStats, bytes, str]:
    """Make one shard and return its file's bytes (and their sha256): a Ray actor's job. The file is
    written by `write_shard` into ``workdir`` (the actor's own folder), read back and removed."""
    encoded, attrs, stats = make_shard(job, tick)
    path = workdir / shard_name(job.shard)
    write_shard(path, encoded, attrs, job.config.scene.image_size)
    try:
        data = path.read_bytes()
    finally:
        path.unlink()
    return stats, data, hashlib.sha256(data).hexdigest()


def _existing_stats(path: Path, job: _Job) -> ShardStats | None:
    """Stats of a finished shard that matches ``job``; None if it must be (re)made."""
    with ShardReader(path) as reader:
        attrs = reader.attrs
    if attrs.get("config") != job.attrs["config"] or int(attrs.get("seed", -1)) != job.seed:
        raise DatasetError(f"{path} was generated with another seed or configuration; "
                           "use a new --out folder, or delete the old dataset first")
    if int(attrs["first_index"]) != job.first or int(attrs["attempts"]) != job.count:
        return None  # the requested size changed the last shard's range
    return ShardStats(**json.loads(attrs["stats"]))


@dataclass
class Summary:
    """The closing report of a generation run."""

    stats: ShardStats
    seconds: float
    generated: int
    splits: dict[str, dict[str, int]]
    missing: list[str] = field(default_factory=list)
    """With ``part``: the dataset's shards not (yet) in the folder; none when this part wrote the index."""
    notes: list[str] = field(default_factory=list)
    """Backend lines (Ray: actors, nodes, restarts), after the summary's own."""

    def lines(self) -> list[str]:
        s = self.stats
        rate = s.collisions / s.episodes if s.episodes else 0.0
        speed = self.generated / self.seconds if self.seconds > 0 else 0.0
        out = [f"episodes written: {s.episodes} of {s.attempts} attempts "
               f"({s.collisions} colliding, collision rate {rate:.1%}; {s.episodes - s.collisions} safe)",
               "rejected: " + (", ".join(f"{k} {v}" for k, v in sorted(s.rejected.items())) or "none"),
               "outcomes: " + ", ".join(f"{k} {v}" for k, v in sorted(s.outcomes.items(), key=lambda kv: -kv[1])),
               f"speed: {speed:.2f} episodes/s ({self.generated} run now in {self.seconds:.0f} s)"]
        out += [f"split {name}: " + " / ".join(f"{part} {n}" for part, n in parts.items())
                for name, parts in self.splits.items()]
        return out + self.notes


def generate(out: str | Path, episodes: int, workers: int | None, seed: int, config: GeneratorConfig,
             progress: bool = True, part: tuple[int, int] | None = None, ray_address: str | None = None) -> Summary:
    """Generate (or finish generating) ``episodes`` episode attempts into folder ``out``.

    ``workers``: processes of the local pool (None: one per core). With ``ray_address``
    the shards are made on Ray instead (see the module docstring): ``"local"`` starts
    a local Ray instance of ``workers`` CPUs, any other address joins that cluster
    (``host:port``, ``auto``, ``ray://host:10001``), and a process already connected to
    Ray uses that connection; there ``workers`` caps the actors (None: one per CPU).

    With ``part`` = (i, n), only the shards ``s`` with ``s % n == i`` are made: n
    machines (or scheduler tasks) each make one part into a folder they share, and
    the part that finishes and finds every shard of the dataset present writes the
    manifest and splits (`Summary.missing` lists what it still lacks otherwise).
    Parts made on separate disks are gathered by copying their shards into one
    folder and running the same command there, with or without ``--part``: it finds
    every shard done and writes the index. The result is the same bytes as one
    machine's run.
    """
    out = Path(out)
    if part is not None and not (part[1] >= 1 and 0 <= part[0] < part[1]):
        raise ConfigError(f"--part {part[0]}/{part[1]}: need I/N with 0 <= I < N")
    if episodes < 1:
        raise ConfigError(f"--episodes {episodes}: need at least one episode")
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers {workers}: need at least one worker")
    if seed < 0:
        raise ConfigError(f"--seed {seed}: seeds are non-negative integers")
    captioned = config.dataset.captioned
    if captioned is not None and captioned > episodes:  # a captioned episode is a colliding attempt
        raise ConfigError(f"dataset.captioned is {captioned}, more than the {episodes} episode attempts asked for; "
                          f"ask for more (the default preset needs about 8000) or lower dataset.captioned")
    if not out.parent.is_dir():
        raise ConfigError(f"cannot write into {out}: folder {out.parent} does not exist; create it first")
    if out.is_symlink() and not out.exists():
        raise ConfigError(f"cannot write into {out}: it links to {os.readlink(out)}, which does not exist; "
                          "create that folder or remove the link")
    out.mkdir(exist_ok=True)
    size = config.dataset.shard_size
    attrs = {"format": FORMAT, "schema_version": SCHEMA_VERSION, "seed": seed, "config": config.to_json(),
             "provenance": json.dumps(provenance(), sort_keys=True)}
    every = [_Job(str(out), s, s * size, min(size, episodes - s * size), seed, config, attrs)
             for s in range((episodes + size - 1) // size)]
    jobs = every if part is None else [j for j in every if j.shard % part[1] == part[0]]
    # Left-overs of a killed run. A part removes only its own shards' (other parts may be writing
    # theirs into the same shared folder now); a whole run removes all.
    stale = out.glob("*.tmp-*") if part is None else (
        p for j in jobs for p in out.glob(f"{shard_name(j.shard)}.tmp-*"))
    for path in list(stale):
        path.unlink(missing_ok=True)
    beyond = [p.name for p in sorted(out.glob("shard-*.h5")) if int(p.stem.split("-")[1]) >= len(every)]
    if beyond:
        raise ConfigError(f"{out} holds shards beyond --episodes {episodes} (e.g. {beyond[0]}); ask for at least "
                          "as many episodes as before, or use a new --out folder")
    total, todo = ShardStats(), []
    for job in jobs:
        path = out / shard_name(job.shard)
        done = _existing_stats(path, job) if path.exists() else None
        if done is None:
            todo.append(job)
        else:
            total.add(done)
    start = time.perf_counter()
    attempts = sum(j.count for j in todo)
    notes: list[str] = []
    if ray_address is None:
        total_stats = _run_jobs(todo, workers or os.cpu_count() or 1, attempts, progress)
    else:
        total_stats, notes = _run_jobs_ray(todo, out, workers, attempts, progress, ray_address)
    seconds = time.perf_counter() - start
    total.add(total_stats)
    if part is not None:
        missing = [shard_name(j.shard) for j in every
                   if not (out / shard_name(j.shard)).exists() or _existing_stats(out / shard_name(j.shard), j) is None]
        if missing:
            return Summary(total, seconds, attempts, {}, missing, notes)
    splits = write_index(out, seed, config)
    return Summary(total, seconds, attempts, {k: {p: len(v) for p, v in parts.items()} for k, parts in splits.items()},
                   notes=notes)


def _run_jobs(jobs: list[_Job], workers: int, attempts: int, progress: bool) -> ShardStats:
    total = ShardStats()
    for stats in pool.run_local(_run_shard, jobs, workers, attempts, progress, "ep",
                                lambda: {"collisions": total.collisions}):
        total.add(stats)
    return total


def _run_jobs_ray(jobs: list[_Job], out: Path, workers: int | None, attempts: int, progress: bool,
                  address: str) -> tuple[ShardStats, list[str]]:
    """The shards of ``jobs`` made by Ray actors (`shard_bytes`), written here into ``out``."""
    from bila_sim.data import ray_backend, ray_cluster

    total = ShardStats()
    if not jobs:
        return total, []
    with (ray_cluster.connect_ray(address, workers or os.cpu_count() or 1) as ray,
          ray_backend.ActorPool(ray, min(workers or len(jobs), len(jobs)), fingerprint) as pool):
        bar = tqdm(total=attempts, unit="ep", disable=not progress, smoothing=0.05)

        def show(done: int) -> None:
            bar.update(min(done, attempts) - bar.n)
            bar.set_postfix(collisions=total.collisions, refresh=False)

        for job, (stats, data, digest) in pool.run(shard_bytes, jobs, show):
            if hashlib.sha256(data).hexdigest() != digest:
                raise DatasetError(f"{shard_name(job.shard)}: the bytes received differ from the ones its "
                                   "Ray actor wrote; re-run the same command")
            write_bytes(out / shard_name(job.shard), data)
            total.add(stats)
        show(attempts)
        report = pool.report
    bar.close()
    return total, [report.line()]


def episode_infos(out: Path) -> list[EpisodeInfo]:
    """Split-relevant facts of every episode in the shards of ``out``."""
    infos = []
    for path in sorted(out.glob("shard-*.h5")):
        with ShardReader(path) as r:
            index, collision = r.column("index"), r.column("collision")
            room, dest = r.column("room"), r.column("destination")
            offsets = r.file["instances/offset"][()]
            names = [n.decode() if isinstance(n, bytes) else n for n in r.file["instances/name"][()]]
            roles = [n.decode() if isinstance(n, bytes) else n for n in r.file["instances/role"][()]]
            for row in range(len(r)):
                lo, hi = offsets[row], offsets[row + 1]
                obstacles = tuple(names[i] for i in range(lo, hi) if roles[i] == "obstacle")
                infos.append(EpisodeInfo(int(index[row]), bool(collision[row]), str(room[row]),
                                         str(dest[row]), obstacles))
    return infos


def write_index(out: Path, seed: int, config: GeneratorConfig) -> dict[str, dict[str, list[int]]]:
    """Write ``splits.json`` and ``manifest.json`` for the shards in ``out`` (atomically)."""
    d = config.dataset
    splits = make_splits(episode_infos(out), seed, d.captioned, d.unseen_room, d.unseen_obstacles)
    _write_json(out / SPLITS, splits)
    shards = []
    for path in sorted(out.glob("shard-*.h5")):
        with ShardReader(path) as r:
            a = r.attrs
            shards.append({"file": path.name, "sha256": sha256_file(path), "first_index": int(a["first_index"]),
                           "attempts": int(a["attempts"]), "episodes": len(r),
                           "collisions": int(np.sum(r.column("collision")))})
    manifest = {"format": FORMAT, "schema_version": SCHEMA_VERSION, "bila_version": __version__, "seed": seed,
                "config": json.loads(config.to_json()), "shards": shards,
                "episodes": sum(s["episodes"] for s in shards),
                "collisions": sum(s["collisions"] for s in shards),
                "splits": {k: {p: len(v) for p, v in parts.items()} for k, parts in splits.items()},
                "pipelines": PIPELINES,
                "splits_sha256": sha256_file(out / SPLITS)}
    _write_json(out / MANIFEST, manifest)
    return splits


def _write_json(path: Path, data: object) -> None:
    write_text(path, json.dumps(data, indent=1, sort_keys=True) + "\n")
