"""How many episodes glibc's SSE2 variants of its maths functions change: the one difference between
this machine and a CPU without FMA or AVX2 that the simulation cannot rule out.

Run: ``MUJOCO_GL=egl .venv/bin/python benchmarks/glibc_variants.py > benchmarks/results/glibc-variants.txt``
(``--episodes N``, default 300; ``--seed S``)

The same dataset is generated twice with 2 workers, once as this machine computes and once with
glibc told to take its variants for CPUs without AVX2 and FMA (``GLIBC_TUNABLES``); MuJoCo calls
glibc's ``sin``, ``cos``, ``exp``, ... inside every physics step, and those variants differ in rare
last bits (benchmarks/results/numerics.txt), which a chaotic contact can grow into another
settled pose or outcome. The output counts the episodes whose stored bytes differ and names them.
numpy's and OpenCV's SIMD loops, BLAS kernels and thread counts change nothing
(tests/sim/test_same_bits.py); docs/reproducibility.md discusses it.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

from bila_sim.data.shards import DatasetDir

OLD_GLIBC = {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA"}


def _generate(out: Path, episodes: int, seed: int, extra: dict[str, str]) -> None:
    env = {**os.environ, "MUJOCO_GL": "egl", "LP_NUM_THREADS": "1", **extra}
    subprocess.run([sys.executable, "-m", "bila_sim.cli", "generate", "--out", str(out), "--episodes",
                    str(episodes), "--workers", "2", "--seed", str(seed)], env=env, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        here, old = Path(tmp) / "this-cpu", Path(tmp) / "old-glibc"
        _generate(here, args.episodes, args.seed, {})
        _generate(old, args.episodes, args.seed, OLD_GLIBC)
        a, b = DatasetDir(here).episode_digests(), DatasetDir(old).episode_digests()
    differ = sorted(k for k in a if a[k] != b.get(k))
    print(f"# {datetime.date.today()}, {platform.machine()}, {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.2f}, {platform.libc_ver()[0]} {platform.libc_ver()[1]}")
    print(f"seed {args.seed}: {len(a)} episodes as this CPU computes, {len(b)} with {OLD_GLIBC['GLIBC_TUNABLES']}")
    print(f"episodes whose stored bytes differ: {len(differ)} of {len(a)} ({len(differ) / max(len(a), 1):.1%})"
          + (f": {', '.join(map(str, differ))}" if differ else ""))


if __name__ == "__main__":
    main()
