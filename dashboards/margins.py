"""Barrier margins live: each Table I constraint's value on the robot against the bounds its
policy was trained to keep (``TrainingContract.barriers``), as bars that turn red on violation.

The values come from one telemetry row, as the robot knows them: the gait constraint f_i and
the foot clearance l_i from the gait clock's g, the estimated contacts and the feet's heights
(``GaitClock.constraints``, the trainer's own function), the body heights of the roll joints and
the feet from the joint readings, the IMU orientation and the estimated height (MuJoCo forward
kinematics of the one robot file, flat ground), the velocity errors from command − estimate,
angular velocities from the gyro, joint positions from q − the bundle's default pose. No
numbers of the trainer's tables live here: a bundle without recorded bounds shows none.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from hound_deploy import robot
from hound_deploy.constraints import ConstraintBounds, element_bounds
from hound_deploy.gait import GaitClock, GaitSpec, GaitState
from hound_deploy.rotations import nominal_frame

ELEMENT_NAMES = {4: robot.LEG_NAMES, 12: robot.JOINT_NAMES}
"""What a vector constraint's elements are called (per leg, per joint)."""


@dataclass(frozen=True)
class Margin:
    """One constraint at one instant: its worst element (the one nearest to or furthest past a
    bound) with its value and bounds."""

    name: str
    element: str  # '' for a scalar constraint
    value: float
    lower: float
    upper: float

    @property
    def violated(self) -> bool:
        return not self.lower <= self.value <= self.upper

    @property
    def position(self) -> float:
        """Where the value lies in [lower, upper], 0..1 (clipped; outside: violated)."""
        return min(1.0, max(0.0, (self.value - self.lower) / (self.upper - self.lower)))


class MarginsModel:
    """Constraint values from telemetry rows for one policy (its gait, default pose, bounds)."""

    def __init__(self, bounds: tuple[ConstraintBounds, ...], gait: GaitSpec, default_pose: np.ndarray,
                 nominal_orientation=(1.0, 0.0, 0.0, 0.0)) -> None:
        """``nominal_orientation``: the policy's mode's (wxyz): the rates are judged in its frame, as trained."""
        self.bounds, self.default_pose = bounds, np.asarray(default_pose, float)
        self.frame = nominal_frame(nominal_orientation)
        self.clock = GaitClock(gait)
        self.model = m = robot.load_mujoco(scene=False)
        self.data = mujoco.MjData(m)
        self._qadr = robot.qpos_indices(m)
        self._feet = np.array([m.site(s).id for s in robot.FOOT_SITES])
        self._roll = np.array([m.body(b).id for b in robot.ROLL_BODIES])

    def values(self, row: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """{constraint name: (k,)} at one row (each field its (width,) array)."""
        d, q = self.data, row["q"]
        height = row["height_est"][0] if np.isfinite(row["height_est"][0]) else row["height_true"][0]
        d.qpos[:] = robot.NOMINAL_QPOS
        d.qpos[2] = height
        d.qpos[3:7] = row["quat"] / np.linalg.norm(row["quat"])
        d.qpos[self._qadr] = q
        mujoco.mj_kinematics(self.model, d)
        foot_height = d.site_xpos[self._feet, 2] - robot.FOOT_RADIUS  # the foot sphere's lowest point
        roll_z = d.xpos[self._roll, 2]
        contact = row["contact_est"] if np.isfinite(row["contact_est"]).all() else row["contact_true"]
        state = GaitState(np.nan_to_num(row["phase"]), np.nan_to_num(row["gait_g"], nan=1.0)[None],
                          np.array([np.nan_to_num(row["stand"][0], nan=1.0) > 0.5]), np.ones(1), np.zeros((1, 4)),
                          np.full(1, 0.5))
        f, clearance = self.clock.constraints(state, np.nan_to_num(contact)[None] > 0.5, foot_height[None])
        cmd, vel, gyro = row["command"], row["vel_est"], row["gyro"]  # telemetry's velocity: the policy's frame
        if self.frame is not None:
            gyro = self.frame @ gyro
        return {"gait": f[0], "foot_clearance": clearance[0], "joint_pos": q - self.default_pose,
                "body_height_front": roll_z[2:4].mean(keepdims=True), "body_height_hind": roll_z[0:2].mean(keepdims=True),
                "vel_error_x": cmd[0:1] - vel[0:1], "vel_error_y": cmd[1:2] - vel[1:2],
                "yaw_rate_error": cmd[2:3] - gyro[2:3], "ang_vel_x": gyro[0:1], "ang_vel_y": gyro[1:2],
                "lin_vel_z": vel[2:3], "joint_vel": row["dq"]}

    def margins(self, row: dict[str, np.ndarray]) -> list[Margin]:
        """Every trained constraint's worst element at one row (rows whose value is unknown,
        e.g. no estimator for the velocity errors, are left out)."""
        values = self.values(row)
        speed = np.array([row["command"][0]])
        out = []
        for b in self.bounds:
            v = np.asarray(values[b.name], float)
            lo, hi = (np.atleast_2d(x)[0] for x in element_bounds(b.lower, b.upper, b.fast, len(v), speed))
            if not np.isfinite(v).any():
                continue
            room = np.minimum(v - lo, hi - v) / (hi - lo)  # < 0: violated
            i = int(np.nanargmin(room))
            names = ELEMENT_NAMES.get(len(v), ())
            out.append(Margin(b.name, names[i] if names else "", float(v[i]), float(lo[i]), float(hi[i])))
        return out


def margins_html(margins: list[Margin]) -> str:
    """The margins as rows of bars: the value's place between its bounds, red when outside."""
    if not margins:
        return "<p><b>Barrier margins</b>: the bundle records no trained constraint bounds.</p>"
    rows = []
    for m in margins:
        color = "#d62728" if m.violated else "#2ca02c"
        left = 100.0 * m.position
        label = f"{m.name}" + (f" · {m.element}" if m.element else "")
        rows.append(
            f'<div style="display:flex;align-items:center;gap:6px;font-size:11px;line-height:15px">'
            f'<span style="width:150px;overflow:hidden;white-space:nowrap">{html.escape(label)}</span>'
            f'<span style="position:relative;flex:1;height:9px;background:#eee;border-radius:2px">'
            f'<span style="position:absolute;left:calc({left:.1f}% - 3px);width:6px;height:9px;background:{color};'
            f'border-radius:2px"></span></span>'
            f'<span style="width:150px;text-align:right;color:{color}">{_num(m.value)} in [{_num(m.lower)}, '
            f'{_num(m.upper)}]</span></div>')
    worst = sum(m.violated for m in margins)
    head = f"<b>Barrier margins</b> (worst element; {worst} violated)" if worst else "<b>Barrier margins</b> (worst element)"
    return f"<div>{head}{''.join(rows)}</div>"


def _num(x: float) -> str:
    return f"{x:.2f}" if math.isfinite(x) else "—"
