"""The observation builder, term by term: order, sizes, scaling, clipping and history."""

import numpy as np
import pytest

from hound_deploy import robot
from hound_deploy.observation import DEFAULT_TERMS, ObservationBuilder, ObsTerm, raw_inputs
from hound_deploy.rotations import gravity_in_body


def _inputs(n, rng):
    return {t.name: rng.normal(size=(n, t.size)) for t in DEFAULT_TERMS}


def test_layout_follows_term_order():
    b = ObservationBuilder(DEFAULT_TERMS, num_envs=5)
    widths = [t.size * t.history for t in DEFAULT_TERMS]
    assert b.size == sum(widths) == 132
    starts = np.cumsum([0] + widths[:-1])
    assert [b.slices[t.name].start for t in DEFAULT_TERMS] == list(starts)


def test_each_term_scaled_clipped_in_place():
    rng = np.random.default_rng(0)
    b = ObservationBuilder(DEFAULT_TERMS, num_envs=4)
    raw = _inputs(4, rng)
    raw["command"][0] = [10.0, -10.0, 0.3]  # beyond the clip of 5
    obs = b.build(raw)
    assert obs.shape == (4, 132) and obs.dtype == np.float32
    for t in DEFAULT_TERMS:
        part = obs[:, b.slices[t.name]].reshape(4, t.history, t.size)
        expect = raw[t.name] * t.scale
        if t.clip is not None:
            expect = np.clip(expect, -t.clip, t.clip)
        for h in range(t.history):  # first build after reset: history filled with the current frame
            np.testing.assert_allclose(part[:, h], expect, rtol=1e-6, atol=1e-6, err_msg=t.name)
    np.testing.assert_allclose(obs[0, b.slices["command"]], [5.0, -5.0, 0.3], rtol=1e-6)


def test_history_is_newest_first_and_reset_per_env():
    terms = (ObsTerm("joint_vel_history", 12, scale=2.0, history=3), ObsTerm("stand_flag", 1))
    b = ObservationBuilder(terms, num_envs=2)
    frames = [np.full((2, 12), k, float) for k in range(1, 5)]
    for k, f in enumerate(frames):
        obs = b.build({"joint_vel_history": f, "stand_flag": np.zeros((2, 1))})
    h = b.split(obs)["joint_vel_history"]
    np.testing.assert_array_equal(h[:, :, 0], [[8, 6, 4], [8, 6, 4]])  # frames 4, 3, 2 scaled by 2
    b.reset(np.array([1]))
    obs = b.build({"joint_vel_history": np.full((2, 12), 9.0), "stand_flag": np.zeros((2, 1))})
    h = b.split(obs)["joint_vel_history"]
    np.testing.assert_array_equal(h[0, :, 0], [18, 8, 6])
    np.testing.assert_array_equal(h[1, :, 0], [18, 18, 18])


def test_raw_inputs_from_state():
    n = 3
    quat = np.tile([1.0, 0, 0, 0], (n, 1))
    q = np.tile(robot.NOMINAL_POSE, (n, 1)) + 0.1
    feet = np.arange(n * 12, dtype=float).reshape(n, 4, 3)
    raw = raw_inputs(quat_wxyz=quat, gyro=np.ones((n, 3)), q=q, dq=np.zeros((n, 12)),
                     q_target_prev=q + 0.05, foot_pos_body=feet, prev_action=np.zeros((n, 12)),
                     command=np.zeros((n, 3)), cyclic=np.zeros((n, 2)), stand=np.ones(n, bool),
                     nominal_pose=robot.NOMINAL_POSE)
    np.testing.assert_allclose(raw["gravity_body"], [[0, 0, -1]] * n)
    np.testing.assert_allclose(raw["joint_pos"], 0.1)
    np.testing.assert_allclose(raw["joint_pos_error_history"], 0.05)
    np.testing.assert_array_equal(raw["foot_pos_body"][1], np.arange(12, 24))  # RH xyz, LH xyz, ...
    np.testing.assert_array_equal(raw["stand_flag"], 1.0)
    obs = ObservationBuilder(DEFAULT_TERMS, n).build(raw)
    assert np.all(np.isfinite(obs))


def test_gravity_in_body_matches_rotation_matrix():
    import mujoco

    rng = np.random.default_rng(2)
    quats = rng.normal(size=(20, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    got = gravity_in_body(quats)
    for qt, g in zip(quats, got):
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, qt)
        np.testing.assert_allclose(g, mat.reshape(3, 3).T @ [0, 0, -1], atol=1e-12)


def test_bad_terms():
    with pytest.raises(ValueError, match="unknown observation term"):
        ObsTerm("base_lin_vel", 3)
    with pytest.raises(ValueError, match="size"):
        ObsTerm("command", 4)
    with pytest.raises(ValueError, match="history"):
        ObsTerm("command", 3, history=0)
    with pytest.raises(ValueError, match="repeat"):
        ObservationBuilder((ObsTerm("command", 3), ObsTerm("command", 3)))
    with pytest.raises(KeyError, match="stand_flag"):
        ObservationBuilder((ObsTerm("stand_flag", 1),)).build({})
