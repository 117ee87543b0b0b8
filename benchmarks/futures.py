"""What the futures cost and what the noise decides: rollouts per second, the share of a rollout in
physics, the time of ``bila-sim futures`` beside generation's, and the outcome's stability by noise level.

Run: ``MUJOCO_GL=egl LP_NUM_THREADS=1 .venv/bin/python benchmarks/futures.py [--episodes 256] [--repeats 3]``
(writes benchmarks/results/futures.txt with ``--out``).

1. Speed: the same ``--episodes`` attempts generated, then given their futures with the default
   configuration's rollout counts (`bila_sim.episode.futures.FuturesOptions`), both with 2 workers,
   ``--repeats`` times; medians, and the ratio (generation + futures) / generation, which ``make dataset``
   must keep at most 2.5.
2. Where a rollout's time goes: one shard's futures under cProfile, by function (the profiler slows
   Python more than MuJoCo, so the physics share is a lower bound).
3. Stability by noise level: for every episode of cam/val and cam/test, 6 noisy rollouts at each of four
   noise models; the share of episodes whose every rollout has the nominal's collision label, primary
   obstacle, consequence set, and all three (`Futures.stable`).
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import shutil
import statistics
import subprocess
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")

from bila_sim.config import GeneratorConfig  # noqa: E402
from bila_sim.data.futures import _Job, futures, make_futures  # noqa: E402
from bila_sim.data.generate import generate  # noqa: E402
from bila_sim.data.replay import made_with, settled_scene, stored_plan  # noqa: E402
from bila_sim.data.shards import DatasetDir  # noqa: E402
from bila_sim.episode.futures import (  # noqa: E402
    Futures,
    FuturesOptions,
    rollout_noise,
    run_rollout,
)

LEVELS = ((0.001, 0.5, 0.0005), (0.003, 2.0, 0.002), (0.005, 3.0, 0.003), (0.010, 5.0, 0.005))
"""(position sd m, yaw sd degrees, release sd m) of the noise models compared; the second is the default."""


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def speed(folder: Path, episodes: int, repeats: int) -> list[str]:
    """Generation and futures times (2 workers) over ``repeats`` runs."""
    gen, fut, rollouts = [], [], 0
    for r in range(repeats):
        out = folder / f"speed-{r}"
        start = time.perf_counter()
        generate(out, episodes, 2, 0, GeneratorConfig(), progress=False)
        gen.append(time.perf_counter() - start)
        start = time.perf_counter()
        summary = futures(out, workers=2, progress=False)
        fut.append(time.perf_counter() - start)
        rollouts = summary.stats.rollouts
        if r < repeats - 1:
            shutil.rmtree(out)
    g, f = statistics.median(gen), statistics.median(fut)
    return [f"speed, 2 workers, {episodes} attempts, {repeats} runs (medians):",
            f"  generate: {g:.1f} s ({', '.join(f'{x:.1f}' for x in gen)})",
            f"  futures with the default counts: {f:.1f} s ({', '.join(f'{x:.1f}' for x in fut)}) for {rollouts} "
            f"rollouts (the nominal ones included): {rollouts / f:.1f} rollouts/s",
            f"  (generate + futures) / generate: {(g + f) / g:.2f} (make dataset's budget: 2.5)"]


def profile(data: Path) -> list[str]:
    """Where one shard's rollouts spend their time, under cProfile."""
    d = DatasetDir(data)
    shard = d.manifest["shards"][0]
    job = _Job(str(d.path), shard["file"], shard["sha256"], (5,) * shard["episodes"], d.seed)
    profiler = cProfile.Profile()
    cpu = time.process_time()
    profiler.enable()
    _, _, stats = make_futures(job)
    profiler.disable()
    cpu = time.process_time() - cpu
    table = pstats.Stats(profiler).stats  # (file, line, function) -> (calls, calls, own time, cumulative, callers)
    total = sum(v[2] for v in table.values())
    parts = {"mj_step (physics)": lambda key: "mj_step" in key[2],
             "contact and pose recording (bila_sim/episode/events.py)": lambda key: key[0].endswith("events.py"),
             "scene rebuild (spec, compile, settle)": lambda key: "compile" in key[2] or key[0].endswith(
                 ("scene.py", "layout.py", "furniture.py", "assets.py"))}
    lines = [f"one shard under cProfile: {stats.rollouts} rollouts of {shard['episodes']} episodes, "
             f"{cpu / stats.rollouts * 1000:.1f} ms CPU per rollout with the profiler on"]
    for name, belongs in parts.items():
        own = sum(v[2] for key, v in table.items() if belongs(key))
        lines.append(f"  {name}: {own / total:.1%} of the profiled time (own time of its functions)")
    return lines


def stability(data: Path) -> list[str]:
    """The share of cam/val and cam/test episodes whose 6 noisy rollouts all agree with the nominal, by level."""
    d = DatasetDir(data)
    config = made_with(d)
    splits = d.splits()["cam"]
    indices = sorted([*splits["val"], *splits["test"]])
    lines = [f"stability of cam/val + cam/test ({len(indices)} episodes), 6 noisy rollouts per episode and level:",
             "  position sd, yaw sd, release sd: collision label / primary obstacle / consequence set / all the same"]
    for position, yaw, release in LEVELS:
        options = FuturesOptions(position_sd=position, yaw_sd=yaw, release_sd=release)
        same = {"collision": 0, "primary": 0, "consequences": 0, "all": 0}
        for k in indices:
            record = d.record(k)
            scene, _ = settled_scene(d.seed, k, config, record.initial_qpos)
            try:
                plan = stored_plan(record)
                rollouts = tuple(run_rollout(scene, plan, config.motion, r, rollout_noise(d.seed, k, r, options))
                                 for r in range(7))
            finally:
                scene.close()
            f = Futures(k, rollouts)
            nominal = f.nominal
            same["collision"] += all(x.collision == nominal.collision for x in f.facts)
            same["primary"] += all(x.primary == nominal.primary for x in f.facts)
            same["consequences"] += all(x.consequences == nominal.consequences for x in f.facts)
            same["all"] += f.stable
        n = len(indices)
        lines.append(f"  {position * 1000:g} mm, {yaw:g} degrees, {release * 1000:g} mm: "
                     + " / ".join(f"{same[key] / n:.1%}" for key in ("collision", "primary", "consequences", "all")))
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, help="also write the report here")
    args = parser.parse_args()
    revision = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent).stdout.strip()
    header = [f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, revision {revision or 'unknown'}, {os.cpu_count()} "
              f"cores, load average {_load()} at the start"]
    with tempfile.TemporaryDirectory() as tmp:
        lines = speed(Path(tmp), args.episodes, args.repeats)
        data = Path(tmp) / f"speed-{args.repeats - 1}"
        lines += profile(data) + stability(data)
    lines = [*header, *lines, f"load average {_load()} at the end"]
    print("\n".join(lines))
    if args.out:
        args.out.write_text("\n".join(lines) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
