"""``LockstepRobot``: the ``RobotInterface`` over ``HoundPhysics`` stepped inside ``write``.

No wall clock and no bus: each ``write`` applies the command to the emulated drivers (through
the same transmission as ``hw.CanRobot``) and steps the physics for one control period, then
advances the injected ``SimClock``. The runtime's ``Controller`` runs on it unchanged, faster
than real time.
"""

from __future__ import annotations

import numpy as np

from hound_deploy.clock import SimClock
from hound_deploy.interface import JointCommand, RobotInterface, RobotState
from hw.config import HardwareConfig, load_config
from sim2sim.physics import HoundPhysics


class LockstepRobot(RobotInterface):
    def __init__(self, clock: SimClock, control_period: float = 0.01, config: HardwareConfig | None = None,
                 fixed_base: bool = False) -> None:
        self.clock = clock
        self.physics = HoundPhysics(config or load_config(), fixed_base)
        self.steps_per_write = max(1, int(round(control_period / self.physics.dt)))
        self.imu_stale = False  # fault switch, as on the bus robot

    def start(self) -> None:
        self.physics.enabled[:] = True

    def read(self) -> RobotState:
        ph = self.physics
        tr = ph.transmission
        quat, gyro, accel = ph.imu()
        n = len(ph.enabled)
        return RobotState(
            stamp=self.clock.now(), q=ph.joint_positions(), dq=ph.joint_velocities(),
            tau=tr.to_joint_torque(ph.motor_tau), quat_wxyz=quat, gyro=gyro, accel=accel,
            motor_fresh=np.ones(n, bool), motor_stale=np.zeros(n, bool), motor_error=np.zeros(n, int),
            motor_temperature=ph.temperature.copy(), imu_fresh=not self.imu_stale)

    def write(self, command: JointCommand) -> None:
        tr = self.physics.transmission
        sp = np.stack([tr.to_motor_position(command.q), tr.to_motor_velocity(command.dq), tr.gains_to_motor(command.kp),
                       tr.gains_to_motor(command.kd), tr.to_motor_torque(command.tau)], axis=1)
        self.physics.set_setpoints(slice(None), sp)
        for _ in range(self.steps_per_write):
            self.physics.step()
        self.clock.advance(self.steps_per_write * self.physics.dt)

    def stop(self) -> None:
        self.physics.enabled[:] = False

    def truth(self) -> dict:
        return self.physics.truth()
