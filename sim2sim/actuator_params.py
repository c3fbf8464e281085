"""A robot's actuator figures as the simulator uses them: one file format for what identification
finds (``hound-eval sysid``) and for the hidden figures a simulated robot plays (``hound-sim-robot
--params``).

Per joint (``JOINT_NAMES``), in joint space as MuJoCo applies them:

- ``armature`` [kg·m²]: rotor inertia reflected through the gearbox (MuJoCo ``dof_armature``);
- ``damping`` [N·m·s/rad]: viscous friction (``dof_damping``);
- ``friction`` [N·m]: Coulomb friction (``dof_frictionloss``);

per motor (named by its joint, motor space as the drivers act):

- ``kp_scale``, ``kd_scale``: the drivers' effective PD against the commanded gains (1: as sent);
- ``torque_limit`` [N·m]: the most torque the motor gives, below the CAN range (absent: the range);

for the drivers, ``reply_latency`` [s]: from a command's arrival to the driver's reply leaving;
and for the IMU, ``gyro_lag`` [s]: its gyro's output filter (first order, ``models.GyroLag``).

The TOML file sets any of them per joint kind, then per joint, over the robot file's values::

    [kind.knee]
    armature = 0.084
    friction = 0.8

    [joint.LF_knee]        # one motor differs
    damping = 0.6

    [drivers]
    reply_latency = 0.0015

    [imu]
    gyro_lag = 0.004

A value the file does not set is the robot file's (its ``<default>`` joint damping and friction,
each joint's armature; no reply latency) or the drivers' as commanded (scales 1, no torque limit
below the CAN range).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from hound_deploy import robot
from hound_deploy.errors import HoundInputError
from hound_deploy.userfiles import finite_number, read_toml

JOINT_FIELDS = ("armature", "damping", "friction")
"""Per-joint figures, each a (12,) array in JOINT_NAMES order."""
MODEL_FIELDS = {"armature": "dof_armature", "damping": "dof_damping", "friction": "dof_frictionloss"}
"""The MuJoCo model array each per-joint figure is."""
DRIVER_FIELDS = ("kp_scale", "kd_scale", "torque_limit")
"""Per-motor figures of the drivers, each a (12,) array in JOINT_NAMES order (motor space)."""
DRIVER_DEFAULTS = {"kp_scale": 1.0, "kd_scale": 1.0, "torque_limit": np.inf}
"""The drivers as commanded: what a file that does not set them means."""
GAIN_SCALE_MAX = 10.0
"""The largest effective-gain scale a file may give (beyond it the drivers are not the config's)."""
UNITS = {"armature": "kg·m²", "damping": "N·m·s/rad", "friction": "N·m", "kp_scale": "", "kd_scale": "",
         "torque_limit": "N·m", "reply_latency": "s", "gyro_lag": "s"}
LATENCY_MAX_S = 0.1
"""The longest reply latency a file may give (a driver slower than this is not a driver)."""


class ActuatorParamsError(HoundInputError):
    """A params file that cannot be used (the message names the file and the entry)."""


@dataclass(frozen=True, eq=False)
class ActuatorParams:
    """The figures per joint and per motor (12,) and the drivers' reply latency [s] (compared by
    identity)."""

    armature: np.ndarray
    damping: np.ndarray
    friction: np.ndarray
    reply_latency: float = 0.0
    gyro_lag: float = 0.0
    kp_scale: np.ndarray = field(default_factory=lambda: np.full(12, DRIVER_DEFAULTS["kp_scale"]))
    kd_scale: np.ndarray = field(default_factory=lambda: np.full(12, DRIVER_DEFAULTS["kd_scale"]))
    torque_limit: np.ndarray = field(default_factory=lambda: np.full(12, DRIVER_DEFAULTS["torque_limit"]))

    @classmethod
    def of_model(cls, model: mujoco.MjModel) -> "ActuatorParams":
        """The figures a MuJoCo model of the robot has (the robot file's, unless changed)."""
        dof = robot.dof_indices(model)
        return cls(**{f: getattr(model, MODEL_FIELDS[f])[dof].copy() for f in JOINT_FIELDS})

    @classmethod
    def defaults(cls) -> "ActuatorParams":
        """The robot file's figures."""
        return cls.of_model(robot.load_mujoco())

    def apply(self, model: mujoco.MjModel) -> None:
        """Write the per-joint figures into ``model`` (in place; the drivers' figures and reply latency
        are ``HoundPhysics``' and the simulated drivers')."""
        dof = robot.dof_indices(model)
        for f in JOINT_FIELDS:
            getattr(model, MODEL_FIELDS[f])[dof] = getattr(self, f)

    def replace(self, **changes) -> "ActuatorParams":
        return dataclasses.replace(self, **changes)

    def to_toml(self, header: str = "") -> str:
        """The figures per joint (every joint written: a file that says all it assumed; a motor
        without a torque limit below the CAN range says so in a comment)."""
        lines = [f"# {line}" if line else "#" for line in header.splitlines()]
        lines += ["[drivers]", f"reply_latency = {self.reply_latency:.6g}  # {UNITS['reply_latency']}", "",
                  "[imu]", f"gyro_lag = {self.gyro_lag:.6g}  # {UNITS['gyro_lag']}", ""]
        for i, joint in enumerate(robot.JOINT_NAMES):
            lines.append(f"[joint.{joint}]")
            lines += [f"{f} = {float(getattr(self, f)[i]):.6g}  # {UNITS[f]}" for f in JOINT_FIELDS]
            lines += [f"{f} = {float(getattr(self, f)[i]):.6g}" for f in ("kp_scale", "kd_scale")]
            limit = float(self.torque_limit[i])
            lines.append(f"torque_limit = {limit:.6g}  # {UNITS['torque_limit']}" if np.isfinite(limit)
                         else "# torque_limit: the drivers' CAN range")
            lines.append("")
        return "\n".join(lines)


def load_params(path: str | Path, base: ActuatorParams | None = None) -> ActuatorParams:
    """The figures of the file at ``path`` over ``base`` (default: the robot file's)."""
    doc = read_toml(path, ActuatorParamsError, "actuator params file")
    try:
        return params_from_dict(doc, base or ActuatorParams.defaults())
    except ActuatorParamsError as e:
        raise ActuatorParamsError(f"{path}: {e}") from None


def params_from_dict(doc: dict, base: ActuatorParams) -> ActuatorParams:
    """``base`` with the ``[kind.*]``, ``[joint.*]`` and ``[drivers]`` tables of ``doc`` applied."""
    if unknown := set(doc) - {"kind", "joint", "drivers", "imu"}:
        raise ActuatorParamsError(f"unknown tables {sorted(unknown)}; use [kind.KIND], [joint.JOINT], [drivers], [imu]")
    values = {f: getattr(base, f).astype(float).copy() for f in JOINT_FIELDS + DRIVER_FIELDS}
    for table, names in (("kind", robot.JOINT_KINDS), ("joint", robot.JOINT_NAMES)):
        entries = doc.get(table, {})
        if not isinstance(entries, dict):
            raise ActuatorParamsError(f"[{table}] must hold tables, e.g. [{table}.{names[0]}]")
        for name, figures in entries.items():
            if name not in names:
                raise ActuatorParamsError(f"[{table}.{name}]: not a joint {'kind' if table == 'kind' else 'name'}; "
                                          f"use one of {', '.join(names)}")
            mask = robot.KIND_MASKS[name] if table == "kind" else np.array([j == name for j in robot.JOINT_NAMES])
            for f, v in _figures(f"[{table}.{name}]", figures, JOINT_FIELDS + DRIVER_FIELDS).items():
                values[f][mask] = v
    drivers = _figures("[drivers]", doc.get("drivers", {}), ("reply_latency",))
    latency = drivers.get("reply_latency", base.reply_latency)
    if latency > LATENCY_MAX_S:
        raise ActuatorParamsError(f"[drivers] reply_latency {latency:g} s is over {LATENCY_MAX_S:g} s")
    lag = _figures("[imu]", doc.get("imu", {}), ("gyro_lag",)).get("gyro_lag", base.gyro_lag)
    if lag > LATENCY_MAX_S:
        raise ActuatorParamsError(f"[imu] gyro_lag {lag:g} s is over {LATENCY_MAX_S:g} s")
    return ActuatorParams(**values, reply_latency=latency, gyro_lag=lag)


def _figures(where: str, figures, allowed: tuple[str, ...]) -> dict[str, float]:
    if not isinstance(figures, dict):
        raise ActuatorParamsError(f"{where} must be a table")
    out = {}
    for f, v in figures.items():
        if f not in allowed:
            raise ActuatorParamsError(f"{where}: unknown figure {f!r}; known: {', '.join(allowed)}")
        out[f] = finite_number(v, f"{where} {f}", ActuatorParamsError)
        if out[f] < 0:
            raise ActuatorParamsError(f"{where} {f} must be >= 0 {UNITS[f]}, got {v!r}")
        if f in DRIVER_FIELDS and out[f] == 0:
            raise ActuatorParamsError(f"{where} {f} must be > 0, got {v!r}")
        if f in ("kp_scale", "kd_scale") and out[f] > GAIN_SCALE_MAX:
            raise ActuatorParamsError(f"{where} {f} {v!r} is over {GAIN_SCALE_MAX:g}: not this config's drivers")
    return out
