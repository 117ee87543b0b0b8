"""Numbers that come out the same on every machine: the rules of the asset bake and the
simulator's arithmetic.

A number must not depend on the CPU, the BLAS kernel or the thread count, or a fresh
machine's ``make assets`` gives another asset and its datasets other episodes. Three things
break that unless they are pinned down (docs/reproducibility.md says why each rule exists):

- **Answers that are not unique.** A body whose principal moments are equal has no
  preferred principal axes, and a reflection matrix has no quaternion: an eigen-solver
  returns whatever its arithmetic lands on. `principal_frame` chooses one frame by rule
  where moments are within `MOMENT_RTOL`; `rotation_quat` refuses improper rotations.
- **Last bits.** LAPACK and BLAS kernels (OpenBLAS picks one per CPU) sum in different
  orders and with or without FMA. The eigen-solver here is plain Python floating point
  (IEEE double: +, -, *, /, sqrt, all correctly rounded, so the same on any machine);
  `stored` snaps numbers below `ZERO_ABS` to 0 and rounds the rest to `SIGNIFICANT_DIGITS`;
  `matmul`, `norm` and `fixed_sum` replace numpy's BLAS and SIMD products and sums.
- **Elementary functions.** numpy's SIMD ``exp``, ``arccos``, ... differ from the C library's
  in the last bit on CPUs with AVX-512; `libm` calls the C library instead.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable

import mujoco
import numpy as np

SIGNIFICANT_DIGITS = 9
"""Every stored float keeps 9 significant digits: far finer than any physics it sets, and
coarse enough that last-bit noise (about 1e-16 relative) changes a digit almost never."""

ZERO_ABS = 1e-12
"""A stored value smaller than this in magnitude is written as exactly 0. Positions are in
metres, inertia in kg m^2 (the smallest real moment in the catalogue is about 1e-6), quaternion
components are unitless: the noise that makes a true 0 come out as 1e-18 is below it, every real
value above it."""

MOMENT_RTOL = 1e-4
"""Principal moments closer than this, relative to the largest, count as equal: the body is
symmetric there (rounding vertices to the 1e-5 m grid breaks exact symmetry at about 1e-6), and
its axes in that plane are chosen by rule instead of by the solver."""

OFF_DIAGONAL_RTOL = 1e-6
"""Products of inertia below this fraction of the trace are the noise of a symmetric shape (its
mesh is symmetric only to the vertex grid) and are set to 0, which keeps its frame the identity."""

ORTHONORMAL_TOL = 1e-9
"""How far a 3x3 matrix may be from orthonormal and still count as a rotation."""

_JACOBI_SWEEPS = 64


def stored(x: float) -> float:
    """``x`` as the bake writes it: 0.0 below `ZERO_ABS`, else `SIGNIFICANT_DIGITS` significant digits."""
    x = float(x)
    if abs(x) < ZERO_ABS:
        return 0.0
    return float(f"{x:.{SIGNIFICANT_DIGITS}g}") + 0.0  # + 0.0 turns -0.0 into 0.0


def stored_list(values: Iterable[float] | np.ndarray) -> list[float]:
    """`stored` of every value, flattened."""
    return [stored(v) for v in np.asarray(values, float).ravel()]


def symmetric_eigen(matrix: np.ndarray) -> tuple[list[float], list[list[float]]]:
    """Eigenvalues (ascending) and unit eigenvectors (columns, ``vectors[i][k]``) of a symmetric 3x3.

    Cyclic Jacobi rotations in plain Python floats, so no LAPACK or BLAS kernel is involved and the
    bits are the same on every machine.
    """
    a = [[float(matrix[i][j]) for j in range(3)] for i in range(3)]
    for i, j in ((0, 1), (0, 2), (1, 2)):
        a[i][j] = a[j][i] = (a[i][j] + a[j][i]) / 2
    v = [[1.0 if i == j else 0.0 for j in range(3)] for i in range(3)]
    for _ in range(_JACOBI_SWEEPS):
        off = abs(a[0][1]) + abs(a[0][2]) + abs(a[1][2])
        if off <= 1e-18 * (abs(a[0][0]) + abs(a[1][1]) + abs(a[2][2])):
            break
        for p, q in ((0, 1), (0, 2), (1, 2)):
            if a[p][q] == 0.0:
                continue
            theta = (a[q][q] - a[p][p]) / (2 * a[p][q])
            t = math.copysign(1.0, theta) / (abs(theta) + math.sqrt(theta * theta + 1))
            c = 1 / math.sqrt(t * t + 1)
            s = t * c
            for k in range(3):  # A <- A J (columns p, q)
                akp, akq = a[k][p], a[k][q]
                a[k][p], a[k][q] = c * akp - s * akq, s * akp + c * akq
            for k in range(3):  # A <- J^T A (rows p, q)
                apk, aqk = a[p][k], a[q][k]
                a[p][k], a[q][k] = c * apk - s * aqk, s * apk + c * aqk
            a[p][q] = a[q][p] = 0.0
            for k in range(3):
                vkp, vkq = v[k][p], v[k][q]
                v[k][p], v[k][q] = c * vkp - s * vkq, s * vkp + c * vkq
    order = sorted(range(3), key=lambda k: (a[k][k], k))
    return [a[k][k] for k in order], [[v[i][k] for k in order] for i in range(3)]


def _unit(x: list[float]) -> list[float]:
    n = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
    return [c / n for c in x]


def _cross(a: list[float], b: list[float]) -> list[float]:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _positive(axis: list[float]) -> list[float]:
    """``axis`` or its negative, whichever has its largest-magnitude component (first on ties) positive."""
    big = max(range(3), key=lambda k: (abs(axis[k]), -k))
    return axis if axis[big] > 0 else [-c for c in axis]


def _symmetric_axes(unique: list[float]) -> tuple[list[float], list[float]]:
    """Two axes completing ``unique`` (a unit vector) to an orthonormal frame, by rule.

    The first is the object axis least aligned with ``unique`` (x before y before z on ties),
    made orthogonal to it; the second is ``unique`` x first.
    """
    k = min(range(3), key=lambda i: (abs(unique[i]), i))
    e = [1.0 if i == k else 0.0 for i in range(3)]
    first = _unit([e[i] - unique[k] * unique[i] for i in range(3)])
    return first, _cross(unique, first)


def principal_frame(tensor: np.ndarray) -> tuple[list[float], list[list[float]]]:
    """Principal moments and a rotation whose columns are their axes, the same on every machine.

    - Products of inertia below `OFF_DIAGONAL_RTOL` of the trace are 0; a diagonal tensor keeps
      the identity frame and its diagonal as the moments.
    - Otherwise, moments within `MOMENT_RTOL` of each other are equal and replaced by their mean. All three
      equal: the identity frame. Two equal: the distinct moment's axis is exact, the other two
      come from `_symmetric_axes`.
    - Each axis points so its largest component is positive.
    - The axes are ordered so that each lies along the object axis it is closest to (the
      permutation with the largest sum of |cosines|, the first of equals in lexicographic order),
      which keeps a bottle's frame the identity with its moments as (Ixx, Iyy, Izz).
    - The frame is a rotation: if the axes came out left-handed, the last one is negated.
    """
    tensor = np.array(tensor, float)
    off = ~np.eye(3, dtype=bool)
    tensor[off & (np.abs(tensor) < OFF_DIAGONAL_RTOL * np.trace(tensor))] = 0.0
    if not np.any(tensor[off]):
        return [float(m) for m in np.diag(tensor)], [[1.0 if i == j else 0.0 for j in range(3)] for i in range(3)]
    moments, vectors = symmetric_eigen(tensor)
    axes = [[vectors[i][k] for i in range(3)] for k in range(3)]  # axes[k]: the k-th eigenvector
    scale = max(abs(m) for m in moments) or 1.0
    same = [abs(moments[k + 1] - moments[k]) <= MOMENT_RTOL * scale for k in range(2)]
    if all(same):
        mean = sum(moments) / 3
        return [mean, mean, mean], [[1.0 if i == j else 0.0 for j in range(3)] for i in range(3)]
    if any(same):
        lone = 2 if same[0] else 0
        pair = [k for k in range(3) if k != lone]
        mean = (moments[pair[0]] + moments[pair[1]]) / 2
        unique = _unit(_positive(axes[lone]))
        first, second = _symmetric_axes(unique)
        moments = [moments[lone], mean, mean]
        axes = [unique, first, second]
    axes = [_positive(a) for a in axes]
    best = max(itertools.permutations(range(3)),
               key=lambda p: sum(abs(axes[p[i]][i]) for i in range(3)))
    moments, axes = [moments[k] for k in best], [axes[k] for k in best]
    if sum(a * b for a, b in zip(_cross(axes[0], axes[1]), axes[2], strict=True)) < 0:
        axes[2] = [-c for c in axes[2]]
    return moments, [[axes[k][i] for k in range(3)] for i in range(3)]


def rotation_quat(rotation: np.ndarray | list[list[float]]) -> tuple[float, float, float, float]:
    """The wxyz quaternion of a proper rotation, with w >= 0 (the first non-zero component positive
    when w = 0), so equal rotations are written equally.

    Raises ValueError for a matrix that is not a rotation: a reflection has no quaternion, and an
    eigen-based conversion would return an arbitrary one, different on each machine.
    """
    r = np.array(rotation, float).reshape(3, 3)
    gram = [[sum(r[k][i] * r[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
    err = max(abs(gram[i][j] - (1.0 if i == j else 0.0)) for i in range(3) for j in range(3))
    det = (r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1]) - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
           + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]))
    if err > ORTHONORMAL_TOL or det < 0:
        raise ValueError(f"not a rotation (|R^T R - I| = {err:.2e}, det = {det:+.3f}): "
                         "make the frame's axes orthonormal and right-handed (x = y cross z)")
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(r).ravel())
    lead = next((c for c in quat if c != 0.0), 1.0)
    return tuple(float(c) for c in (-quat if lead < 0 else quat))


# ---- linear algebra without BLAS -----------------------------------------------
#
# numpy's ``@``, ``dot``, ``einsum`` and ``linalg.norm`` of a vector call BLAS kernels chosen per
# CPU, and its reductions SIMD loops chosen per CPU; they sum in different orders and with or
# without FMA, so the same scene settles a few nanometres apart and chaos does the rest. The
# simulator's small products and sums go through these instead: every product and every sum
# rounded one at a time, in a fixed order. They loop over the summed axis in Python: use them for
# short axes (a 3-vector, a 3x3 matrix, nine samples), which is all the simulator sums.


def fixed_sum(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """The sum of ``x`` along ``axis``, added one slice at a time from the first."""
    x = np.moveaxis(np.asarray(x), axis, 0)
    out = x[0].copy()
    for term in x[1:]:
        out = out + term
    return out


def matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` (with numpy's broadcasting and 1-D rules), the same bits on every machine."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.ndim == 1 and b.ndim == 1:
        return fixed_sum(a * b)
    left = a[None, :] if a.ndim == 1 else a
    right = b[:, None] if b.ndim == 1 else b
    out = left[..., :, 0, None] * right[..., None, 0, :]  # `fixed_sum`'s order, one k at a time
    for k in range(1, left.shape[-1]):
        out = out + left[..., :, k, None] * right[..., None, k, :]
    if a.ndim == 1:
        out = out[..., 0, :]
    if b.ndim == 1:
        out = out[..., 0]
    return out


def norm(v: np.ndarray, axis: int | None = None) -> np.ndarray | float:
    """The Euclidean norm of ``v`` (all of it, or along ``axis``), the same bits on every machine."""
    v = np.asarray(v, float)
    if axis is None:
        return float(np.sqrt(fixed_sum((v * v).ravel())))
    return np.sqrt(fixed_sum(v * v, axis=axis))


def libm(fn: Callable[..., float], *arrays: np.ndarray | float) -> np.ndarray:
    """``fn`` (a function of `math`) of every element of ``arrays`` (broadcast together), as float64.

    numpy's ``exp``, ``tan``, ``arccos``, ``arcsin`` and ``arctan2`` run SIMD code on CPUs with
    AVX-512 that differs from the C library's in the last bit for 1 to 40 % of arguments (measured,
    docs/reproducibility.md); `math` calls the C library on every CPU. One Python call per element:
    for arrays of up to a few thousand elements, or of few distinct values (see `policy`).
    """
    args = np.broadcast_arrays(*(np.asarray(a, float) for a in arrays))
    flat = [a.ravel().tolist() for a in args]
    return np.fromiter(map(fn, *flat), float, args[0].size).reshape(args[0].shape)
