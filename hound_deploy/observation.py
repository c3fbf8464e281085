"""The observation builder: one implementation for the trainer's batch and the robot's one env.

An observation is the concatenation of named terms, in manifest order. Each term has a per-frame
``size``, a ``scale`` and an optional symmetric ``clip`` (applied after scaling), and a
``history`` length H: the term then contributes H frames, **newest first**
([x_t, x_{t-1}, ..., x_{t-H+1}]). After ``reset`` the first ``build`` fills the whole history
with the current frame.

Terms of the paper (section III-D), with their raw inputs:

==========================  ====  ===========================================================
name                        size  raw input (units, frame)
==========================  ====  ===========================================================
gravity_body                3     gravity direction in the body frame (orientation), unitless
base_ang_vel                3     body angular velocity [rad/s], body frame (IMU gyro)
joint_pos                   12    joint angle minus nominal pose [rad], JOINT_NAMES order
joint_vel                   12    joint rates [rad/s]
joint_pos_error_history     12    previous joint target minus joint angle [rad], history H
joint_vel_history           12    joint rates [rad/s], history H
foot_pos_body               12    foot positions relative to the trunk [m], body frame, RH..LF
prev_action                 12    the policy's previous action (unitless)
command                     3     (v_x, v_y, ω_z) command [m/s, m/s, rad/s], body frame
gait_phase                  2     sin, cos of 2π·phase (zero in stand mode)
stand_flag                  1     1 in stand mode else 0
==========================  ====  ===========================================================
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Mapping, Sequence

import numpy as np

from hound_deploy.errors import HoundInputError
from hound_deploy.rotations import gravity_in_body

TERM_SIZES: dict[str, int] = {
    "gravity_body": 3, "base_ang_vel": 3, "joint_pos": 12, "joint_vel": 12,
    "joint_pos_error_history": 12, "joint_vel_history": 12, "foot_pos_body": 12,
    "prev_action": 12, "command": 3, "gait_phase": 2, "stand_flag": 1,
}
"""Every term the builder knows, with its per-frame size."""


@dataclass(frozen=True)
class ObsTerm:
    """One observation term: per-frame size, scale, symmetric clip (after scale), history."""

    name: str
    size: int
    scale: float = 1.0
    clip: float | None = None
    history: int = 1

    def __post_init__(self) -> None:
        if self.name not in TERM_SIZES:
            raise HoundInputError(f"unknown observation term {self.name!r}; known: {sorted(TERM_SIZES)}")
        if self.size != TERM_SIZES[self.name]:
            raise HoundInputError(f"observation term {self.name!r} has size {TERM_SIZES[self.name]}, not {self.size}")
        if not (isinstance(self.history, int) and self.history >= 1):
            raise HoundInputError(f"observation term {self.name!r}: history must be an integer >= 1")
        if not math.isfinite(self.scale) or (self.clip is not None and not (math.isfinite(self.clip) and self.clip > 0)):
            raise HoundInputError(f"observation term {self.name!r}: scale must be finite and clip positive")

    @property
    def width(self) -> int:
        """Columns this term takes in the observation vector."""
        return self.size * self.history

    def to_dict(self) -> dict:
        return {**asdict(self), "history_order": "newest_first"}

    @classmethod
    def from_dict(cls, d: Mapping) -> "ObsTerm":
        d = dict(d)
        order = d.pop("history_order", "newest_first")
        if order != "newest_first":
            raise HoundInputError(f"observation term {d.get('name')!r}: unsupported history_order {order!r}")
        return cls(**d)


DEFAULT_TERMS: tuple[ObsTerm, ...] = (
    ObsTerm("gravity_body", 3),
    ObsTerm("base_ang_vel", 3, scale=0.25),
    ObsTerm("joint_pos", 12),
    ObsTerm("joint_vel", 12, scale=0.05),
    ObsTerm("joint_pos_error_history", 12, history=3),
    ObsTerm("joint_vel_history", 12, scale=0.05, history=3),
    ObsTerm("foot_pos_body", 12),
    ObsTerm("prev_action", 12),
    ObsTerm("command", 3, scale=1.0, clip=5.0),
    ObsTerm("gait_phase", 2),
    ObsTerm("stand_flag", 1),
)


def raw_inputs(*, quat_wxyz, gyro, q, dq, q_target_prev, foot_pos_body, prev_action, command,
               cyclic, stand, nominal_pose, frame: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Raw (unscaled) term inputs from robot state, batched: every array has a leading n axis.

    quat_wxyz (n,4); gyro (n,3) [rad/s] body; q, dq, q_target_prev (n,12) JOINT_NAMES order;
    foot_pos_body (n,4,3) [m]; prev_action (n,12); command (n,3); cyclic (n,2) (GaitState.cyclic);
    stand (n,) bool; nominal_pose (12,) [rad]; frame: the mode's ``rotations.nominal_frame`` (the
    biped's), gravity, gyro and feet then in it; None: the body frame.
    """
    q = np.asarray(q, dtype=float)
    gravity, gyro = gravity_in_body(quat_wxyz), np.asarray(gyro, dtype=float)
    if frame is not None:
        gravity, gyro = gravity @ frame.T, gyro @ frame.T
        foot_pos_body = np.asarray(foot_pos_body, dtype=float) @ frame.T
    return {
        "gravity_body": gravity,
        "base_ang_vel": gyro,
        "joint_pos": q - nominal_pose,
        "joint_vel": np.asarray(dq, dtype=float),
        "joint_pos_error_history": np.asarray(q_target_prev, dtype=float) - q,
        "joint_vel_history": np.asarray(dq, dtype=float),
        "foot_pos_body": np.asarray(foot_pos_body, dtype=float).reshape(len(q), 12),
        "prev_action": np.asarray(prev_action, dtype=float),
        "command": np.asarray(command, dtype=float),
        "gait_phase": np.asarray(cyclic, dtype=float),
        "stand_flag": np.asarray(stand, dtype=float).reshape(len(q), 1),
    }


