"""Speed of dataset generation against its floor.

Run: ``MUJOCO_GL=egl LP_NUM_THREADS=1 .venv/bin/python benchmarks/generate.py [--episodes 96]``

In one run it measures episodes per second of the full pipeline
(`bila_sim.data.generate.generate`: scene sampling, settling, rendering, policy,
action, events, captions, encoding, compression, HDF5) with 1 and 2 workers,
and the floor for the same episodes: only the physics steps those episodes
took (settling plus action, ``mj_step`` alone) and only the renders they made
(three 224x224 frames), in as many processes. The ratio pipeline / floor says
how much of the time is spent on the irreducible work. Each repetition runs the
pipeline and then its floor, for 1 and then 2 workers, and the ratio given is
the median over the repetitions of each pair's ratio (other work on the machine
weighs on both runs of a pair alike). The floor is that of the
work the episodes actually did: an episode whose objects came to rest early
(`bila_sim.episode.run.REST_SAMPLES`) took fewer action steps, and the floor
simulates those.

Before that, a per-stage table says where one worker's time goes, episode by
episode (the same episodes, one process): each stage's own time (without the
stages it calls), from timers wrapped around the pipeline's functions for this
run only, in wall-clock and in CPU time of the process (GL's threads included;
steadier than wall-clock when other work shares the cores). ``--full N`` also
times one real ``generate`` of N attempts with 2 workers (the default preset,
``--config default``, from 8000 attempts on; below, as ``make dataset N=...``)
and scales it to 8000.

Ray rows (with bila[ray]; ``--ray-episodes``, 192 by default): the same
episodes made by the local pool with 2 workers and by 2 Ray actors on this
machine, in the same repetition one after the other (the machine's load
affects both alike; the ratio given is the median over repetitions of each
Ray run against the local pool's run just before it): once with the local Ray
instance already running (``ray.init`` outside the timing, as on a cluster:
what is timed is actor start-up, the work and the driver writing the shards),
once from a cold start (``--ray`` with no address: starting and stopping the
instance included). Each Ray run's files are checked against the local pool's
by sha256. Ray's fixed cost (1-2 s for actors, ~2 s more for a cold instance)
is why these rows use more episodes than the others: at the default preset's
8000 attempts it is lost in the noise.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import hashlib
import importlib
import importlib.util
import multiprocessing as mp
import os
import statistics
import tempfile
import time
import types
from collections import defaultdict
from datetime import datetime, timezone
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import bila_sim.episode.policy as policy  # noqa: E402
import bila_sim.episode.run as run  # noqa: E402
import bila_sim.language.grammar as grammar  # noqa: E402
import bila_sim.world.render as render  # noqa: E402
import bila_sim.world.scene as scene_module  # noqa: E402
import bila_sim.world.view as view  # noqa: E402
from bila_sim.config import GeneratorConfig, load_config  # noqa: E402
from bila_sim.data.generate import episode_rng, generate  # noqa: E402
from bila_sim.data.shards import DatasetDir, ShardReader  # noqa: E402
from bila_sim.world.scene import HEAD_CAMERA, TARGET_CAMERA, sample_scene  # noqa: E402

generate_module = importlib.import_module("bila_sim.data.generate")  # the package re-exports the function

STAGES = {
    "scene build and compile": [(scene_module, "sample_scene"), (run, "sample_scene")],
    "settle (physics)": [(scene_module, "_settle")],
    "renderer start (one GL context per model)": [(render.Renderer, "__init__")],
    "renders (3 passes, read back)": [(scene_module.Scene, "observe")],
    "renderer free": [(scene_module.Scene, "close")],
    "attention": [(policy.GeometricAttention, "__call__")],
    "planning": [(policy.PlacementPolicy, "plan")],
    "action physics (mj_step)": [],
    "events tracking (contacts, poses, checks, rest, outcomes)": [(run, "act")],
    "captions (things, grammar)": [(view, "scene_things"), (run, "scene_things"), (grammar, "describe")],
    "encoding (arrays, digest, model XML)": [(generate_module, "encode_episode")],
    "writing (HDF5 with gzip, fsync)": [(generate_module, "write_shard")],
}
"""Stage of the per-stage table -> the functions whose own time it is (where they are looked up)."""


def _floor_work(job: tuple[int, list[tuple[int, int]], GeneratorConfig]) -> float:
    """Seconds of pure physics and pure rendering for (index, action steps) episodes."""
    seed, episodes, config = job
    busy = 0.0
    settle = int(round(config.scene.settle_seconds / 0.002))
    for index, steps in episodes:
        options = dataclasses.replace(config.scene, settle_seconds=0.0)
        scene = sample_scene(episode_rng(seed, index), options)
        renderer = scene.renderer
        start = time.perf_counter()
        mujoco.mj_step(scene.model, scene.data, nstep=settle + steps)
        renderer.rgbd(scene.data, HEAD_CAMERA)
        renderer.segmentation(scene.data, HEAD_CAMERA)
        renderer.rgbd(scene.data, TARGET_CAMERA)
        busy += time.perf_counter() - start
        scene.close()
    return busy


def floor_rate(seed: int, episodes: list[tuple[int, int]], config: GeneratorConfig, workers: int) -> float:
    """Episodes per second if only physics and rendering cost anything (busy time per process)."""
    chunks = [episodes[i::workers] for i in range(workers)]
    with mp.get_context("fork").Pool(workers) as pool:
        busy = pool.map(_floor_work, [(seed, c, config) for c in chunks])
    return len(episodes) / max(busy)


def _stage_work(job: tuple[int, int, int, GeneratorConfig]) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Own (wall, CPU) seconds per stage, and the total, of making one shard of ``count`` episodes from
    ``first`` (in a fresh forked process: the wrappers never reach the pipeline runs that are timed)."""
    seed, first, count, config = job
    spent: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0])
    stack: list[str] = []
    wall, cpu = time.perf_counter, time.process_time

    def timed(stage: str, fn):
        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            stack.append(stage)
            start_wall, start_cpu = wall(), cpu()
            try:
                return fn(*args, **kwargs)
            finally:
                took_wall, took_cpu = wall() - start_wall, cpu() - start_cpu
                stack.pop()
                own = spent[stage]
                own[0] += took_wall
                own[1] += took_cpu
                if stack:  # a stage's own time, without the stages it called
                    caller = spent[stack[-1]]
                    caller[0] -= took_wall
                    caller[1] -= took_cpu
        return wrapper

    wrapped: dict[tuple[object, str], object] = {}
    for stage, places in STAGES.items():
        for owner, name in places:
            original = getattr(owner, name)
            key = (getattr(original, "__module__", None), getattr(original, "__qualname__", name))
            wrapped.setdefault(key, timed(stage, original))
            setattr(owner, name, wrapped[key])
    physics = types.SimpleNamespace(**{k: getattr(mujoco, k) for k in dir(mujoco) if not k.startswith("__")})
    physics.mj_step = timed("action physics (mj_step)", mujoco.mj_step)
    run.mujoco = physics  # act's steps only: the settle calls mj_step through Scene.step
    with tempfile.TemporaryDirectory() as tmp:
        attrs = {"config": config.to_json(), "seed": seed}
        start_wall, start_cpu = wall(), cpu()
        generate_module._run_shard(generate_module._Job(tmp, 0, first, count, seed, config, attrs))
        total = np.array([wall() - start_wall, cpu() - start_cpu])
    return {stage: np.array(spent[stage]) for stage in STAGES}, total


