"""The rules that make numbers machine-independent (bila_sim/world/canonical.py, docs/reproducibility.md)."""

import math

import mujoco
import numpy as np
import pytest

from bila_sim.world import canonical


def _rotation(rng: np.random.Generator) -> np.ndarray:
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)


def _tensor(moments, rotation) -> np.ndarray:
    return rotation @ np.diag(moments) @ rotation.T


def test_the_eigen_solver_diagonalises_and_sorts():
    rng = np.random.default_rng(0)
    for _ in range(20):
        r = _rotation(rng)
        tensor = _tensor(rng.uniform(1e-5, 1e-3, 3), r)
        values, vectors = canonical.symmetric_eigen(tensor)
        v = np.array(vectors)
        assert values == sorted(values)
        np.testing.assert_allclose(v.T @ v, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(v.T @ tensor @ v, np.diag(values), atol=1e-15)


def test_a_symmetric_body_gets_one_frame_however_its_tensor_was_rotated_about_the_axis():
    rng = np.random.default_rng(1)
    tilt = _rotation(rng)
    frames = []
    for angle in np.linspace(0.1, 3.0, 7):
        about_axis = np.array([[math.cos(angle), -math.sin(angle), 0], [math.sin(angle), math.cos(angle), 0],
                               [0, 0, 1]])
        moments, frame = canonical.principal_frame(_tensor([2e-4, 2e-4 * (1 + 1e-6), 5e-5], tilt @ about_axis))
        assert moments[1] == moments[2]  # the equal pair, averaged
        frames.append(canonical.stored_list(canonical.rotation_quat(frame)))
    assert all(f == frames[0] for f in frames), frames


def test_an_isotropic_body_and_a_diagonal_tensor_keep_the_identity_frame():
    moments, frame = canonical.principal_frame(_tensor([3e-4, 3e-4, 3e-4], _rotation(np.random.default_rng(2))))
    assert frame == [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    assert moments == pytest.approx([3e-4] * 3, rel=1e-12)
    moments, frame = canonical.principal_frame(np.diag([3e-4, 1e-4, 2e-4]))
    assert moments == [3e-4, 1e-4, 2e-4] and frame == [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]


def test_the_frame_is_a_rotation_that_reproduces_the_tensor_and_is_near_the_object_axes():
    rng = np.random.default_rng(3)
    for _ in range(20):
        small = _rotation(rng)
        small = np.eye(3) + 0.05 * (small - small.T)  # a small turn, then made orthonormal
        u, _, vt = np.linalg.svd(small)
        small = u @ vt
        tensor = _tensor(rng.uniform(1e-5, 1e-3, 3), small)
        moments, frame = canonical.principal_frame(tensor)
        f = np.array(frame)
        assert np.linalg.det(f) == pytest.approx(1.0)
        np.testing.assert_allclose(f @ np.diag(moments) @ f.T, tensor, atol=1e-15)
        assert np.all(np.diag(f) > 0.9)  # each axis along the object axis it is closest to


def test_a_reflection_has_no_quaternion():
    with pytest.raises(ValueError, match="right-handed"):
        canonical.rotation_quat(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="orthonormal"):
        canonical.rotation_quat(np.diag([1.0, 1.0, 1.1]))
    quat = canonical.rotation_quat(np.diag([-1.0, -1.0, 1.0]))  # half a turn about z: w = 0
    assert quat == (0.0, 0.0, 0.0, 1.0)


def test_stored_numbers_snap_noise_to_zero_and_keep_nine_digits():
    assert canonical.stored(-1.12e-18) == 0.0 and math.copysign(1.0, canonical.stored(-1e-13)) == 1.0
    assert canonical.stored(0.123456789123) == 0.123456789
    assert canonical.stored_list([[1e-20, 2.5], [3.0, -4e-15]]) == [0.0, 2.5, 3.0, 0.0]


def test_the_products_and_sums_equal_numpys_to_rounding():
    rng = np.random.default_rng(4)
    a, b, v = rng.normal(size=(5, 3, 3)), rng.normal(size=(3, 3)), rng.normal(size=3)
    np.testing.assert_allclose(canonical.matmul(a, b), a @ b, rtol=1e-13)
    np.testing.assert_allclose(canonical.matmul(b, v), b @ v, rtol=1e-13)
    np.testing.assert_allclose(canonical.matmul(v, b), v @ b, rtol=1e-13)
    assert canonical.matmul(v, v) == pytest.approx(v @ v, rel=1e-13)
    assert canonical.norm(v) == pytest.approx(np.linalg.norm(v), rel=1e-15)
    np.testing.assert_allclose(canonical.norm(a, axis=1), np.linalg.norm(a, axis=1), rtol=1e-15)
    np.testing.assert_array_equal(canonical.fixed_sum(a, axis=0), a[0] + a[1] + a[2] + a[3] + a[4])
    np.testing.assert_array_equal(canonical.libm(math.atan2, v, 1.0), [math.atan2(x, 1.0) for x in v])
