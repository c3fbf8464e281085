"""HOUND physics behind emulated motor drivers: MuJoCo + the drivers' law in motor space.

Shared by the simulated robot on a CAN bus (``sim2sim.bus_robot``) and the lockstep robot
(``sim2sim.lockstep``), so both run the same drivers: per motor
τ_m = kp (p* − θ_m) + kd (v* − ω_m) + t_ff at the physics rate, clamped to the driver's torque
range, zero when disabled or when the watchdog (25 ms without a command) expired; joint
torques are Mᵀ τ_m through the configured transmission.
"""

from __future__ import annotations

import math
import threading

import mujoco
import numpy as np

from hound_deploy.errors import HoundInputError
from hound_deploy.interface import DRIVER_WATCHDOG_S
from hound_deploy import robot
from hw.config import HardwareConfig
from hw.protocol import RangeTable
from hw.transmission import Transmission
from sim2sim.terrain import Scene, add_to_spec

BELT_HALF_WIDTH = 10.0
"""m: the treadmill belt is 20 m wide, so a heading drift of a few degrees (no operator steers in
simulation) does not walk the robot off its side within a run (0.5 °/s drift at 1 m/s: ~1.2 m in 15 s)."""


def load_sim_model(fixed_base: bool = False, base_height: float = 1.0, belt_length: float = 0.0,
                   scene: Scene | None = None) -> mujoco.MjModel:
    """The robot on flat ground. ``fixed_base`` welds the trunk in the air (a test stand);
    ``belt_length`` > 0 replaces the floor by a treadmill belt that long [m] (slide joint and
    velocity servo named ``belt``, top surface at z = 0, starting ahead of the robot); ``scene``
    adds terrain and a trunk payload (``sim2sim.terrain``)."""
    if not fixed_base and belt_length <= 0 and scene is None:
        return robot.load_mujoco()
    spec = mujoco.MjSpec.from_file(str(robot.SCENE_PATH))
    if fixed_base:
        spec.delete(spec.joint("root"))
        spec.body(robot.TRUNK_BODY).pos = [0.0, 0.0, base_height]
        for key in list(spec.keys):
            spec.delete(key)
    if belt_length > 0:
        floor = spec.geom("floor")
        friction = list(floor.friction)
        spec.delete(floor)
        belt = spec.worldbody.add_body(name="belt", pos=[belt_length / 2 - 3.0, 0.0, -0.05])
        belt.add_joint(name="belt", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0])
        belt.add_geom(name="belt_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=[belt_length / 2, BELT_HALF_WIDTH, 0.05],
                      contype=1, conaffinity=2, mass=2000.0, friction=friction, rgba=[0.3, 0.3, 0.3, 1])
        servo = spec.add_actuator(name="belt", target="belt", trntype=mujoco.mjtTrn.mjTRN_JOINT)
        servo.set_to_velocity(kv=1e6)
    if scene is not None:
        if belt_length > 0 and scene.terrain is not None:
            raise HoundInputError("terrain on a treadmill belt is not supported")
        add_to_spec(spec, scene)
    return spec.compile()


