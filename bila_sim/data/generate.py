"""Parallel, resumable dataset generation (``bila-sim generate``).

Episode ``k`` always draws from ``SeedSequence(seed, spawn_key=(k,))``, so its
content depends on (seed, k, config) only, never on the number of workers or
on which worker ran it. Shard ``s`` holds the accepted episodes of indices
``[s * shard_size, (s + 1) * shard_size)``; workers (one process, one GL
context each) take whole shards, write them under a temporary name and rename
them when complete. Re-running the same command after an interruption (even
``kill -9``) skips the shards that exist and redoes the rest, so nothing is
lost or duplicated. The manifest and splits are written last.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import queue
import subprocess
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import h5py
import mujoco
import numpy as np
from tqdm import tqdm

from bila_sim.config import GeneratorConfig
from bila_sim.data.schema import FORMAT, MANIFEST, SCHEMA_VERSION, SPLITS, depth_to_mm
from bila_sim.data.shards import DatasetError, EncodedEpisode, ShardReader, sha256_file, write_shard
from bila_sim.data.splits import EpisodeInfo, make_splits
from bila_sim.episode.run import Episode, EpisodeRejected, run_episode
from bila_sim.errors import ConfigError, SceneSamplingError
from bila_sim.world import render


def episode_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of episode ``index`` of a dataset with base ``seed``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index,)))


def encode_episode(episode: Episode) -> EncodedEpisode:
    """The arrays and table rows a shard stores for ``episode``."""
    obs, scene, plan = episode.observation, episode.scene, episode.plan
    boxes = episode.boxes
    pixels = np.bincount(obs.segmentation.ravel(), minlength=256)
    instances = {"id": [], "name": [], "role": [], "box": [], "pixels": []}
    for inst in scene.instances:
        instances["id"].append(inst.id)
        instances["name"].append(inst.name)
        instances["role"].append(inst.role)
        instances["box"].append(list(boxes.get(inst.id, (np.nan,) * 4)))
        instances["pixels"].append(int(pixels[inst.id]))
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
                           "location": [list(e.location) for e in episode.events]},
                "outcomes": {"kind": [o.kind for o in episode.outcomes],
                             "subject": [o.subject for o in episode.outcomes],
                             "object": [o.object for o in episode.outcomes],
                             "step": [o.step for o in episode.outcomes],
                             "cause": [o.cause for o in episode.outcomes]},
                "captions": {"lang": [c.lang for c in episode.captions], "text": [c.text for c in episode.captions],
                             "stated": [tuple(c.stated) for c in episode.captions]}})
    encoded.strings["sha256"] = encoded.digest()
    return encoded


def shard_name(shard: int) -> str:
    return f"shard-{shard:05d}.h5"


def provenance() -> dict[str, str]:
    """Package versions and the git revision, recorded in every shard."""
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                             cwd=Path(__file__).resolve().parent, timeout=10).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        rev = "unknown"
    try:
        version = metadata.version("bila")
    except metadata.PackageNotFoundError:  # run from a source tree that is not installed
        version = "unknown"
    return {"bila": version, "mujoco": mujoco.__version__, "numpy": np.__version__,
            "h5py": h5py.__version__, "python": sys.version.split()[0], "git_revision": rev}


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


_PROGRESS: mp.Queue | None = None


def _init_worker(progress: mp.Queue) -> None:
    global _PROGRESS
    _PROGRESS = progress
    # One worker per core: one llvmpipe thread, and one torch thread for a CAM attention provider
    # (torch reads OMP_NUM_THREADS when it is first imported, which happens in the worker).
    os.environ.setdefault("LP_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def _run_shard(job: _Job) -> ShardStats:
    """Run the episodes of one shard and write it (in a worker process)."""
    cfg = job.config
    provider = cfg.attention.provider_instance()
    encoded, rejected, stats = [], [], ShardStats(attempts=job.count)
    outcomes: Counter = Counter()
    for index in range(job.first, job.first + job.count):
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
        if _PROGRESS is not None:
            _PROGRESS.put(1)
    stats.episodes = len(encoded)
    stats.rejected = dict(Counter(r["reason"] for r in rejected))
    stats.outcomes = dict(sorted(outcomes.items()))
    attrs = {**job.attrs, "shard_index": job.shard, "first_index": job.first, "attempts": job.count,
             "rejected": json.dumps(rejected), "stats": json.dumps(stats.__dict__, sort_keys=True)}
    write_shard(Path(job.out) / shard_name(job.shard), encoded, attrs, cfg.scene.image_size)
    return stats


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
        return out


def generate(out: str | Path, episodes: int, workers: int, seed: int, config: GeneratorConfig,
             progress: bool = True, part: tuple[int, int] | None = None) -> Summary:
    """Generate (or finish generating) ``episodes`` episode attempts into folder ``out``.

    With ``part`` = (i, n), only the shards ``s`` with ``s % n == i`` are made and no
    index is written: n machines each make one part, the shard files are gathered
    into one folder, and a run without ``part`` there writes the manifest and splits
    (it finds every shard done). The result is the same bytes as one machine's run.
    """
    out = Path(out)
    if part is not None and not (part[1] >= 1 and 0 <= part[0] < part[1]):
        raise ConfigError(f"--part {part[0]}/{part[1]}: need I/N with 0 <= I < N")
    if episodes < 1:
        raise ConfigError(f"--episodes {episodes}: need at least one episode")
    if workers < 1:
        raise ConfigError(f"--workers {workers}: need at least one worker")
    if seed < 0:
        raise ConfigError(f"--seed {seed}: seeds are non-negative integers")
    if not out.parent.is_dir():
        raise ConfigError(f"cannot write into {out}: folder {out.parent} does not exist; create it first")
    out.mkdir(exist_ok=True)
    for stale in out.glob("*.tmp-*"):
        stale.unlink()
    size = config.dataset.shard_size
    attrs = {"format": FORMAT, "schema_version": SCHEMA_VERSION, "seed": seed, "config": config.to_json(),
             "provenance": json.dumps(provenance(), sort_keys=True)}
    jobs = [_Job(str(out), s, s * size, min(size, episodes - s * size), seed, config, attrs)
            for s in range((episodes + size - 1) // size)]
    beyond = [p.name for p in sorted(out.glob("shard-*.h5")) if int(p.stem.split("-")[1]) >= len(jobs)]
    if beyond:
        raise ConfigError(f"{out} holds shards beyond --episodes {episodes} (e.g. {beyond[0]}); ask for at least "
                          "as many episodes as before, or use a new --out folder")
    if part is not None:
        jobs = [j for j in jobs if j.shard % part[1] == part[0]]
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
    total_stats = _run_jobs(todo, workers, attempts, progress)
    seconds = time.perf_counter() - start
    total.add(total_stats)
    if part is not None:
        return Summary(total, seconds, attempts, {})
    splits = write_index(out, seed, config)
    return Summary(total, seconds, attempts, {k: {p: len(v) for p, v in parts.items()}
                                             for k, parts in splits.items()})


def _run_jobs(jobs: list[_Job], workers: int, attempts: int, progress: bool) -> ShardStats:
    total = ShardStats()
    if not jobs:
        return total
    # Fork starts workers fastest, but a child forked after this process rendered (a notebook that
    # previewed a scene) inherits a GL context it cannot use and hangs in EGL: spawn then.
    fork = sys.platform.startswith("linux") and not render.has_gl_context()
    context = mp.get_context("fork" if fork else "spawn")
    ticks = context.Queue()
    bar = tqdm(total=attempts, unit="ep", disable=not progress, smoothing=0.05)
    with context.Pool(min(workers, len(jobs)), initializer=_init_worker, initargs=(ticks,)) as pool:
        pending = [pool.apply_async(_run_shard, (job,)) for job in jobs]
        while pending:
            try:
                bar.update(ticks.get(timeout=0.2))
            except queue.Empty:
                pass
            for result in [r for r in pending if r.ready()]:
                total.add(result.get())  # re-raises a worker's exception here
                pending.remove(result)
            bar.set_postfix(collisions=total.collisions, refresh=False)
        while not ticks.empty():
            bar.update(ticks.get())
    bar.close()
    return total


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
    manifest = {"format": FORMAT, "schema_version": SCHEMA_VERSION, "seed": seed,
                "config": json.loads(config.to_json()), "shards": shards,
                "episodes": sum(s["episodes"] for s in shards),
                "collisions": sum(s["collisions"] for s in shards),
                "splits": {k: {p: len(v) for p, v in parts.items()} for k, parts in splits.items()},
                "splits_sha256": sha256_file(out / SPLITS)}
    _write_json(out / MANIFEST, manifest)
    return splits


def _write_json(path: Path, data: object) -> None:
    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, path)
