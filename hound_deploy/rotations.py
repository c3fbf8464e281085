"""Quaternion and rotation arithmetic, the one copy every layer uses.

Quaternions are wxyz (MuJoCo's and the IMU frame's order; Pinocchio's xyzw is converted in
``kinematics`` only), the rotation body → world. Every function takes a single quaternion (4,) or
a batch (..., 4) and returns the matching shape.
"""

from __future__ import annotations

import numpy as np


def quat_to_rot(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3), body → world, of quaternions (..., 4) wxyz (normalised here)."""
    q = np.asarray(q_wxyz, dtype=float)
    if q.shape == (4,):  # one quaternion (the estimator's every tick): Python floats, the same arithmetic
        try:
            return np.array(_rotation_entries(*q.tolist())).reshape(3, 3)
        except ZeroDivisionError:  # a zero quaternion: NaN, as the arrays give
            return np.full((3, 3), np.nan)
    entries = _rotation_entries(q[..., 0], q[..., 1], q[..., 2], q[..., 3])
    return np.stack(entries, axis=-1).reshape(q.shape[:-1] + (3, 3))


def _rotation_entries(w, x, y, z) -> list:
    """The nine entries, row by row, of the rotation of quaternion (w, x, y, z) (floats or arrays)."""
    n = 2.0 / (w * w + x * x + y * y + z * z)
    return [1 - n * (y * y + z * z), n * (x * y - w * z), n * (x * z + w * y),
            n * (x * y + w * z), 1 - n * (x * x + z * z), n * (y * z - w * x),
            n * (x * z - w * y), n * (y * z + w * x), 1 - n * (x * x + y * y)]


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b of quaternions (..., 4) wxyz."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def quat_from_rotvec(v: np.ndarray) -> np.ndarray:
    """Unit quaternion (..., 4) wxyz of rotation vectors (..., 3) [rad] (axis × angle)."""
    v = np.asarray(v, dtype=float)
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    safe = np.where(angle < 1e-12, 1.0, angle)
    return np.concatenate([np.cos(angle / 2), np.where(angle < 1e-12, 0.0, np.sin(angle / 2) / safe) * v], axis=-1)


def gravity_in_body(quat_wxyz: np.ndarray) -> np.ndarray:
    """World gravity direction (0, 0, −1) in the body frame (..., 3) of quaternions (..., 4) wxyz."""
    q = np.asarray(quat_wxyz, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    # the third row of R(q) (body → world) is the world z axis in body coordinates; negated
    return np.stack([2 * (w * y - x * z), -2 * (y * z + w * x), 2 * (x * x + y * y) - 1], axis=-1)


def pitch(quat_wxyz: np.ndarray) -> np.ndarray:
    """Trunk pitch [rad] (...,): rotation about body y, nose down positive."""
    q = np.asarray(quat_wxyz, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))


def yaw(quat_wxyz: np.ndarray) -> np.ndarray:
    """Heading [rad] (...,): rotation about world z, counter-clockwise positive."""
    q = np.asarray(quat_wxyz, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def in_nominal_frame(quat_wxyz: np.ndarray, orientation_wxyz) -> np.ndarray:
    """Orientations (..., 4) wxyz in a mode's frame (``nominal_frame``): q ⊗ q_n⁻¹, level when the
    trunk is in the mode's nominal orientation q_n (an upright biped reads pitch 0)."""
    qn = np.asarray(orientation_wxyz, dtype=float)
    return quat_mul(quat_wxyz, qn * np.array([1.0, -1.0, -1.0, -1.0]) / (qn @ qn))


def nominal_frame(orientation_wxyz) -> np.ndarray | None:
    """R (3, 3) that takes body-frame vectors into a mode's frame, or None for the level trunk.

    A mode's frame is the body frame turned by its nominal orientation q_n (``training_contract.
    NOMINAL_ORIENTATION``): in it a robot in its nominal orientation reads as level, so an upright
    biped walking forward reads +v_x, its gravity (0, 0, −1). v_mode = R(q_n) · v_body; the
    orientation in it is q ⊗ q_n⁻¹ (the paper's "measured orientation times a −90° pitch")."""
    q = np.asarray(orientation_wxyz, dtype=float)
    if np.allclose(q, (1.0, 0.0, 0.0, 0.0)):
        return None
    return quat_to_rot(q)