class HoundPhysics:
    """MuJoCo model + data + 12 driver states. ``lock`` guards the driver arrays."""

    def __init__(self, config: HardwareConfig, fixed_base: bool = False, motor_region=None,
                 belt_length: float = 0.0, scene: Scene | None = None) -> None:
        """``motor_region``: a ``sim2sim.models.MotorRegion`` limiting τ_m by ω_m (None: only the
        drivers' torque range). ``belt_length`` > 0: a treadmill instead of the floor. ``scene``:
        terrain and payload (``sim2sim.terrain``)."""
        self.config = config
        self.motor_region = motor_region
        self.model = load_sim_model(fixed_base, belt_length=belt_length, scene=scene)
        self.data = mujoco.MjData(self.model)
        self.fixed_base = fixed_base
        if not fixed_base:
            mujoco.mj_resetDataKeyframe(self.model, self.data, self.model.key("nominal").id)
        else:
            self.data.qpos[robot.qpos_indices(self.model)] = robot.NOMINAL_POSE
        mujoco.mj_forward(self.model, self.data)
        self.transmission = Transmission(config.transmission)
        self.ranges = RangeTable(config.ranges)
        self._t_lo, self._t_hi = self.ranges.t_min.copy(), self.ranges.t_max.copy()
        self.dt = self.model.opt.timestep
        m = self.model
        self._iq, self._iv, self._ia = (robot.as_slice(i) for i in (robot.qpos_indices(m), robot.dof_indices(m),
                                                                    robot.actuator_indices(m)))
        self._sensor = {n: slice(m.sensor_adr[m.sensor(n).id], m.sensor_adr[m.sensor(n).id] + m.sensor_dim[m.sensor(n).id])
                        for n in ("imu_quat", "imu_gyro", "imu_acc")}
        self._trunk = m.body(robot.TRUNK_BODY).id
        self._roll = np.array([m.body(b).id for b in robot.ROLL_BODIES])
        self._foot_bodies = np.array([m.body(b).id for b in robot.FOOT_BODIES])
        self._belt = m.actuator("belt").id if belt_length > 0 else None
        self._belt_dof = m.jnt_dofadr[m.joint("belt").id] if belt_length > 0 else None
        n = len(robot.JOINT_NAMES)
        self.setpoint = np.zeros((n, 5))  # p, v, kp, kd, t per motor (motor space)
        self.enabled = np.zeros(n, dtype=bool)
        self.last_command = np.full(n, -np.inf)  # sim time of each motor's last command
        self.motor_tau = np.zeros(n)
        self.temperature = np.full(n, 35.0)
        self.sim_time = 0.0
        self.pending_tilt: float | None = None  # rad, applied at the next step (thread-safe request)
        self._push_force = np.zeros(3)
        self._push_steps = 0
        self.lock = threading.RLock()
        self._update_motor_state()

    def _update_motor_state(self) -> None:
        self.motor_pos = self.transmission.to_motor_position(self.data.qpos[self._iq])
        self.motor_vel = self.transmission.to_motor_velocity(self.data.qvel[self._iv])

    def step(self) -> None:
        """One physics step: driver law in motor space, watchdog, MuJoCo step (under ``lock``, so
        readers on other threads see whole steps)."""
        with self.lock:
            if self.pending_tilt is not None:
                self._tilt(self.pending_tilt)
                self.pending_tilt = None
            sp = self.setpoint
            alive = self.enabled & (self.sim_time - self.last_command <= DRIVER_WATCHDOG_S)
            tau_m = sp[:, 2] * (sp[:, 0] - self.motor_pos) + sp[:, 3] * (sp[:, 1] - self.motor_vel) + sp[:, 4]
            tau_m = np.clip(np.where(alive, tau_m, 0.0), self._t_lo, self._t_hi)
            if self.motor_region is not None:
                tau_m = self.motor_region.limit(tau_m, self.motor_vel)
            self.motor_tau = tau_m
            self.data.ctrl[self._ia] = self.transmission.to_joint_torque(tau_m)
            if self._push_steps > 0:
                self._push_steps -= 1
                self.data.xfrc_applied[self._trunk, :3] = self._push_force if self._push_steps else 0.0
            mujoco.mj_step(self.model, self.data)
            self.sim_time += self.dt
            self._update_motor_state()

    def set_setpoints(self, motors: np.ndarray | slice, setpoint: np.ndarray) -> None:
        """Drivers ``motors`` parse a command (p, v, kp, kd, t) at the current sim time."""
        with self.lock:
            self.setpoint[motors] = setpoint
            self.last_command[motors] = self.sim_time

    def push(self, force: np.ndarray, duration: float) -> None:
        """Apply a world-frame force [N] at the trunk's centre of mass for ``duration`` [s]."""
        self._push_force = np.asarray(force, float).reshape(3).copy()
        self._push_steps = max(1, int(round(duration / self.dt))) + 1
        self.data.xfrc_applied[self._trunk, :3] = self._push_force

    def set_belt_speed(self, speed: float) -> None:
        """Treadmill belt surface speed [m/s] towards −x (a robot walking +x at it stays in place)."""
        self.data.ctrl[self._belt] = -speed

    @property
    def belt_speed(self) -> float:
        return 0.0 if self._belt_dof is None else float(-self.data.qvel[self._belt_dof])

    # --- sensors and truth ---------------------------------------------------------------------
    def imu(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(quat wxyz (4,), gyro (3,) rad/s body, specific force (3,) m/s² body) from the IMU site."""
        with self.lock:
            d = self.data.sensordata
            return d[self._sensor["imu_quat"]].copy(), d[self._sensor["imu_gyro"]].copy(), d[self._sensor["imu_acc"]].copy()

    def joint_positions(self) -> np.ndarray:
        return self.data.qpos[self._iq].copy()

    def joint_velocities(self) -> np.ndarray:
        return self.data.qvel[self._iv].copy()

    def roll_joint_heights(self) -> np.ndarray:
        """World z (4,) [m] of the roll joints (Table I's body heights), RH, LH, RF, LF."""
        return self.data.xpos[self._roll, 2].copy()

    def foot_contacts(self) -> np.ndarray:
        """(4,) bool, LEG_NAMES order: ``robot.in_contact`` of the foot bodies (the trainer's definition)."""
        with self.lock:
            mujoco.mj_rnePostConstraint(self.model, self.data)
            return robot.in_contact(self.data.cfrc_ext[self._foot_bodies])

    def truth(self) -> dict:
        """Ground truth for reports: body-frame base velocity, base height, foot contacts."""
        with self.lock:
            return self._truth()

    def _truth(self) -> dict:
        rot = self.data.xmat[self._trunk].reshape(3, 3)
        # velocity over the ground surface (the belt's, on a treadmill), in the body frame
        ground = np.array([-self.belt_speed, 0.0, 0.0])
        vel = np.zeros(3) if self.fixed_base else rot.T @ (self.data.qvel[0:3] - ground)
        return {"velocity_body": vel, "height": float(self.data.xpos[self._trunk, 2]),
                "contact": self.foot_contacts(), "roll_heights": self.roll_joint_heights()}

    def _tilt(self, roll: float) -> None:
        """Rotate the floating base about its x axis by ``roll`` [rad] (a forced tilt)."""
        if self.fixed_base:
            return
        q = np.empty(4)
        mujoco.mju_mulQuat(q, self.data.qpos[3:7].copy(), np.array([math.cos(roll / 2), math.sin(roll / 2), 0, 0]))
        self.data.qpos[3:7] = q
        mujoco.mj_forward(self.model, self.data)
