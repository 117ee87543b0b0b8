"""Speed of dataset generation against its floor.

Run: ``MUJOCO_GL=egl LP_NUM_THREADS=1 .venv/bin/python benchmarks/generate.py [--episodes 96]``

In one run it measures episodes per second of the full pipeline
(`bila_sim.data.generate.generate`: scene sampling, settling, rendering, policy,
action, events, captions, encoding, compression, HDF5) with 1 and 2 workers,
and the floor for the same episodes: only the physics steps those episodes
took (settling plus action, ``mj_step`` alone) and only the renders they made
(three 224x224 frames), in as many processes. The ratio pipeline / floor says
how much of the time is spent on the irreducible work.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing as mp
import os
import statistics
import tempfile
import time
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=96)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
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
          "for 8000 attempts")


if __name__ == "__main__":
    main()
