"""The one quaternion module against MuJoCo's own quaternion arithmetic, single and batched."""

import mujoco
import numpy as np
import pytest

from hound_deploy.rotations import gravity_in_body, pitch, quat_from_rotvec, quat_mul, quat_to_rot, yaw


def _quats(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _mj_mat(q: np.ndarray) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, q)
    return m.reshape(3, 3)


def test_rotation_matrix_equals_mujocos_single_and_batched():
    qs = _quats(20)
    expect = np.stack([_mj_mat(q) for q in qs])
    np.testing.assert_allclose(quat_to_rot(qs), expect, atol=1e-12)
    np.testing.assert_allclose(quat_to_rot(qs[3]), expect[3], atol=1e-12)
    np.testing.assert_allclose(quat_to_rot(2.0 * qs[3]), expect[3], atol=1e-12)  # normalised here
    assert quat_to_rot(qs.reshape(4, 5, 4)).shape == (4, 5, 3, 3)


def test_product_and_rotation_vector_equal_mujocos():
    a, b = _quats(10, 1), _quats(10, 2)
    expect = np.empty((10, 4))
    for i in range(10):
        mujoco.mju_mulQuat(expect[i], a[i], b[i])
    np.testing.assert_allclose(quat_mul(a, b), expect, atol=1e-12)
    np.testing.assert_allclose(quat_mul(a[0], b[0]), expect[0], atol=1e-12)
    v = np.random.default_rng(3).normal(size=(10, 3))
    for vi, qi in zip(v, quat_from_rotvec(v)):
        e = np.zeros(4)
        mujoco.mju_axisAngle2Quat(e, vi / np.linalg.norm(vi), np.linalg.norm(vi))
        np.testing.assert_allclose(qi, e, atol=1e-12)
    np.testing.assert_allclose(quat_from_rotvec(np.zeros(3)), [1, 0, 0, 0])


def test_gravity_pitch_and_yaw():
    qs = _quats(20, 4)
    g_expect = np.einsum("nji,j->ni", quat_to_rot(qs), [0.0, 0.0, -1.0])  # R^T (0, 0, -1)
    np.testing.assert_allclose(gravity_in_body(qs), g_expect, atol=1e-12)
    th = 0.2  # about body y: with z up and x forward, positive pitch puts the nose down
    assert pitch(np.array([np.cos(th / 2), 0, np.sin(th / 2), 0])) == pytest.approx(th)
    np.testing.assert_allclose(pitch(np.array([[1.0, 0, 0, 0]] * 2)), [0.0, 0.0])
    assert yaw(np.array([np.cos(0.35), 0, 0, np.sin(0.35)])) == pytest.approx(0.7)


def test_one_quaternion_and_a_batch_give_the_same_rotation_zero_included():
    """The single-quaternion float path is the batched arithmetic: the same entries, and NaN (not
    an exception) for a zero quaternion, as the arrays give."""
    import warnings

    from hound_deploy.rotations import quat_to_rot

    rng = np.random.default_rng(1)
    q = rng.normal(size=(20, 4))
    assert all((quat_to_rot(x) == r).all() for x, r in zip(q, quat_to_rot(q)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        assert np.isnan(quat_to_rot(np.zeros(4))).all() and np.isnan(quat_to_rot(np.zeros((1, 4)))).all()
