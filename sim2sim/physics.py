"""HOUND physics behind emulated motor drivers: MuJoCo + the drivers' law in motor space.

Shared by the simulated robot on a CAN bus (``sim2sim.bus_robot``) and the lockstep robot
(``sim2sim.lockstep``), so both run the same drivers: per motor
τ_m = kp (p* − θ_m) + kd (v* − ω_m) + t_ff at the physics rate, clamped to the driver's torque
range, zero when disabled or when the watchdog (25 ms without a command) expired; joint
torques are Mᵀ τ_m through the configured transmission.

Two places run that law (``DRIVERS``):

- ``"mujoco"``: inside MuJoCo. Each motor is a tendon whose length is θ_m − θ_0 (row i of M)
  with three actuators, so that a command is nothing but controls: ``{joint}`` exerts
  kp θ* + kd ω* + t_ff, ``{joint}_kp`` −kp θ and ``{joint}_kd`` −kd ω (affine gains), and the
  tendon's actuator-force range is the driver's torque range. ``run`` steps a whole control
  period in one ``mujoco.rollout`` call, the per-step commands (latency) as a control sequence.
  MuJoCo integrates the kd term implicitly (as the trainer's servos), nearer the drivers' 40 kHz
  loop than an explicit 1 ms step. The motor region (``sim2sim.models.MotorRegion``) depends on
  the speed at every step: a period in which any step's torque left it is run again from its
  start by the per-step law, so the region is never violated.
- ``"python"``: the per-step law above in Python around each ``mj_step`` (``step``): the
  reference the fast path is tested against, and what the real-time simulated robot runs.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import mujoco
import mujoco.rollout
import numpy as np

from hound_deploy.errors import HoundInputError
from hound_deploy.interface import DRIVER_WATCHDOG_S
from hound_deploy import robot
from hw.config import HardwareConfig
from hw.protocol import RangeTable
from hw.transmission import Transmission
from sim2sim.actuator_params import ActuatorParams
from sim2sim.terrain import Scene, add_to_spec

BELT_HALF_WIDTH = 10.0
"""m: the treadmill belt is 20 m wide, so a heading drift of a few degrees (no operator steers in
simulation) does not walk the robot off its side within a run (0.5 °/s drift at 1 m/s: ~1.2 m in 15 s)."""


DRIVERS = ("mujoco", "python")
"""Where the drivers' law runs (module docstring)."""
_PD_GAIN_COLUMN = {"kp": 1, "kd": 2}  # affine gain = gainprm[1]·length + gainprm[2]·velocity
_INTEGRATION = int(mujoco.mjtState.mjSTATE_INTEGRATION)
_CTRL = int(mujoco.mjtState.mjSTATE_CTRL)
_CTRL_XFRC = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED)


def _add_drivers(spec: mujoco.MjSpec, matrix: np.ndarray, t_range: tuple[np.ndarray, np.ndarray]) -> None:
    """The drivers as actuators on motor tendons (module docstring): ``{joint}`` feed-forward,
    ``{joint}_kp`` and ``{joint}_kd``; each tendon's total actuator force limited to t_range."""
    robot.add_motor_tendons(spec, matrix)
    for i, joint in enumerate(robot.JOINT_NAMES):
        tendon = spec.tendon(robot.motor_tendon_name(joint))
        tendon.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        tendon.actfrcrange = [t_range[0][i], t_range[1][i]]
        ff = spec.actuator(joint)
        ff.gaintype, ff.biastype = mujoco.mjtGain.mjGAIN_FIXED, mujoco.mjtBias.mjBIAS_NONE
        ff.gainprm = [1.0] + [0.0] * 9
        ff.biasprm = [0.0] * 10
        ff.ctrllimited = ff.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE
        for term, column in _PD_GAIN_COLUMN.items():
            gain = [0.0] * 10
            gain[column] = -1.0
            spec.add_actuator(name=f"{joint}_{term}", trntype=mujoco.mjtTrn.mjTRN_TENDON, target=tendon.name,
                              gaintype=mujoco.mjtGain.mjGAIN_AFFINE, gainprm=gain)


