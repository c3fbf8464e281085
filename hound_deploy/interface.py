"""``RobotInterface``: what the control loop talks to, real robot or simulation.

Implementations: ``hw.CanRobot`` (motor drivers and IMU over any python-can bus) and the
simulators in ``sim2sim``. Everything is in joint space, JOINT_NAMES order, SI units; the
interface hides buses, transmissions and physics.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

N_JOINTS = 12
CONTROL_PERIOD_S = 0.01
"""The policy's control period [s] (100 Hz): the default every bundle, trainer task and simulator
starts from; a bundle's own ``control_period`` is what its loop runs."""
DRIVER_WATCHDOG_S = 0.025
"""A motor driver that gets no frame for this long goes limp (kp = kd = t = 0): every command,
damping included, must reach it within this (the simulated drivers do the same)."""
MIN_CONTROL_PERIOD_S = 0.001
"""The shortest control period a bundle may ask for (the bus cannot carry 12 exchanges faster)."""


@dataclass
class JointCommand:
    """Joint-space command (12,) each: τ = kp (q* − q) + kd (q̇* − q̇) + τ_ff, run by the drivers."""

    q: np.ndarray
    dq: np.ndarray = field(default_factory=lambda: np.zeros(N_JOINTS))
    kp: np.ndarray = field(default_factory=lambda: np.zeros(N_JOINTS))
    kd: np.ndarray = field(default_factory=lambda: np.zeros(N_JOINTS))
    tau: np.ndarray = field(default_factory=lambda: np.zeros(N_JOINTS))

    @classmethod
    def damping(cls, kd: np.ndarray | float, q: np.ndarray | None = None) -> "JointCommand":
        """kp = 0, kd > 0: the fail-safe command (the joint is damped, not limp)."""
        return cls(q=np.zeros(N_JOINTS) if q is None else np.asarray(q, float),
                   kd=np.broadcast_to(np.asarray(kd, float), (N_JOINTS,)).copy())

    def is_finite(self) -> bool:
        return all(np.all(np.isfinite(a)) for a in (self.q, self.dq, self.kp, self.kd, self.tau))


@dataclass
class RobotState:
    """One reading of the robot. Joint arrays (12,), IMU in the body frame, quaternion wxyz."""

    stamp: float  # s, robot time of the reading (hound_deploy.timebase; simulated time in lockstep)
    q: np.ndarray  # rad
    dq: np.ndarray  # rad/s
    tau: np.ndarray  # N·m, measured joint torque
    quat_wxyz: np.ndarray  # (4,) body -> world
    gyro: np.ndarray  # (3,) rad/s
    accel: np.ndarray  # (3,) m/s², specific force
    motor_fresh: np.ndarray  # (12,) bool: this joint's motor answered the last exchange
    motor_stale: np.ndarray  # (12,) bool: no answer for the interface's miss budget in a row
    motor_error: np.ndarray  # (12,) int: driver error code (0 ok, -1 unknown)
    motor_temperature: np.ndarray  # (12,) °C (NaN unknown)
    imu_fresh: bool  # a complete IMU sample arrived within its stale limit
    bus_error: bool = False  # error frames, receive or send failures in the last exchange
    faults: list[str] = field(default_factory=list)  # human-readable problems seen this reading


class RobotInterface(ABC):
    """Start, then per tick ``read`` the state and ``write`` a command; ``stop`` fails safe."""

    @abstractmethod
    def start(self) -> None:
        """Bring the actuators up (e.g. enter motor mode); raise naming what did not answer."""

    @abstractmethod
    def read(self) -> RobotState:
        """The latest state (from the replies to the previous command on a bus)."""

    @abstractmethod
    def write(self, command: JointCommand) -> None:
        """Send a command; on a bus, its replies are what the next ``read`` returns."""

    @abstractmethod
    def stop(self) -> None:
        """Damp, then switch the actuators off. Safe to call twice."""

    def idle(self) -> None:
        """Housekeeping that must stay out of a tick (e.g. writing logs); the loop calls it in
        its slack. Default: nothing."""

    def health(self) -> dict:
        """Counters per actuator / sensor (misses, late, malformed, ...), for reports."""
        return {}

    def __enter__(self) -> "RobotInterface":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
