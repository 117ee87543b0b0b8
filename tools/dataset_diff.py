"""Where two datasets of the same command differ: every file, shard attribute and stored array.

Usage: ``.venv/bin/python tools/dataset_diff.py DIR_A DIR_B``

For finding where the numbers of two machines (or BLAS kernels, thread counts, SIMD settings)
first diverge (docs/reproducibility.md): it lists the files whose bytes differ, then for each
shard of the same name the attributes and the arrays that differ, with how many elements, the
first differing index and the largest difference. Exit status 0 when everything is equal, 1 if not.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import h5py
import numpy as np

from bila_sim.data.shards import sha256_file


def _array_difference(name: str, a: np.ndarray, b: np.ndarray) -> str | None:
    if a.shape != b.shape or a.dtype != b.dtype:
        return f"{name}: shape/dtype {a.shape} {a.dtype} against {b.shape} {b.dtype}"
    if a.dtype.kind in "OSU":
        differ = [i for i, (x, y) in enumerate(zip(a.ravel(), b.ravel(), strict=True))
                  if not np.array_equal(np.asarray(x), np.asarray(y))]
        return f"{name}: {len(differ)} of {a.size} entries differ, first at {differ[0]}" if differ else None
    equal = (a == b) | (np.isnan(a) & np.isnan(b)) if a.dtype.kind == "f" else a == b
    if equal.all():
        return None
    where = np.argwhere(~equal)
    x, y = a.astype(float), b.astype(float)
    finite = ~equal & np.isfinite(x) & np.isfinite(y)
    largest = float(np.abs(x[finite] - y[finite]).max()) if finite.any() else float("nan")
    return (f"{name}: {len(where)} of {a.size} elements differ, first at {tuple(where[0].tolist())}, "
            f"largest difference {largest:.3g}")


def shard_differences(a: Path, b: Path) -> list[str]:
    """The attributes and arrays of two shards that differ, one line each."""
    out = []
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        for key in sorted(set(fa.attrs) | set(fb.attrs)):
            if not np.array_equal(np.asarray(fa.attrs.get(key)), np.asarray(fb.attrs.get(key))):
                out.append(f"attribute {key} differs")
        names: list[str] = []
        fa.visititems(lambda name, obj: names.append(name) if isinstance(obj, h5py.Dataset) else None)
        for name in names:
            if name not in fb:
                out.append(f"{name}: only in {a}")
            elif line := _array_difference(name, fa[name][()], fb[name][()]):
                out.append(line)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("a", type=Path)
    parser.add_argument("b", type=Path)
    args = parser.parse_args(argv)
    for folder in (args.a, args.b):
        if not folder.is_dir():
            print(f"dataset_diff: {folder} is not a folder; give two dataset folders", file=sys.stderr)
            return 2
    files = sorted({p.name for p in args.a.iterdir()} | {p.name for p in args.b.iterdir()})
    differ = [f for f in files if not ((args.a / f).is_file() and (args.b / f).is_file()
                                       and sha256_file(args.a / f) == sha256_file(args.b / f))]
    for name in differ:
        print(f"{name}: differs")
        if name.endswith(".h5") and (args.a / name).is_file() and (args.b / name).is_file():
            for line in shard_differences(args.a / name, args.b / name):
                print(f"  {line}")
    print(f"{len(differ)} of {len(files)} files differ")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
