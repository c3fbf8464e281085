"""Leg kinematics from Pinocchio, with the conventions handled once.

Conventions of the project's API (DESIGN.md): quaternions wxyz, joint vectors in
``JOINT_NAMES`` order, base velocities as MuJoCo's free joint (linear in world, angular in body).
Inside this module only: Pinocchio's free-flyer q is [xyz, qx qy qz qw] and its velocity is
[v_body, ω_body]; joint slots are mapped by name.

Body-frame quantities (``*_body``) are relative to the trunk origin, in trunk axes, and depend on
the joint angles only.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from hound_deploy import robot


class Kinematics:
    """Foot positions, velocities and Jacobians of the four feet (LEG_NAMES order)."""

    def __init__(self) -> None:
        self.model = robot.load_pinocchio()
        self.data = self.model.createData()
        self._iq = np.array([self.model.joints[self.model.getJointId(n)].idx_q for n in robot.JOINT_NAMES])
        self._iv = np.array([self.model.joints[self.model.getJointId(n)].idx_v for n in robot.JOINT_NAMES])
        self._feet = [self.model.getFrameId(s) for s in robot.FOOT_SITES]
        self._q = pin.neutral(self.model)
        # for the per-tick passes (foot_positions_body, foot_frame_kinematics_body): the joint slots as slices
        # where contiguous, and live views of the feet's translations in data.oMf (stable for this
        # Data's lifetime; np.array copies them on every read)
        self._iq_fast, self._iv_fast = robot.as_slice(self._iq), robot.as_slice(self._iv)
        self._q_body = pin.neutral(self.model)
        self._foot_translations = [self.data.oMf[f].translation for f in self._feet]

    # --- conversions -------------------------------------------------------------------------
    def pin_q(self, q_joint: np.ndarray, base_pos=None, base_quat_wxyz=None) -> np.ndarray:
        """Pinocchio configuration (19,) from joint angles and an optional base pose."""
        q = pin.neutral(self.model)
        if base_pos is not None:
            q[0:3] = base_pos
        if base_quat_wxyz is not None:
            w, x, y, z = np.asarray(base_quat_wxyz, dtype=float)
            q[3:7] = (x, y, z, w)
        q[self._iq] = q_joint
        return q

    def _update(self, q_joint: np.ndarray, base_pos=None, base_quat_wxyz=None) -> None:
        q = self.pin_q(q_joint, base_pos, base_quat_wxyz)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)

    def _positions(self) -> np.ndarray:
        # oMf[i].translation is a live view overwritten by the next call: copy.
        return np.array([self.data.oMf[f].translation.copy() for f in self._feet])

    def _jacobians(self) -> np.ndarray:
        return np.array([
            pin.getFrameJacobian(self.model, self.data, f, pin.LOCAL_WORLD_ALIGNED)[:3]
            for f in self._feet
        ])  # (4, 3, nv) with Pinocchio's velocity layout

    # --- body frame (what the estimator and the observation use) -------------------------------
    def foot_positions_body(self, q_joint: np.ndarray) -> np.ndarray:
        """Foot-centre positions (4, 3) [m] in the body frame (forward kinematics only: the
        observation's per-tick pass)."""
        q = self._q_body
        q[self._iq_fast] = q_joint
        pin.framesForwardKinematics(self.model, self.data, q)
        return np.array(self._foot_translations)

    def foot_jacobians_body(self, q_joint: np.ndarray) -> np.ndarray:
        """d p_foot_body / d q_joint: (4, 3, 12), columns in JOINT_NAMES order."""
        self._update(q_joint)
        return self._jacobians()[:, :, self._iv]

    def foot_kinematics_body(self, q_joint: np.ndarray, dq_joint: np.ndarray):
        """(positions (4,3), velocities J·dq (4,3), Jacobians (4,3,12)) in one pass, body frame."""
        self._update(q_joint)
        jac = self._jacobians()[:, :, self._iv]
        return self._positions(), jac @ np.asarray(dq_joint, dtype=float), jac

    def foot_frame_kinematics_body(self, q_joint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(foot-centre positions (4, 3) [m], Jacobians (4, 6, 12)) in one pass, body frame.

        Rows 0:3 of a Jacobian map joint rates to the foot centre's linear velocity [m/s], rows
        3:6 to the angular velocity [rad/s] of the body the foot is fixed to (its shank), both
        relative to the trunk in trunk axes; columns in JOINT_NAMES order. The estimator needs the
        angular part for the velocity of a rolling foot's contact point."""
        model, data, q = self.model, self.data, self._q_body
        q[self._iq_fast] = q_joint
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        jac = np.array([pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED) for f in self._feet])
        return np.array(self._foot_translations), jac[:, :, self._iv_fast]

    # --- world frame, MuJoCo's conventions ------------------------------------------------------
    def foot_positions_world(self, q_joint, base_pos, base_quat_wxyz) -> np.ndarray:
        """Foot-centre positions (4, 3) [m] in the world frame."""
        self._update(q_joint, base_pos, base_quat_wxyz)
        return self._positions()

    def foot_jacobians_world(self, q_joint, base_pos, base_quat_wxyz) -> np.ndarray:
        """World-frame foot Jacobians (4, 3, 18) w.r.t. MuJoCo's qvel layout:
        [base linear velocity (world), base angular velocity (body), joint rates (JOINT_NAMES)]."""
        self._update(q_joint, base_pos, base_quat_wxyz)
        jp = self._jacobians()
        rot = self.data.oMi[1].rotation  # base orientation, body -> world
        out = np.empty((4, 3, 18))
        out[:, :, 0:3] = jp[:, :, 0:3] @ rot.T  # Pinocchio's base linear velocity is in the body frame
        out[:, :, 3:6] = jp[:, :, 3:6]
        out[:, :, 6:] = jp[:, :, self._iv]
        return out
