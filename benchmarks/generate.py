"""Speed of dataset generation against its floor.

Run: ``MUJOCO_GL=egl LP_NUM_THREADS=1 .venv/bin/python benchmarks/generate.py [--episodes 96]``

In one run it measures episodes per second of the full pipeline
(`bila_sim.data.generate.generate`: scene sampling, settling, rendering, policy,
action, events, captions, encoding, compression, HDF5) with 1 and 2 workers,
and the floor for the same episodes: only the physics steps those episodes
took (settling plus action, ``mj_step`` alone) and only the renders they made
(three 224x224 frames), in as many processes. The ratio pipeline / floor says
how much of the time is spent on the irreducible work.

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
import hashlib
import importlib.util
import multiprocessing as mp
import os
import statistics
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from bila_sim.config import GeneratorConfig  # noqa: E402
from bila_sim.data.generate import episode_rng, generate  # noqa: E402
from bila_sim.data.shards import DatasetDir  # noqa: E402
from bila_sim.world.scene import HEAD_CAMERA, TARGET_CAMERA, sample_scene  # noqa: E402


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
    args = parser.parse_args()
    print(f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.2f} at the start", flush=True)
    config = GeneratorConfig()
    config = dataclasses.replace(config, dataset=dataclasses.replace(config.dataset, shard_size=12))
    seed = 2024
    rates = {1: [], 2: []}
    steps = []
    for _ in range(args.repeats):
        for workers in (1, 2):
            with tempfile.TemporaryDirectory() as tmp:
                out = Path(tmp) / "ds"
                start = time.perf_counter()
                generate(out, args.episodes, workers, seed, config, progress=False)
                rates[workers].append(args.episodes / (time.perf_counter() - start))
                if not steps:
                    data = DatasetDir(out)
                    for shard in data.manifest["shards"]:
                        from bila_sim.data.shards import ShardReader

                        with ShardReader(out / shard["file"]) as r:
                            steps += list(zip(r.column("index").tolist(), r.column("steps").tolist(),
                                              strict=True))
    floors = {w: statistics.median(floor_rate(seed, steps, config, w) for _ in range(args.repeats))
              for w in (1, 2)}
    print(f"{args.episodes} episode attempts, {len(steps)} written, median of {args.repeats} runs "
          f"(mean {np.mean([s for _, s in steps]):.0f} action steps + "
          f"{int(config.scene.settle_seconds / 0.002)} settling steps, 3 renders each)")
    for w in (1, 2):
        pipeline = statistics.median(rates[w])
        print(f"{w} worker(s): pipeline {pipeline:.2f} episodes/s, floor (physics + renders only) "
              f"{floors[w]:.2f} episodes/s, ratio {pipeline / floors[w]:.0%}")
    print(f"default preset estimate (2 workers): {8000 / statistics.median(rates[2]) / 60:.1f} min "
          "for 8000 attempts", flush=True)
    if args.ray_episodes and importlib.util.find_spec("ray") is not None:
        print("\n".join(ray_rows(args.ray_episodes, args.ray_repeats, seed, config)))
    elif args.ray_episodes:
        print("ray rows left out: Ray is not installed (pip install -e '.[ray]')")
    print(f"load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