def load_sim_model(fixed_base: bool = False, base_height: float = 1.0, belt_length: float = 0.0,
                   scene: Scene | None = None, drivers: tuple[np.ndarray, tuple[np.ndarray, np.ndarray]] | None = None
                   ) -> mujoco.MjModel:
    """The robot on flat ground. ``fixed_base`` welds the trunk in the air (a test stand);
    ``belt_length`` > 0 replaces the floor by a treadmill belt that long [m] (slide joint and
    velocity servo named ``belt``, top surface at z = 0, starting ahead of the robot); ``scene``
    adds terrain and a trunk payload (``sim2sim.terrain``); ``drivers`` = (M, torque range):
    the drivers inside MuJoCo (module docstring)."""
    if not fixed_base and belt_length <= 0 and scene is None and drivers is None:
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
    if drivers is not None:
        _add_drivers(spec, *drivers)
    return spec.compile()


@dataclass
class PeriodRecord:
    """What a control period's physics steps leave, per step (nstep rows), as ``step`` leaves it:
    motor state after the step, the torque it applied, the IMU sensors (computed at its start)."""

    motor_pos: np.ndarray  # (nstep, 12) rad
    motor_vel: np.ndarray  # (nstep, 12) rad/s
    motor_tau: np.ndarray  # (nstep, 12) N·m
    quat: np.ndarray  # (nstep, 4) wxyz
    gyro: np.ndarray  # (nstep, 3) rad/s, IMU frame
    accel: np.ndarray  # (nstep, 3) m/s², IMU frame
    rerun: bool = False  # the motor region bound: the period ran on the per-step law


