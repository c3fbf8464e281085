"""``LockstepRobot``: the ``RobotInterface`` over ``HoundPhysics`` stepped inside ``write``.

No wall clock and no bus: each ``write`` applies the command to the emulated drivers (through
the same transmission as ``hw.CanRobot``) and steps the physics for one control period
(``HoundPhysics.run``: one MuJoCo call with the drivers inside it, or the per-step reference), then
advances the injected ``SimClock``. The action latency picks, per physics step, which written
command the drivers hold (``Delay`` over write numbers: the same draws whichever drivers run). The runtime's ``Controller`` runs on it unchanged, faster
than real time. The IMU reports the mean of gyro and accelerometer over each control period (its
output filter). ``Fidelity`` switches on the models of ``sim2sim.models`` one by one; the
default is ideal (training-like).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from hound_deploy.clock import SimClock
from hound_deploy.interface import CONTROL_PERIOD_S, JointCommand, RobotInterface, RobotState
from hw.config import HardwareConfig, TransmissionConfig, load_config
from hw.miss_budget import MissBudget
from sim2sim.actuator_params import ActuatorParams
from sim2sim.models import Delay, GyroLag, ImuNoise, MotorRegion, Quantiser, ReplyFaultModel, ReplyFaults
from sim2sim.physics import HoundPhysics
from sim2sim.terrain import Scene


@dataclass(frozen=True)
class Fidelity:
    """Which models are on. Delays in physics steps (1 ms)."""

    transmission: bool = False  # drivers' PD in motor space through the configured coupling (else joint space)
    motor_region: MotorRegion | None = None
    quantise: bool = False  # CAN frame fields on commands and replies
    obs_delay: int = 0
    obs_jitter: int = 0
    action_delay: int = 0
    action_jitter: int = 0
    drop: float = 0.0  # probability that an observation / action sample is lost (previous held)
    imu_noise: ImuNoise | None = None
    encoder_noise: float = 0.0  # rad, std on joint angles
    seed: int = 0
    drivers: str = "mujoco"  # where the drivers' law runs (``sim2sim.physics.DRIVERS``); "python": the reference
    replies: ReplyFaults | None = None  # motor replies late or missing (held, not fresh, stale by the bus's rule)
    params: ActuatorParams | None = None  # the robot's actuator figures, if not the robot file's (e.g. identified)


IDEAL = Fidelity(transmission=True, action_delay=7)
"""Training-like: motor-space PD through the coupled transmission and a fixed action latency, the
middle of what the bundle's training randomised (``training_like``; 7 ms, the middle of the
trainer's default 5–10 ms, for a bundle that does not record it); no jitter, drops, quantisation,
noise or motor operating region."""


def training_like(manifest, physics_dt: float) -> Fidelity:
    """``IDEAL`` with the action latency at the middle of the manifest's trained range [s]."""
    if manifest.training is None:
        return IDEAL
    lo, hi = manifest.training.action_latency_s
    return dataclasses.replace(IDEAL, action_delay=int(0.5 * (lo + hi) / physics_dt + 1e-9))
FAITHFUL = Fidelity(transmission=True, motor_region=MotorRegion(), quantise=True, obs_delay=9, obs_jitter=1, action_delay=3,
                    action_jitter=1, drop=0.01, imu_noise=ImuNoise(), encoder_noise=0.001)
"""Every model on. Readings ~9 ms old, as the deploy loop's: a tick reads the drivers' replies to
the previous tick's command, which carry the state they had a control period before less the
tick's ~1 ms of compute (the IMU's rates are the last period's mean); ~3 ms actuation latency, as
measured on a 1 Mbit/s bus."""


