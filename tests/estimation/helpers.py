"""Synthetic readings for the estimator tests (no simulator): a robot whose base pose, joint
angles and foot forces are chosen, with IMU and joint values consistent with them."""

from __future__ import annotations

import numpy as np

from hound_deploy import robot
from hound_deploy.interface import RobotState
from hound_deploy.kinematics import Kinematics

G = 9.81
WEIGHT_PER_LEG = robot.TOTAL_MASS * G / 4


def rot_to_quat(r: np.ndarray) -> np.ndarray:
    """wxyz of a rotation matrix (w > 0 branch; fine for the small rotations used here)."""
    w = np.sqrt(max(1e-12, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    return np.array([w, (r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w), (r[1, 0] - r[0, 1]) / (4 * w)])


def expm_so3(w: np.ndarray) -> np.ndarray:
    a = np.linalg.norm(w)
    if a < 1e-12:
        return np.eye(3)
    k = w / a
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(a) * kx + (1 - np.cos(a)) * kx @ kx


def skew(w: np.ndarray) -> np.ndarray:
    """S(w) with S(w) r = w × r."""
    a, b, c = np.asarray(w, dtype=float)
    return np.array([[0.0, -c, b], [c, 0.0, -a], [-b, a, 0.0]])


def stance_torques(kin: Kinematics, q: np.ndarray, rot: np.ndarray, force_world: np.ndarray) -> np.ndarray:
    """Joint torques (12,) that hold ground forces force_world (4, 3) on the feet: τ = −Jᵀ f."""
    jac = kin.foot_jacobians_body(q)
    tau = np.zeros(12)
    for i in range(4):
        f_body = rot.T @ force_world[i]
        tau[3 * i:3 * i + 3] = -jac[i][:, 3 * i:3 * i + 3].T @ f_body
    return tau


def reading(q, dq, tau, rot=np.eye(3), gyro=np.zeros(3), accel=None, stamp=0.0, **overrides) -> RobotState:
    if accel is None:
        accel = rot.T @ np.array([0.0, 0.0, G])  # at rest: specific force = −gravity, body frame
    s = RobotState(stamp=stamp, q=np.asarray(q, float).copy(), dq=np.asarray(dq, float).copy(),
                   tau=np.asarray(tau, float).copy(), quat_wxyz=rot_to_quat(rot), gyro=np.asarray(gyro, float).copy(),
                   accel=np.asarray(accel, float).copy(), motor_fresh=np.ones(12, bool),
                   motor_stale=np.zeros(12, bool), motor_error=np.zeros(12, int),
                   motor_temperature=np.full(12, 35.0), imu_fresh=True)
    for k, v in overrides.items():
        setattr(s, k, v)
    return s


def standing_reading(kin: Kinematics, stamp: float = 0.0, **overrides) -> RobotState:
    """Standing still at the nominal pose, each foot carrying a quarter of the weight."""
    q = robot.NOMINAL_POSE.copy()
    f = np.tile([0.0, 0.0, WEIGHT_PER_LEG], (4, 1))
    s = reading(q, np.zeros(12), stance_torques(kin, q, np.eye(3), f), stamp=stamp)
    for k, v in overrides.items():  # faults: any field replaced after the consistent reading is made
        setattr(s, k, v)
    return s


