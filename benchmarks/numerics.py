"""How often elementary functions give other last bits on the same machine with other SIMD code.

Run: ``.venv/bin/python benchmarks/numerics.py > benchmarks/results/numerics.txt``

The same arguments go to numpy's functions with its dispatched SIMD loops on and off
(``NPY_DISABLE_CPU_FEATURES``), and to Python's `math` (the C library) with glibc's FMA and
AVX2 variants on and off (``GLIBC_TUNABLES``), each in its own interpreter; the table counts
the results that differ in any bit. It is why `bila_sim.world.canonical.libm` exists
(docs/reproducibility.md).
"""

from __future__ import annotations

import datetime
import json
import os
import subprocess
import sys

import numpy as np

N_NUMPY, N_MATH, SEED = 1_000_000, 300_000, 0

_WORKER = r"""
import hashlib, json, math, sys
import numpy as np
n_numpy, n_math, seed = (int(a) for a in sys.argv[1:4])
rng = np.random.default_rng(seed)
x, y = rng.uniform(-7, 7, n_numpy), rng.uniform(-1, 1, n_numpy)
positive, f32 = np.abs(x) + 1e-3, rng.uniform(-20, 0, n_numpy).astype(np.float32)
numpy = {"exp": np.exp(x), "log": np.log(positive), "sin": np.sin(x), "cos": np.cos(x), "tan": np.tan(x),
         "arcsin": np.arcsin(y), "arccos": np.arccos(y), "arctan2": np.arctan2(y, x), "sqrt": np.sqrt(positive),
         "exp (float32)": np.exp(f32)}
xs, ys, ps = x[:n_math].tolist(), y[:n_math].tolist(), positive[:n_math].tolist()
libm = {"exp": list(map(math.exp, xs)), "log": list(map(math.log, ps)), "sin": list(map(math.sin, xs)),
        "cos": list(map(math.cos, xs)), "tan": list(map(math.tan, xs)), "asin": list(map(math.asin, ys)),
        "acos": list(map(math.acos, ys)), "atan2": list(map(math.atan2, ys, xs))}
np.savez(sys.argv[4], **{"numpy " + k: v for k, v in numpy.items()},
         **{"math " + k: np.array(v) for k, v in libm.items()})
"""


def _run(path: str, **env: str) -> dict[str, np.ndarray]:
    subprocess.run([sys.executable, "-c", _WORKER, str(N_NUMPY), str(N_MATH), str(SEED), path],
                   env={**os.environ, **env}, check=True)
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def main() -> None:
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    simd = [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]
    tmp = os.environ.get("TMPDIR", "/tmp")
    base = _run(f"{tmp}/numerics-base.npz")
    plain_numpy = _run(f"{tmp}/numerics-numpy.npz", NPY_DISABLE_CPU_FEATURES=" ".join(simd))
    plain_glibc = _run(f"{tmp}/numerics-glibc.npz", GLIBC_TUNABLES="glibc.cpu.hwcaps=-AVX2,-FMA")
    print(f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC, {os.cpu_count()} cores, "
          f"numpy {np.__version__}, numpy SIMD dispatched here: {json.dumps(simd)}")
    print(f"numpy: {N_NUMPY:,} arguments, results that differ with numpy's dispatch off")
    for name in (k for k in base if k.startswith("numpy ")):
        print(f"  {name[6:]:>14}: {int((base[name] != plain_numpy[name]).sum()):>7,} "
              f"({(base[name] != plain_numpy[name]).mean():.2%})")
    print(f"math (glibc): {N_MATH:,} arguments, results that differ with glibc's FMA and AVX2 variants off")
    for name in (k for k in base if k.startswith("math ")):
        print(f"  {name[5:]:>14}: {int((base[name] != plain_glibc[name]).sum()):>7,} "
              f"({(base[name] != plain_glibc[name]).mean():.3%})")


if __name__ == "__main__":
    main()