class LockstepRobot(RobotInterface):
    def __init__(self, clock: SimClock, control_period: float = CONTROL_PERIOD_S, config: HardwareConfig | None = None,
                 fixed_base: bool = False, fidelity: Fidelity = IDEAL, belt_length: float = 0.0,
                 scene: Scene | None = None, stance: str = "quadruped") -> None:
        """``belt_length`` > 0: a treadmill belt that long [m]; ``scene``: terrain and payload;
        ``stance``: the mode whose nominal stance the robot starts in (a biped upright)."""
        self.clock = clock
        self.fidelity = f = fidelity
        config = config or load_config()
        if not f.transmission:  # each motor drives its own joint: PD in joint space
            config = dataclasses.replace(config, transmission=TransmissionConfig(
                coupling=((1, 0, 0), (0, 1, 0), (0, 0, 1))))
        self.physics = HoundPhysics(config, fixed_base, motor_region=f.motor_region, belt_length=belt_length,
                                    scene=scene, drivers=f.drivers, stance=stance, params=f.params)
        self.steps_per_write = max(1, int(round(control_period / self.physics.dt)))
        self.control_period = control_period
        self.imu_stale = False  # fault switch, as on the bus robot
        self._obs = Delay(f.obs_delay, f.obs_jitter, f.drop, seed=f.seed)
        self._act = Delay(f.action_delay, f.action_jitter, f.drop, seed=f.seed + 1)
        self._rng = np.random.default_rng(f.seed + 2)
        self._imu_noise = None if f.imu_noise is None else ImuNoise(
            f.imu_noise.gyro_std, f.imu_noise.accel_std, f.imu_noise.gyro_bias_walk, f.imu_noise.accel_bias_walk,
            seed=f.seed + 3)  # a fresh bias state per robot
        self._obs.push(self._snapshot())
        self._imu_mean: tuple[np.ndarray, np.ndarray] | None = None
        self._writes = 0
        self._quantiser = Quantiser(self.physics.ranges)
        self._gyro_lag = GyroLag(f.params.gyro_lag if f.params is not None else 0.0)
        self._replies = None if f.replies is None else ReplyFaultModel(
            f.replies, MissBudget(len(self.physics.enabled), config.miss_budget, config.miss_window, config.miss_share), control_period,
            seed=f.seed + 4)
        self._held = np.zeros((f.action_delay // self.steps_per_write + 2, 12, 5))  # the last writes' setpoints

    def _snapshot(self) -> tuple:
        ph = self.physics
        quat, gyro, accel = ph.imu()
        return ph.motor_pos.copy(), ph.motor_vel.copy(), ph.motor_tau.copy(), quat, gyro, accel

    def start(self) -> None:
        self.physics.enabled[:] = True

    def read(self) -> RobotState:
        ph, f = self.physics, self.fidelity
        tr = ph.transmission
        pos, vel, tau, quat, gyro, accel = self._obs.get()
        if self._imu_mean is not None:  # the IMU's output filter: mean over the last control period
            gyro, accel = self._imu_mean
        if self._imu_noise is not None:
            gyro, accel = self._imu_noise.apply(gyro, accel, self.control_period)
        if f.quantise:
            pos, vel, tau = self._quantiser.reply(pos, vel, tau)
        n = len(ph.enabled)
        fresh, stale = np.ones(n, bool), np.zeros(n, bool)
        if self._replies is not None:  # what the host holds of replies and samples that came late
            (pos, vel, tau), fresh, stale = self._replies.apply(pos, vel, tau)
            quat, gyro, accel = self._replies.imu(quat, gyro, accel)
        q = tr.to_joint_position(pos)
        if f.encoder_noise:
            q = q + self._rng.normal(0, f.encoder_noise, q.shape)
        return RobotState(
            stamp=self.clock.now(), q=q, dq=tr.to_joint_velocity(vel), tau=tr.to_joint_torque(tau),
            quat_wxyz=quat, gyro=gyro, accel=accel, motor_fresh=fresh, motor_stale=stale,
            motor_error=np.zeros(n, int), motor_temperature=ph.temperature.copy(), imu_fresh=not self.imu_stale)

    def write(self, command: JointCommand) -> None:
        ph = self.physics
        c = command
        fields = ph.transmission.command_to_motor(c.q, c.dq, c.kp, c.kd, c.tau)
        if self.fidelity.quantise:
            fields = self._quantiser.command(*fields)
        self._writes += 1
        held = self._held
        held[self._writes % len(held)] = np.stack(fields, axis=1)
        n = self.steps_per_write
        version = np.empty(n, dtype=np.intp)  # the write each step's drivers hold
        for k in range(n):
            self._act.push(self._writes)
            version[k] = self._act.get()
        rec = ph.run(held[version % len(held)])
        rec.gyro = self._gyro_lag(rec.gyro, ph.dt)  # the IMU's gyro filter, at the physics rate
        for k in range(n):
            self._obs.push((rec.motor_pos[k], rec.motor_vel[k], rec.motor_tau[k], rec.quat[k], rec.gyro[k],
                            rec.accel[k]))
        self._imu_mean = (rec.gyro.mean(axis=0), rec.accel.mean(axis=0))
        self.clock.advance(n * ph.dt)

    def stop(self) -> None:
        self.physics.enabled[:] = False

    def truth(self) -> dict:
        return self.physics.truth()