def stage_rows(seed: int, episodes: int, config: GeneratorConfig) -> list[str]:
    """The per-stage table: one worker's own time per stage, per episode attempt (wall-clock and CPU)."""
    with mp.get_context("fork").Pool(1) as pool:
        spent, total = pool.map(_stage_work, [(seed, 0, episodes, config)])[0]
    spent["other (the loop, rejected attempts, Python glue)"] = total - sum(spent.values())
    spent["physics + renders (what the floor counts)"] = sum(
        spent[s] for s in ("settle (physics)", "renders (3 passes, read back)", "action physics (mj_step)"))
    width = max(map(len, spent))
    rows = [f"per-stage time, 1 worker, {episodes} attempts: {1000 * total[0] / episodes:.1f} ms wall-clock, "
            f"{1000 * total[1] / episodes:.1f} ms CPU per attempt",
            f"  {'stage':{width}s}  wall ms  share   CPU ms  share"]
    for stage, seconds in spent.items():
        rows.append(f"  {stage:{width}s} {1000 * seconds[0] / episodes:8.1f} {seconds[0] / total[0]:6.0%} "
                    f"{1000 * seconds[1] / episodes:8.1f} {seconds[1] / total[1]:6.0%}")
    return rows


def full_run(attempts: int, seed: int) -> str:
    """One real `generate` of ``attempts`` attempts, 2 workers, scaled to 8000: the default preset's
    configuration at 8000 or more; fewer cannot fill its captioned splits, and run as ``make dataset N=...``
    does (no configuration file: every collision episode captioned), which makes the same episodes."""
    config = load_config("default" if attempts >= 8000 else None)
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        generate(Path(tmp) / "ds", attempts, 2, seed, config, progress=False)
        seconds = time.perf_counter() - start
    what = "the default preset" if attempts >= 8000 else "make dataset N=" + str(attempts)
    return (f"full generate as {what}, {attempts} attempts, 2 workers: {seconds:.0f} s, {attempts / seconds:.2f} "
            f"episodes/s, {8000 / attempts * seconds / 60:.1f} min scaled to 8000 attempts")