class ObservationBuilder:
    """Builds (n, size) float32 observations from raw inputs, keeping per-term histories.

    Per build, a few whole-vector operations whatever the number of terms: the current frames of
    every term are concatenated, scaled and clipped at once, the history columns shift by one
    frame and the current frame goes into each term's newest columns."""

    def __init__(self, terms: Sequence[ObsTerm], num_envs: int = 1) -> None:
        names = [t.name for t in terms]
        if len(set(names)) != len(names):
            raise HoundInputError(f"observation terms repeat: {names}")
        self.terms = tuple(terms)
        self.num_envs = num_envs
        self.slices: dict[str, slice] = {}
        start = 0
        for t in self.terms:
            self.slices[t.name] = slice(start, start + t.width)
            start += t.width
        self.size = start
        # the current frame (n, frame width): terms' frames in term order, and per column its scale / clip
        self._frame_scale = np.concatenate([np.full(t.size, t.scale) for t in self.terms])
        self._frame_clip = np.concatenate([np.full(t.size, np.inf if t.clip is None else t.clip) for t in self.terms])
        frame_start = np.cumsum([0] + [t.size for t in self.terms])
        # observation columns of each term's newest frame, and, for history terms, of every frame
        self._newest = np.concatenate([np.arange(self.slices[t.name].start, self.slices[t.name].start + t.size)
                                       for t in self.terms])
        hist = [t for t in self.terms if t.history > 1]
        self._shift = [(self.slices[t.name], t.size) for t in hist]
        self._all_cols = np.concatenate([np.arange(self.slices[t.name].start, self.slices[t.name].stop)
                                         for t in hist]) if hist else np.empty(0, np.intp)
        self._all_src = np.concatenate([np.tile(np.arange(frame_start[i], frame_start[i] + t.size), t.history)
                                        for i, t in enumerate(self.terms) if t.history > 1]) if hist else np.empty(0, np.intp)
        self._values = np.zeros((num_envs, self.size))  # scaled, clipped, float64: history kept here
        self._fresh = np.ones(num_envs, dtype=bool)
        self._out = np.zeros((num_envs, self.size), dtype=np.float32)

    def reset(self, env_ids: np.ndarray | slice = slice(None)) -> None:
        """Forget the history of these envs; their next build fills it with the current frame."""
        self._fresh[env_ids] = True

    def build(self, inputs: Mapping[str, np.ndarray]) -> np.ndarray:
        """Observation (n, size) float32 from raw inputs {term: (n, size)}; a view reused per call."""
        n = self.num_envs
        try:
            frame = np.concatenate([np.asarray(inputs[t.name], dtype=float).reshape(n, t.size) for t in self.terms],
                                   axis=1)
        except KeyError as e:
            raise KeyError(f"observation input {e.args[0]!r} missing") from None
        frame *= self._frame_scale
        np.clip(frame, -self._frame_clip, self._frame_clip, out=frame)
        v = self._values
        for sl, size in self._shift:  # older frames move one frame back (newest first)
            v[:, sl.start + size:sl.stop] = v[:, sl.start:sl.stop - size]
        v[:, self._newest] = frame
        fresh = self._fresh
        if fresh.any() and len(self._all_cols):
            rows = np.flatnonzero(fresh)
            v[np.ix_(rows, self._all_cols)] = frame[np.ix_(rows, self._all_src)]
        fresh[:] = False
        self._out[:] = v
        return self._out

    def split(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Inverse view: {term: (n, history, size)} scaled values, for checks and logs."""
        obs = np.asarray(obs)
        return {t.name: obs[:, self.slices[t.name]].reshape(len(obs), t.history, t.size) for t in self.terms}
