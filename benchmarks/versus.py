"""Generation speed of this tree against an earlier revision, on the same episodes.

Run: ``MUJOCO_GL=egl LP_NUM_THREADS=1 .venv/bin/python benchmarks/versus.py REV [--episodes 64]``

A change to what an episode records (events, outcomes, captions, the shard
schema) must not make generation much slower. This exports ``REV`` with
``git archive`` and times ``bila-sim generate`` of the same episode attempts
(same seed, default configuration, one worker) from that tree and from this
one, alternating them in every repetition so that the machine's load affects
both alike. The ratio reported is the median over repetitions of this tree's
rate against ``REV``'s rate in the same repetition (above 100 %: faster now).
Both trees sample the same scenes and simulate the same physics, so the
difference is the cost of what is recorded and written.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def export(rev: str, into: Path) -> Path:
    """The files of ``rev`` (no .git) under ``into``; its git revision then reads "unknown"."""
    archive = into / "tree.tar"
    subprocess.run(["git", "archive", "--format=tar", "-o", str(archive), rev], cwd=ROOT, check=True)
    tree = into / "tree"
    with tarfile.open(archive) as tar:
        tar.extractall(tree, filter="data")
    return tree


def timed_generate(tree: Path, out: Path, episodes: int, seed: int) -> float:
    """Episodes per second of one ``bila-sim generate`` run from ``tree``'s sources."""
    env = {**os.environ, "PYTHONPATH": str(tree), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
           "LP_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    command = [sys.executable, "-m", "bila_sim.cli", "generate", "--out", str(out), "--episodes", str(episodes),
               "--workers", "1", "--seed", str(seed)]
    start = time.perf_counter()
    done = subprocess.run(command, env=env, cwd=tree, capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"generate from {tree} failed:\n{done.stderr[-2000:]}")
    return episodes / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rev", help="the earlier revision (a commit, tag or branch)")
    parser.add_argument("--episodes", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=2024)
    args = parser.parse_args()
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                          check=True).stdout.strip()
    base = subprocess.run(["git", "rev-parse", "--short", args.rev], cwd=ROOT, capture_output=True, text=True,
                          check=True).stdout.strip()
    print(f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.2f} at the start", flush=True)
    rates: dict[str, list[float]] = {"base": [], "this": []}
    with tempfile.TemporaryDirectory() as tmp:
        trees = {"base": export(args.rev, Path(tmp)), "this": ROOT}
        for k in range(args.repeats):
            for name in ("base", "this") if k % 2 == 0 else ("this", "base"):
                rates[name].append(timed_generate(trees[name], Path(tmp) / f"{name}-{k}", args.episodes, args.seed))
    paired = [t / b for t, b in zip(rates["this"], rates["base"], strict=True)]
    print(f"{args.episodes} episode attempts per run, 1 worker, {args.repeats} repetitions alternating the trees")
    print(f"{base} ({args.rev}): {statistics.median(rates['base']):.2f} episodes/s (median)")
    print(f"this tree (HEAD {head} and its working changes): {statistics.median(rates['this']):.2f} episodes/s "
          "(median)")
    print(f"this tree against {base}, paired per repetition: median {statistics.median(paired):.0%} "
          f"({', '.join(f'{p:.0%}' for p in paired)})")
    print(f"load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