def pipeline_run(episodes: int, workers: int, seed: int, config: GeneratorConfig
                 ) -> tuple[float, list[tuple[int, int]]]:
    """Episodes per second of one `generate`, and the (index, action steps) of its episodes."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "ds"
        start = time.perf_counter()
        generate(out, episodes, workers, seed, config, progress=False)
        rate = episodes / (time.perf_counter() - start)
        steps = []
        for shard in DatasetDir(out).manifest["shards"]:
            with ShardReader(out / shard["file"]) as reader:
                steps += list(zip(reader.column("index").tolist(), reader.column("steps").tolist(), strict=True))
    return rate, steps


def _digests(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def _timed_run(episodes: int, seed: int, config: GeneratorConfig, ray_address: str | None = None
               ) -> tuple[float, dict[str, str]]:
    """Episodes per second of one `generate` into a fresh folder, and its files' digests."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "ds"
        start = time.perf_counter()
        generate(out, episodes, 2, seed, config, progress=False, ray_address=ray_address)
        rate = episodes / (time.perf_counter() - start)
        return rate, _digests(out)


def ray_rows(episodes: int, repeats: int, seed: int, config: GeneratorConfig) -> list[str]:
    """Local pool (2 workers) against 2 Ray actors, warm and cold, interleaved per repetition."""
    import ray

    rates: dict[str, list[float]] = {"local": [], "warm": [], "cold": []}
    identical = True
    for _ in range(repeats):
        rate, local = _timed_run(episodes, seed, config)
        rates["local"].append(rate)
        ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="WARNING")
        try:
            rate, digests = _timed_run(episodes, seed, config, ray_address="local")
        finally:
            ray.shutdown()
        rates["warm"].append(rate)
        identical &= digests == local
        rate, digests = _timed_run(episodes, seed, config, ray_address="local")
        rates["cold"].append(rate)
        identical &= digests == local
    local = statistics.median(rates["local"])

    def versus(kind: str) -> str:
        paired = [r / lo for r, lo in zip(rates[kind], rates["local"], strict=True)]
        return (f"{statistics.median(rates[kind]):.2f} episodes/s; against the local pool's run just before it: "
                f"median {statistics.median(paired):.0%} ({', '.join(f'{p:.0%}' for p in paired)})")

    return [f"ray rows: {episodes} episode attempts, {repeats} repetitions, each the local pool (2 workers), then "
            f"Ray warm, then Ray cold; local pool {local:.2f} episodes/s (median)",
            f"ray, 2 actors, local instance already running: {versus('warm')}",
            f"ray, 2 actors, cold (starting and stopping the local instance): {versus('cold')}",
            "ray shards, manifest and splits: " + ("byte-identical to the local pool's in every run (sha256 of every "
                                                  "file)" if identical else "DIFFERENT from the local pool's")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=96)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--ray-episodes", type=int, default=192, help="episodes of the Ray rows (0: no Ray rows)")
    parser.add_argument("--ray-repeats", type=int, default=5, help="repetitions of the Ray rows")
    parser.add_argument("--stage-episodes", type=int, default=96, help="attempts of the per-stage table (0: none)")
    parser.add_argument("--full", type=int, default=0, metavar="N",
                        help="also time a real generate of N attempts of the default preset (0: not)")
    args = parser.parse_args()
    print(f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.2f} at the start", flush=True)
    config = GeneratorConfig()
    config = dataclasses.replace(config, dataset=dataclasses.replace(config.dataset, shard_size=12))
    seed = 2024
    if args.stage_episodes:
        print("\n".join(stage_rows(seed, args.stage_episodes, config)), flush=True)
    rates: dict[int, list[float]] = {1: [], 2: []}
    floors: dict[int, list[float]] = {1: [], 2: []}
    steps: list[tuple[int, int]] = []
    # Pipeline then floor, for each worker count, in every repetition: the ratio of each pair is
    # taken under the same load (other work on the machine), and the median of the ratios is given.
    for _ in range(args.repeats):
        for workers in (1, 2):
            rate, episode_steps = pipeline_run(args.episodes, workers, seed, config)
            rates[workers].append(rate)
            steps = steps or episode_steps
            floors[workers].append(floor_rate(seed, steps, config, workers))
    print(f"{args.episodes} episode attempts, {len(steps)} written, {args.repeats} runs "
          f"(mean {np.mean([s for _, s in steps]):.0f} action steps + "
          f"{int(config.scene.settle_seconds / 0.002)} settling steps, 3 renders each; "
          f"motion.stop_at_rest={config.motion.stop_at_rest})")
    for w in (1, 2):
        ratios = [p / f for p, f in zip(rates[w], floors[w], strict=True)]
        print(f"{w} worker(s): pipeline {statistics.median(rates[w]):.2f} episodes/s, floor (physics + renders "
              f"only) {statistics.median(floors[w]):.2f} episodes/s (medians), ratio median "
              f"{statistics.median(ratios):.0%} ({', '.join(f'{r:.0%}' for r in ratios)})")
    print(f"default preset estimate (2 workers): {8000 / statistics.median(rates[2]) / 60:.1f} min "
          "for 8000 attempts", flush=True)
    if args.full:
        print(full_run(args.full, seed), flush=True)
    if args.ray_episodes and importlib.util.find_spec("ray") is not None:
        print("\n".join(ray_rows(args.ray_episodes, args.ray_repeats, seed, config)))
    elif args.ray_episodes:
        print("ray rows left out: Ray is not installed (pip install -e '.[ray]')")
    print(f"load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