class HoundPhysics:
    """MuJoCo model + data + 12 driver states. ``lock`` guards the driver arrays."""

    def __init__(self, config: HardwareConfig, fixed_base: bool = False, motor_region=None,
                 belt_length: float = 0.0, scene: Scene | None = None, drivers: str = "python",
                 stance: str = "quadruped", params: ActuatorParams | None = None) -> None:
        """``motor_region``: a ``sim2sim.models.MotorRegion`` limiting τ_m by ω_m (None: only the
        drivers' torque range). ``belt_length`` > 0: a treadmill instead of the floor. ``scene``:
        terrain and payload (``sim2sim.terrain``). ``drivers``: one of ``DRIVERS``. ``stance``: the
        mode whose nominal stance the robot starts in (``robot.nominal_qpos``; the quadruped's is the
        robot file's ``nominal`` key). ``params``: actuator figures other than the robot file's
        (``sim2sim.actuator_params``: armature, damping and friction per joint; the drivers' effective
        gains and torque limit per motor)."""
        if drivers not in DRIVERS:
            raise HoundInputError(f"drivers must be one of {DRIVERS}, got {drivers!r}")
        self.config = config
        self.motor_region = motor_region
        self.drivers = drivers
        self.transmission = Transmission(config.transmission)
        self.ranges = RangeTable(config.ranges)
        limit = params.torque_limit if params is not None else np.inf
        self._t_lo, self._t_hi = np.maximum(self.ranges.t_min, -limit), np.minimum(self.ranges.t_max, limit)
        self._gain_scale = (params.kp_scale, params.kd_scale) if params is not None else (np.ones(12), np.ones(12))
        """The drivers' effective kp and kd against the commanded ones (``ActuatorParams``)."""
        inside = (self.transmission.matrix, (self._t_lo, self._t_hi)) if drivers == "mujoco" else None
        self.model = load_sim_model(fixed_base, belt_length=belt_length, scene=scene, drivers=inside)
        if params is not None:
            params.apply(self.model)
        # the drivers limit motor torques; a joint's torque is the sum over the motors that move it (Mᵀ τ_m), with
        # no limit of its own: the robot file's actuator ranges are not applied on top (nor in training)
        self.model.actuator_ctrllimited[robot.actuator_indices(self.model)] = 0
        self.data = mujoco.MjData(self.model)
        self.fixed_base = fixed_base
        if not fixed_base:
            mujoco.mj_resetDataKeyframe(self.model, self.data, self.model.key("nominal").id)
            if stance != "quadruped":  # another mode's nominal stance (the biped upright), feet on the ground
                self.data.qpos[:] = robot.nominal_qpos(stance, self.model)
        else:
            self.data.qpos[robot.qpos_indices(self.model)] = robot.NOMINAL_POSE
        mujoco.mj_forward(self.model, self.data)
        self.dt = self.model.opt.timestep
        m = self.model
        self._iq_array, self._iv_array = robot.qpos_indices(m), robot.dof_indices(m)
        self._iq, self._iv, self._ia = (robot.as_slice(i) for i in (self._iq_array, self._iv_array,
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
        if drivers == "mujoco":
            self._pd = np.array([[m.actuator(f"{j}_{t}").id for j in robot.JOINT_NAMES] for t in _PD_GAIN_COLUMN])
            self._rollout = mujoco.rollout.Rollout(nthread=0)
            self._spec = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
            self._period_buffers: dict[int, dict] = {}
            nq = mujoco.mj_stateSize(m, int(mujoco.mjtState.mjSTATE_TIME))
            self._qpos_at = nq + self._iq_array
            self._qvel_at = nq + m.nq + self._iv_array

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
            tau_m = self._driver_torque(*(sp.T * alive), self.motor_pos, self.motor_vel)
            if self.motor_region is not None:
                tau_m = self.motor_region.limit(tau_m, self.motor_vel)
            self.motor_tau = tau_m
            if self.drivers == "mujoco":  # the actuators act on the motor tendons: a torque, no PD terms
                self.data.ctrl[self._ia] = tau_m
                self.data.ctrl[self._pd] = 0.0
            else:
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

    def run(self, setpoints: np.ndarray) -> PeriodRecord:
        """Step once per row of ``setpoints`` (nstep, 12, 5): before step k the drivers parse
        command k (``set_setpoints``); returns what the steps left (``PeriodRecord``)."""
        with self.lock:
            if self.drivers == "python":
                return self._run_per_step(setpoints)
            n = len(setpoints)
            rec = self._run_inside(setpoints, np.broadcast_to(self.enabled, (n, len(self.enabled))),
                                   lambda: self._run_per_step(setpoints, rerun=True))
            self.last_command[:] = self.sim_time - self.dt  # each step's command was parsed before it
            return rec

    def hold_still(self, n: int) -> None:
        """n steps of time with the robot held where it is (nothing moves, the watchdogs run)."""
        with self.lock:
            self.sim_time += n * self.dt

    def advance(self, n: int) -> None:
        """n steps on the commands the drivers last parsed (``set_setpoints``), each driver's
        watchdog judged at every step, as n calls of ``step``: the simulated robot's wake-up."""
        with self.lock:
            if self.drivers == "python":
                for _ in range(n):
                    self.step()
                return
            t_last = self.sim_time
            for _ in range(n - 1):  # as ``step`` adds up its time
                t_last += self.dt
            first = self.enabled & (self.sim_time - self.last_command <= DRIVER_WATCHDOG_S)
            if self.motor_region is None and self._push_steps == 0 and self.pending_tilt is None and \
                    np.array_equal(first, self.enabled & (t_last - self.last_command <= DRIVER_WATCHDOG_S)):
                self._hold(n, first)  # a watchdog expires only once: the same drivers alive throughout
                return
            t = np.cumsum(np.r_[self.sim_time, np.full(n - 1, self.dt)])[:, None]
            alive = self.enabled & (t - self.last_command <= DRIVER_WATCHDOG_S)
            self._run_inside(np.broadcast_to(self.setpoint, (n, *self.setpoint.shape)), alive,
                             lambda: [self.step() for _ in range(n)])

    def _hold(self, n: int, alive: np.ndarray) -> None:
        """n steps on one command per driver in MuJoCo's own loop (``mj_step(m, d, n)``, the same
        steps as ``_run_inside``'s rollout): a wake-up in which nothing changes, no motor region, push,
        tilt or watchdog expiry. ``alive`` (12,) bool: the drivers that exert their command."""
        m, d, sp = self.model, self.data, self.setpoint
        p, v = sp[:, 0], sp[:, 1]
        kp, kd, t = sp[:, 2] * alive, sp[:, 3] * alive, sp[:, 4] * alive
        self._write_controls(d.ctrl, p, v, kp, kd, t)
        if n > 1:
            mujoco.mj_step(m, d, n - 1)
            self._update_motor_state()
        tau = self._driver_torque(p, v, kp, kd, t, self.motor_pos, self.motor_vel)
        mujoco.mj_step(m, d)
        self.sim_time += n * self.dt
        self._update_motor_state()
        self.motor_tau = tau

    def driver_controls(self, setpoints: np.ndarray) -> np.ndarray:
        """The MuJoCo controls (..., nu) that make the drivers inside MuJoCo (``drivers="mujoco"``)
        exert motor-space commands ``setpoints`` (..., 12, 5): p, v, kp, kd, t per motor."""
        ctrl = np.zeros((*setpoints.shape[:-2], self.model.nu))
        self._write_controls(ctrl, *np.moveaxis(setpoints, -1, 0))
        return ctrl

    def _write_controls(self, ctrl: np.ndarray, p, v, kp, kd, t) -> None:
        """The drivers' commands (motor space, (12,) or (n, 12) each) as the actuators' controls in
        ``ctrl`` (..., nu): the feed-forward kp θ* + kd ω* + t_ff and the gains of −kp θ and −kd ω."""
        kp, kd = kp * self._gain_scale[0], kd * self._gain_scale[1]
        ctrl[..., self._ia] = kp * (p - self.transmission.offset) + kd * v + t
        ctrl[..., self._pd[0]], ctrl[..., self._pd[1]] = kp, kd

    def sampled_torque(self, i: int) -> float:
        """Motor ``i``'s torque [N·m] by its driver's law at its present state, under the command it
        holds (0 once disabled or cut by the watchdog): what a reply packed now carries, one sample
        with the reply's position and speed (``motor_tau`` is the torque of the last physics step,
        from the state at its start)."""
        if not self.enabled[i] or self.sim_time - self.last_command[i] > DRIVER_WATCHDOG_S:
            return 0.0
        p, v, kp, kd, t = self.setpoint[i].tolist()  # one motor in plain floats: a driver thread's reply, under the lock
        tau = kp * self._gain_scale[0][i] * (p - self.motor_pos[i]) + kd * self._gain_scale[1][i] * (v - self.motor_vel[i]) + t
        return min(max(float(tau), float(self._t_lo[i])), float(self._t_hi[i]))

    def _driver_torque(self, p, v, kp, kd, t, pos, vel) -> np.ndarray:
        """Motor torques [N·m] the drivers exert on commands (p, v, kp, kd, t) at motor state (pos, vel),
        with their effective gains, clamped to their torque range."""
        kp, kd = kp * self._gain_scale[0], kd * self._gain_scale[1]
        return np.clip(kp * (p - pos) + kd * (v - vel) + t, self._t_lo, self._t_hi)

    def _run_per_step(self, setpoints: np.ndarray, rerun: bool = False) -> PeriodRecord:
        n = len(setpoints)
        rec = PeriodRecord(np.empty((n, 12)), np.empty((n, 12)), np.empty((n, 12)), np.empty((n, 4)),
                           np.empty((n, 3)), np.empty((n, 3)), rerun)
        for k in range(n):
            self.set_setpoints(slice(None), setpoints[k])
            self.step()
            rec.motor_pos[k], rec.motor_vel[k], rec.motor_tau[k] = self.motor_pos, self.motor_vel, self.motor_tau
            rec.quat[k], rec.gyro[k], rec.accel[k] = self.imu()
        return rec

    def _buffers(self, n: int) -> dict:
        """Arrays for a period of n steps, made once per length (the rollout's inputs and outputs)."""
        b = self._period_buffers.get(n)
        if b is None:
            m = self.model
            nstate = mujoco.mj_stateSize(m, self._spec)
            b = self._period_buffers[n] = {
                "ctrl": np.zeros((1, n, m.nu)), "ctrl_xfrc": np.zeros((1, n, m.nu + 6 * m.nbody)),
                "state0": np.empty((1, nstate)), "warm": np.empty((1, m.nv)), "states": np.empty((1, n, nstate)),
                "sensors": np.empty((1, n, m.nsensordata)), "before": np.empty((2, n, 12))}
        return b

    def _run_inside(self, setpoints: np.ndarray, alive: np.ndarray, per_step) -> PeriodRecord | None:
        """One ``mujoco.rollout`` call for the period (module docstring); ``alive`` (nstep, 12):
        the drivers that exert their command at each step; ``per_step()`` runs the period on the
        per-step law instead, from its start, when the motor region bounds it."""
        m, d = self.model, self.data
        if self.pending_tilt is not None:
            self._tilt(self.pending_tilt)
            self.pending_tilt = None
        n, sim_time, region = len(setpoints), self.sim_time, self.motor_region
        b = self._buffers(n)
        if region is not None:  # to run the period again if the region bounds it
            start = np.empty(mujoco.mj_stateSize(m, _INTEGRATION))
            mujoco.mj_getState(m, d, start, _INTEGRATION)
        p, v, kp, kd, t = np.moveaxis(setpoints, -1, 0)  # (n, 12) each
        if not alive.all():  # disabled, or its watchdog expired: it exerts nothing
            kp, kd, t = kp * alive, kd * alive, t * alive
        pushing = self._push_steps > 0
        control = b["ctrl_xfrc"] if pushing else b["ctrl"]
        ctrl = control[0, :, :m.nu]
        ctrl[:] = d.ctrl
        self._write_controls(ctrl, p, v, kp, kd, t)
        if pushing:  # the steps that still carry the push (as ``step``), then none
            xfrc = control[0, :, m.nu:].reshape(n, m.nbody, 6)
            xfrc[:] = d.xfrc_applied
            xfrc[min(self._push_steps - 1, n):, self._trunk, :3] = 0.0
        state0, warm, states, sensors = b["state0"], b["warm"], b["states"], b["sensors"]
        mujoco.mj_getState(m, d, state0[0], self._spec)
        warm[0] = d.qacc_warmstart
        self._rollout.rollout([m], [d], state0, control, control_spec=_CTRL_XFRC if pushing else _CTRL,
                              skip_checks=True, nstep=n, initial_warmstart=warm, state=states, sensordata=sensors)
        tr = self.transmission
        pos, vel = tr.to_motor_position(states[0][:, self._qpos_at]), tr.to_motor_velocity(states[0][:, self._qvel_at])
        pos_before, vel_before = b["before"]  # the state each step's torque was computed from
        pos_before[0], vel_before[0] = self.motor_pos, self.motor_vel
        pos_before[1:], vel_before[1:] = pos[:-1], vel[:-1]
        tau = self._driver_torque(p, v, kp, kd, t, pos_before, vel_before)
        if region is not None and not region.contains(tau, vel_before):
            mujoco.mj_setState(m, d, start, _INTEGRATION)
            self.sim_time = sim_time
            return per_step()
        if pushing:
            self._push_steps = max(self._push_steps - n, 0)
            if self._push_steps == 0:
                d.xfrc_applied[self._trunk, :3] = 0.0
        self.sim_time += n * self.dt
        self.motor_pos, self.motor_vel, self.motor_tau = pos[-1], vel[-1], tau[-1]
        s = sensors[0]
        return PeriodRecord(pos, vel, tau, s[:, self._sensor["imu_quat"]].copy(), s[:, self._sensor["imu_gyro"]].copy(),
                            s[:, self._sensor["imu_acc"]].copy())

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
