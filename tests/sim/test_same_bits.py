"""Same seed, same bits on any machine: the bake and a 48-episode dataset under several numerical back ends.

OpenBLAS picks a kernel per CPU (OPENBLAS_CORETYPE forces one) and sums with as many threads
as it is given; glibc, numpy, OpenCV and llvmpipe pick SIMD code per CPU too. A result that
depends on any of them would differ on another machine. Each back end runs in its own
interpreter (the choices are made when the libraries load), which first reports what it really
got, so a test cannot pass by running the same back end three times. glibc's own variants for
old CPUs are left out of the dataset's comparison: inside MuJoCo they change about one episode
in a hundred (measured by benchmarks/glibc_variants.py), a limit docs/reproducibility.md states.
The committed `bila_sim/assets/`
and `tests/sim/same_bits.json` (the 48-episode dataset's content digest, written by
``tools/same_bits.py``) are the machine-independent references.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from bila_sim.data import DatasetDir
from bila_sim.data.shards import sha256_file
from bila_sim.world import assets

KERNELS = ("Haswell", "Sandybridge", "Prescott")
"""AVX2 with FMA, AVX without FMA, and SSE (this OpenBLAS reports Prescott's kernel as Katmai).
Each runs on any x86-64 CPU that MuJoCo runs on; the AVX-512 kernel is left out, since a CPU
without AVX-512 cannot run it."""

NEEDS = {"Haswell": {"avx2", "fma"}, "Sandybridge": {"avx"}, "Prescott": {"pni"}}
"""The CPU flags (/proc/cpuinfo) each kernel's instructions need (pni is SSE3)."""

THREADS = (1, 2)
REFERENCE = json.loads(Path(__file__).with_name("same_bits.json").read_text())
"""The dataset to generate (attempts, seed, workers) and its digests, written by tools/same_bits.py."""


def _old_cpu(libm: bool = True) -> dict[str, str]:
    """Settings that make this machine compute as a CPU without FMA, AVX2 or AVX-512 would, as far as
    each library lets: numpy and OpenCV switch off their dispatched SIMD loops, llvmpipe renders
    with 128-bit vectors, and (with ``libm``) glibc's libm takes its SSE2 variants of sin, cos and
    exp. Those variants differ in rare last bits inside MuJoCo's physics, which change about one
    episode in a hundred (benchmarks/results/glibc-variants.txt): the datasets are compared
    without them, the bake (which computes its own way) with them."""
    import cv2
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    dispatched = [name.strip("*?") for name in cv2.getCPUFeaturesLine().split() if name.startswith("*")]
    return {**({"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA"} if libm else {}),
            "NPY_DISABLE_CPU_FEATURES": " ".join(f for f in __cpu_dispatch__ if __cpu_features__.get(f)),
            "OPENCV_CPU_DISABLE": ",".join(dispatched), "LP_NATIVE_VECTOR_WIDTH": "128"}


_PROBE = ("import json, sys, threadpoolctl, numpy, cv2\n"
          "from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__\n"
          "blas = [i for i in threadpoolctl.threadpool_info() if i['internal_api'] == 'openblas']\n"
          "print(json.dumps({'blas': [(i['architecture'], i['num_threads'], i['filepath']) for i in blas],\n"
          "                  'numpy_simd': [f for f in __cpu_dispatch__ if __cpu_features__.get(f)],\n"
          "                  'opencv': cv2.getCPUFeaturesLine()}), flush=True)\n"
          "from bila_sim.cli import main\n"
          "sys.exit(main(sys.argv[1:]))\n")


def _cpu_flags() -> set[str]:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("flags"):
            return set(line.split(":", 1)[1].split())
    return set()


def run_under(kernel: str, threads: int, *args: str, old_cpu: bool = False, old_libm: bool = True) -> str:
    """Run ``bila-sim ARGS`` with OpenBLAS forced to ``kernel`` and ``threads`` (and, with
    ``old_cpu``, the `_old_cpu` settings, glibc's old variants with ``old_libm``); the name of the
    back end it reports running on."""
    missing = NEEDS[kernel] - _cpu_flags()
    if missing:
        pytest.skip(f"this CPU cannot run OpenBLAS's {kernel} kernel (no {', '.join(sorted(missing))})")
    env = {**os.environ, "OPENBLAS_CORETYPE": kernel, "OPENBLAS_NUM_THREADS": str(threads),
           "MUJOCO_GL": "egl", "LP_NUM_THREADS": "1", **(_old_cpu(old_libm) if old_cpu else {})}
    done = subprocess.run([sys.executable, "-c", _PROBE, *args], env=env, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    probe = json.loads(done.stdout.splitlines()[0])
    # numpy's OpenBLAS names the kernel; OpenCV may bring a copy of its own, of another version
    (architecture, _), = [(a, t) for a, t, path in probe["blas"] if "numpy" in path]
    assert all(t == threads for _, t, _ in probe["blas"]), f"OpenBLAS does not run {threads} threads: {probe['blas']}"
    if old_cpu:
        assert probe["numpy_simd"] == [], f"numpy still dispatches {probe['numpy_simd']}"
        enabled = [f for f in probe["opencv"].split() if f.startswith("*") and not f.endswith("?")]
        assert not enabled, f"OpenCV still dispatches {enabled}"
    return f"OpenBLAS {architecture}, {threads} thread(s)" + (", as an old CPU" if old_cpu else "")


def tree(root: Path) -> dict[str, str]:
    """sha256 of every file under ``root``, by relative path."""
    return {str(p.relative_to(root)): sha256_file(p) for p in sorted(root.rglob("*")) if p.is_file()}


def _differing(a: dict[str, str], b: dict[str, str]) -> list[str]:
    return sorted(name for name in a.keys() | b.keys() if a.get(name) != b.get(name))


def test_the_bake_is_the_committed_assets_under_every_blas_kernel_and_thread_count(tmp_path):
    committed = tree(assets.ASSET_DIR)
    backends = set()
    for kernel in KERNELS:
        for threads in THREADS:
            out = tmp_path / f"{kernel}-{threads}"
            backend = run_under(kernel, threads, "assets", "--out", str(out), old_cpu=kernel == KERNELS[-1])
            backends.add(backend.split(",")[0])
            differ = _differing(committed, tree(out))
            assert not differ, f"{backend} bakes other bytes than bila_sim/assets/ holds: {differ[:5]}"
    assert len(backends) == len(KERNELS), f"the kernels asked for ran as only {sorted(backends)}"


def check_datasets(tmp_path: Path, backends: list[tuple[str, int, bool]]) -> None:
    """Generate the reference's dataset under each (kernel, threads, old CPU) back end: every file
    the same under each, and every episode's digest the committed reference's."""
    trees = {}
    for kernel, threads, old_cpu in backends:
        out = tmp_path / f"{kernel}-{threads}-{old_cpu}"
        backend = run_under(kernel, threads, "generate", "--out", str(out),
                            "--episodes", str(REFERENCE["episodes_attempted"]), "--workers", str(REFERENCE["workers"]),
                            "--seed", str(REFERENCE["seed"]), old_cpu=old_cpu, old_libm=False)
        trees[backend] = (out, tree(out))
    assert len({name.split(",")[0] for name in trees}) == len(KERNELS), sorted(trees)
    (first, (folder, files)), *rest = trees.items()
    for backend, (_, other) in rest:
        assert other == files, f"{backend} wrote other files than {first}: {_differing(files, other)}"
    data = DatasetDir(folder)
    digests = {str(k): v for k, v in data.episode_digests().items()}
    differ = sorted(_differing(REFERENCE["episodes"], digests), key=int)
    assert not differ, (f"episodes {differ} differ from tests/sim/same_bits.json: if generation changed on purpose, "
                        "run `.venv/bin/python tools/same_bits.py` and commit it; if not, this machine computes "
                        "other bits (docs/reproducibility.md)")
    assert data.content_sha256() == REFERENCE["content_sha256"]


def test_a_dataset_is_the_same_under_three_kernels_both_thread_counts_and_as_an_old_cpu(tmp_path):
    check_datasets(tmp_path, [(KERNELS[0], 1, False), (KERNELS[1], 2, False), (KERNELS[2], 1, True)])


@pytest.mark.slow
def test_a_dataset_is_the_same_under_every_kernel_and_thread_count(tmp_path):
    check_datasets(tmp_path, [(k, t, False) for k in KERNELS for t in THREADS] + [(KERNELS[-1], 2, True)])
