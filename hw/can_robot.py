"""``CanRobot``: the ``RobotInterface`` over the motor bus, the IMU frames and the transmission."""

from __future__ import annotations

import numpy as np

import can

from hound_deploy import timebase
from hound_deploy.interface import JointCommand, RobotInterface, RobotState
from hound_deploy.child import START_TIMEOUT_S
from hw.bus import FrameLog, MotorBus, MotorReadings, MotorStartupError
from hw.config import HardwareConfig, load_config
from hw.imu_frames import imu_ids
from hw.transmission import Transmission


class CanRobot(RobotInterface):
    """HOUND over CAN: joint-space commands in, joint-space state out (JOINT_NAMES order)."""

    def __init__(self, config: HardwareConfig | None = None, buses: dict[str, can.BusABC] | None = None,
                 damping_kd: float = 2.0, can_log: str | None = None, start_timeout: float = START_TIMEOUT_S) -> None:
        """``can_log``: path of a candump-format .log that records every frame sent and received;
        ``start_timeout`` [wall s]: the longest ``start`` waits for the drivers' answers and the IMU."""
        self.start_timeout = start_timeout
        self.config = config or load_config()
        self.transmission = Transmission(self.config.transmission)
        frame_log = FrameLog(can.CanutilsLogWriter(can_log)) if can_log else None
        self.bus = MotorBus(self.config, buses, frame_log)
        self.damping_kd = damping_kd
        self._readings: MotorReadings | None = None
        self._joint: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # of the readings named next
        self._joint_of: np.ndarray | None = None  # the motor positions _joint was worked out from
        self._started = False

    def start(self) -> None:
        """Motor mode on every driver (``MotorStartupError`` naming the silent ones), then wait for
        the IMU and answer with one damping exchange, so that the first reading is complete."""
        budget = self.start_timeout * timebase.factor()  # wall seconds to the bus's robot time
        self._readings = self.bus.start(budget=budget)
        self._started = True
        if not self.bus.wait_imu(min(budget, max(0.5, 10 * self.config.imu.stale_after))):
            self.stop()
            ids = ", ".join(f"0x{i:03X}" for i in imu_ids(self.config.imu.base_id))
            self.bus.startup["imu"] = False
            raise MotorStartupError(f"no IMU samples on {self.config.imu.channel} (ids {ids}) after motor mode; "
                                    "motors switched off again", self.bus.startup)
        self.bus.startup["imu"] = True
        zeros = np.zeros(12)
        kd = self.transmission.gains_to_motor(np.full(12, self.damping_kd))
        self._readings = self.bus.exchange(zeros, zeros, zeros, kd, zeros)

    def read(self) -> RobotState:
        """The replies to the last ``write`` (collected now; waits only while a reply is missing
        and its deadline has not passed) with the latest IMU sample."""
        if self._readings is None:
            raise RuntimeError("CanRobot.read() before start()")
        if self.bus.pending:
            self._readings = self.bus.collect()
        r = self._readings
        q, dq, tau = self._joint if r.position is self._joint_of else self._to_joint(r)
        self._joint_of = None  # every other read makes new arrays
        imu = r.imu
        imu_fresh = imu is not None and r.imu_age <= self.config.imu.stale_after
        return RobotState(
            stamp=r.stamp, q=q, dq=dq, tau=tau,
            quat_wxyz=imu.quat_wxyz if imu is not None else np.array([np.nan] * 4),
            gyro=imu.gyro if imu is not None else np.full(3, np.nan),
            accel=imu.accel if imu is not None else np.full(3, np.nan),
            motor_fresh=r.fresh, motor_stale=r.stale, motor_error=r.error, motor_temperature=r.temperature,
            imu_fresh=bool(imu_fresh), bus_error=r.bus_error, faults=list(r.faults),
        )

    def write(self, command: JointCommand) -> None:
        """Send the command; its replies are collected by the next ``read``."""
        c = command
        self.bus.send(*self.transmission.command_to_motor(c.q, c.dq, c.kp, c.kd, c.tau))

    def _to_joint(self, r: MotorReadings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tr = self.transmission
        return tr.to_joint_position(r.position), tr.to_joint_velocity(r.velocity), tr.to_joint_torque(r.torque)

    def idle(self) -> None:
        """In the loop's slack: handle the replies and IMU frames that arrived since the last
        ``write`` (the next ``read`` then has only the newest left; once every reply is in, the
        joint-space state is worked out here too), and write the frames of the candump log
        recorded since the last call."""
        self.bus.poll()
        final = self.bus.final
        if final is not None and final.position is not self._joint_of:
            self._joint, self._joint_of = self._to_joint(final), final.position
        self.bus.flush_log()

    def stop(self) -> None:
        """Damping for 0.1 s, then exit motor mode; closes the buses it opened."""
        if self._started:
            self._started = False
            self.bus.shutdown(kd=self.transmission.gains_to_motor(np.full(12, self.damping_kd)))
        else:
            self.bus.close()

    def health(self) -> dict:
        return self.bus.report()

    def startup_report(self) -> dict | None:
        """What ``start`` sent and who answered, how fast (``MotorBus.startup``), or None before it."""
        return self.bus.startup
