"""``RobotBatch``: n lockstep robots stepped together on ``mujoco.batch``, each at its fidelity.

The batched twin of ``sim2sim.lockstep.LockstepRobot`` (the reference for single runs): the same
``HoundPhysics`` model with the drivers inside MuJoCo, one ``Batch.rollout`` call per control
period for all robots, the fidelity's models applied over arrays of robots at the points they act:

- action latency (± jitter, drops) picks per physics step and robot which written command the
  drivers hold (``Delay``'s rule over write numbers), so a period's controls are (n, nstep, nu);
- the motor operating region: a robot whose period left it runs that period again from its
  start on the per-step law (``HoundPhysics``'s rerun), the others are not touched;
- readings delayed (± jitter, drops) per robot, the IMU's period mean, its noise and bias walk,
  CAN quantisation of commands and replies, encoder noise.

Robots of other fidelities share a batch where the fidelities agree in what makes the MuJoCo
model (``model_key``: transmission, drivers, actuator figures) and in the motor region and IMU
noise figures where they have them: an evaluation's ideal and faithful robots run side by side
in one batch, one control period one call for all, each robot's models its own fidelity's.

Pushes (``push``) act on the trunk as ``HoundPhysics.push``'s. Not modelled here (``unsupported``: a
fidelity that needs them is refused with one line, run it on the lockstep robot): reply faults, the
gyro's output lag, the drivers' per-step Python law; nor treadmill belts. Random draws are the batch's own (one generator for all robots), so a
faithful robot here and its lockstep twin see other noise: their results agree in distribution.

Shapes: n robots; motor and joint arrays (n, 12), IMU (n, 3) / quaternions (n, 4) wxyz.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import mujoco.batch
import numpy as np

from hound_deploy import robot
from hound_deploy.errors import HoundInputError
from hw.config import HardwareConfig, TransmissionConfig, load_config
from sim2sim.lockstep import Fidelity
from sim2sim.models import Delay, Quantiser, RobotStreams
from sim2sim.physics import HoundPhysics
from sim2sim.terrain import Scene, Staircase, block_box, staircase_geoms

_CTRL = int(mujoco.mjtState.mjSTATE_CTRL)
_CTRL_XFRC = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED)
_RECORD = ("qpos", "qvel", "sensordata")
_SAVED = ("qpos", "qvel", "qacc_warmstart", "time")
"""The state a period is run again from (no actuator activations, mocap or plugins in this model)."""


def model_key(f: Fidelity) -> tuple:
    """What of a fidelity makes a batch's one MuJoCo model and drivers: robots whose fidelities
    agree in it can share a batch (``RobotBatch``)."""
    return f.transmission, f.drivers, f.params


def _shared(values: list, what: str):
    """The one value of ``values`` that is not None (None if none): robots of a batch that have a
    ``what`` have the same one."""
    given = [v for v in values if v is not None]
    if any(v != given[0] for v in given[1:]):
        raise HoundInputError(f"the robots of a batch that model {what} need the same figures for it: batch them apart")
    return given[0] if given else None


def unsupported(f: Fidelity) -> list[str]:
    """The fidelity's models this batch does not run (module docstring); empty if it runs them all."""
    missing = []
    if f.replies is not None:
        missing.append("reply faults (Fidelity.replies)")
    if f.params is not None and f.params.gyro_lag > 0:
        missing.append("the gyro's output lag")
    if f.drivers != "mujoco":
        missing.append(f"drivers={f.drivers!r} (the per-step reference)")
    return missing


def _where(mask: np.ndarray, new: tuple, old: tuple) -> tuple:
    """Per robot (``mask`` (n,)) ``new``'s arrays (n, ...) where it is set, ``old``'s elsewhere."""
    if mask.all():
        return tuple(new)
    return tuple(np.where(mask.reshape(-1, *[1] * (np.ndim(a) - 1)), a, b) for a, b in zip(new, old))


@dataclass
class BatchReading:
    """What the n robots' loops read at a tick: joint space, body/IMU frame, SI units."""

    q: np.ndarray  # (n, 12) rad
    dq: np.ndarray  # (n, 12) rad/s
    tau: np.ndarray  # (n, 12) N·m
    quat_wxyz: np.ndarray  # (n, 4)
    gyro: np.ndarray  # (n, 3) rad/s
    accel: np.ndarray  # (n, 3) m/s²


class RobotBatch:
    """n robots on one scene, each at its fidelity (``fidelity``: one for all, or one per robot;
    module docstring: which share a batch), each starting in the ``stance`` mode's nominal stance."""

    def __init__(self, n: int, control_period: float, fidelity: Fidelity | Sequence[Fidelity],
                 seeds: Sequence[int] | None = None, *, scene: Scene | None = None, stance: str = "quadruped",
                 config: HardwareConfig | None = None, nthread: int = 0) -> None:
        fs = self.fidelities = tuple([fidelity] * n if isinstance(fidelity, Fidelity) else fidelity)
        """(n,) each robot's fidelity."""
        if len(fs) != n:
            raise HoundInputError(f"RobotBatch needs a fidelity per robot: {len(fs)} for {n}")
        for f in [f for i, f in enumerate(fs) if f not in fs[:i]]:  # each fidelity once (not all hashable)
            missing = unsupported(f)
            if missing:
                raise HoundInputError(f"the batched robots do not model {', '.join(missing)}: run it on the lockstep robot")
            for steps, jitter in ((f.obs_delay, f.obs_jitter), (f.action_delay, f.action_jitter)):
                Delay.check(steps, jitter, f.drop)
        if any(model_key(x) != model_key(fs[0]) for x in fs):
            raise HoundInputError("a batch's robots share one MuJoCo model: their fidelities must agree in "
                                  "transmission, drivers and actuator figures (batch them apart)")
        f = fs[0]
        self.motor_region = _shared([x.motor_region for x in fs], "a motor operating region")
        """The motor operating region of the robots that model one (``bounded``), or None."""
        self.bounded = np.array([x.motor_region is not None for x in fs])
        noise = _shared([None if x.imu_noise is None else dataclasses.replace(x.imu_noise, seed=0, seeds=None)
                         for x in fs], "IMU noise")
        self._noisy = np.array([x.imu_noise is not None for x in fs])
        self._quantised = np.array([x.quantise for x in fs])
        self._obs_delay, self._obs_jitter, self._action_delay, self._action_jitter = (
            np.array([getattr(x, k) for x in fs]) for k in ("obs_delay", "obs_jitter", "action_delay", "action_jitter"))
        self._drop, self._encoder_noise = np.array([x.drop for x in fs]), np.array([x.encoder_noise for x in fs])
        self.n = n
        config = config or load_config()
        if not f.transmission:  # each motor drives its own joint, as LockstepRobot
            config = dataclasses.replace(config, transmission=TransmissionConfig(coupling=((1, 0, 0), (0, 1, 0), (0, 0, 1))))
        self.physics = ph = HoundPhysics(config, motor_region=self.motor_region, scene=scene, drivers="mujoco",
                                         stance=stance, params=f.params)
        m = self.model = ph.model
        self.transmission = ph.transmission
        self.steps = max(1, int(round(control_period / ph.dt)))
        self.period_s = self.steps * ph.dt
        self.batch = b = mujoco.batch.Batch(m, n, nthread=nthread, persistent=True)
        self._state = {name: b.bind(name) for name in _SAVED}
        self._state["qpos"][:] = ph.data.qpos
        self._state["qvel"][:] = ph.data.qvel
        b.forward()
        self._ctrl, self._xmat, self._geom_xpos, self.xpos = b.bind("ctrl"), b.bind("xmat"), b.bind("geom_xpos"), b.bind("xpos")
        self._xfrc = b.bind("xfrc_applied")
        self._push_force = np.zeros((n, 3))
        self._push_steps = np.zeros(n, dtype=int)  # physics steps a push still lasts, + 1 (``HoundPhysics.push``)
        self._iq, self._iv = robot.qpos_indices(m), robot.dof_indices(m)
        self._trunk = m.body(robot.TRUNK_BODY).id
        self.foot_geoms = np.array([m.geom(f"{leg}_foot_geom").id for leg in robot.LEG_NAMES])
        self._sensor = ph._sensor
        seeds = [x.seed for x in fs] if seeds is None else [int(x) for x in seeds]
        if len(seeds) != n:
            raise HoundInputError(f"RobotBatch needs a seed per robot: {len(seeds)} for {n}")
        self._rng = RobotStreams(seeds)  # a robot's draws follow from its seed, whatever runs beside it
        self._quantiser = Quantiser(ph.ranges)
        self._imu_noise = None if noise is None else dataclasses.replace(noise, seeds=tuple(x + 3 for x in seeds))
        # a period's records (per step), and the newest ``obs_delay + 1`` of them per robot
        sd = b.bind("sensordata")
        self.motor_pos = np.tile(ph.motor_pos, (n, 1))
        self.motor_vel = np.tile(ph.motor_vel, (n, 1))
        self.motor_tau = np.zeros((n, 12))
        window = int(self._obs_delay.max()) + 1
        self._hist = {"pos": np.repeat(self.motor_pos[:, None], window, 1), "vel": np.repeat(self.motor_vel[:, None], window, 1),
                      "tau": np.zeros((n, window, 12)), "quat": np.repeat(sd[:, None, self._sensor["imu_quat"]], window, 1)}
        self._reading_held: dict | None = None
        self._imu_mean: tuple[np.ndarray, np.ndarray] | None = None
        self._gyro_now, self._accel_now = sd[:, self._sensor["imu_gyro"]].copy(), sd[:, self._sensor["imu_acc"]].copy()
        self._writes = 0
        self._steps_done = 0
        self._ring = int(self._action_delay.max()) // self.steps + 3  # writes the latency can still reach (drops aside)
        self._held = np.zeros((self._ring, n, 12, 5))  # the last writes' motor setpoints
        self._version = np.ones(n, dtype=np.intp)  # the write each robot's drivers held at the last step
        self._rows = np.arange(n)
        self.reruns = 0
        """Robot-periods run again on the per-step law because the motor region bounded them."""

    # --- the loop's side ------------------------------------------------------------------------
    def read(self) -> BatchReading:
        """Every robot's reading, as ``LockstepRobot.read`` makes one (its delay drawn per robot)."""
        rng, n, h = self._rng, self.n, self._hist
        delay, jitter = self._obs_delay, self._obs_jitter
        d = rng.integers(delay - jitter, delay + 1, (n,)) if jitter.any() else delay
        at = h["pos"].shape[1] - 1 - d
        sample = {k: v[self._rows, at] for k, v in h.items()}
        if self._reading_held is not None and self._drop.any():  # a lost sample: the last delivered one is held
            lost = rng.random((n,)) < self._drop
            for k, v in sample.items():
                v[lost] = self._reading_held[k][lost]
        self._reading_held = sample
        gyro, accel = self._imu_mean if self._imu_mean is not None else (self._gyro_now, self._accel_now)
        if self._imu_noise is not None:
            gyro, accel = _where(self._noisy, self._imu_noise.apply(gyro, accel, self.period_s), (gyro, accel))
        pos, vel, tau = sample["pos"], sample["vel"], sample["tau"]
        if self._quantised.any():
            pos, vel, tau = _where(self._quantised, self._quantiser.reply(pos, vel, tau), (pos, vel, tau))
        tr = self.transmission
        q = tr.to_joint_position(pos)
        if self._encoder_noise.any():
            q = q + rng.normal(0, self._encoder_noise[:, None], q.shape)
        return BatchReading(q, tr.to_joint_velocity(vel), tr.to_joint_torque(tau), sample["quat"].copy(),
                            np.array(gyro), np.array(accel))

    def write(self, q: np.ndarray, dq: np.ndarray, kp: np.ndarray, kd: np.ndarray, tau: np.ndarray,
              live: np.ndarray | None = None) -> None:
        """Joint commands (n, 12) each; then one control period of physics for the ``live`` robots
        (indices; None: all): the others stand still where they are."""
        fields = self.transmission.command_to_motor(q, dq, kp, kd, tau)
        if self._quantised.any():
            fields = _where(self._quantised, self._quantiser.command(*fields), fields)
        self._writes += 1
        self._held[self._writes % self._ring] = np.stack(fields, axis=-1)
        version = self._versions()
        setpoints = self._held[version % self._ring, self._rows[:, None]]  # (n, nstep, 12, 5)
        ids = self._rows if live is None else np.asarray(live, dtype=np.intp)
        if len(ids):
            self._period(ids, setpoints[ids])
        self._steps_done += self.steps

    def _versions(self) -> np.ndarray:
        """(n, nstep): the write each robot's drivers hold at each step of this period
        (``Delay``: the write of ``delay`` steps before, a lost sample holding the last one)."""
        rng, n, steps = self._rng, self.n, self.steps
        shape = (n, steps)  # one draw per robot for the whole period
        delay, jitter = self._action_delay[:, None], self._action_jitter[:, None]
        delays = rng.integers(delay - jitter, delay + 1, shape) if jitter.any() else delay
        version = np.maximum(self._steps_done + np.arange(steps) - delays, 0) // steps + 1
        if self._drop.any():  # a lost sample holds the version before it (this period's, else the last one's)
            kept = np.where(rng.random(shape) < self._drop[:, None], -1, np.arange(steps))
            last = np.maximum.accumulate(kept, axis=1)
            version = np.where(last >= 0, version[self._rows[:, None], last], self._version[:, None])
        version = np.maximum(version, self._writes - self._ring + 1)
        self._version = version[:, -1].copy()
        return version

    def set_courses(self, courses: list[Staircase]) -> None:
        """Each robot its own staircase (n courses of the scene's step count, rises > 0): its
        blocks (``terrain_step{k}``) moved and sized to it, their bounding volumes recomputed."""
        ids = staircase_geoms(self.model)
        if len(ids) == 0 or any(c.count != len(ids) or c.rise <= 0 for c in courses):
            raise HoundInputError(f"set_courses needs a scene with a staircase and {len(ids)}-step courses with a rise")
        x_from, x_to, top = zip(*(c.blocks() for c in courses))
        pos, size = block_box(np.array(x_from), np.array(x_to)[:, None], np.array(top))
        b = self.batch
        b.expand("geom_pos")[:, ids], b.expand("geom_size")[:, ids] = pos, size
        b.set_const()  # mj_setConst reads the geometry: the blocks' bounding volumes follow it
        b.forward()

    def push(self, ids: np.ndarray, force: np.ndarray, duration: float) -> None:
        """World-frame forces (k, 3) [N] at the trunks of robots ``ids`` for ``duration`` [s] from
        their next period (``HoundPhysics.push``)."""
        self._push_force[ids] = force
        self._push_steps[ids] = max(1, int(round(duration / self.physics.dt))) + 1

    def _pushes(self, ids: np.ndarray) -> np.ndarray | None:
        """(k, nstep, nbody · 6): the external forces of this period's steps for robots ``ids``, or
        None if none of them is pushed (as ``HoundPhysics._run_inside``: the force until its end)."""
        left = self._push_steps[ids]
        if not left.any():
            return None
        m, k = self.model, len(ids)
        xfrc = np.zeros((k, self.steps, m.nbody, 6))
        carry = np.arange(self.steps)[None] < (left - 1)[:, None]  # (k, nstep)
        xfrc[:, :, self._trunk, :3] = carry[..., None] * self._push_force[ids][:, None]
        self._push_steps[ids] = np.maximum(left - self.steps, 0)
        return xfrc.reshape(k, self.steps, -1)

    def _period(self, ids: np.ndarray, setpoints: np.ndarray) -> None:
        """One control period for robots ``ids`` on their per-step setpoints (k, nstep, 12, 5)."""
        ph, region, tr = self.physics, self.motor_region, self.transmission
        saved = {name: v[ids].copy() for name, v in self._state.items()} if region is not None else None
        control = ph.driver_controls(setpoints)
        xfrc = self._pushes(ids)
        if xfrc is not None:
            control = np.concatenate([control, xfrc], axis=-1)
        rec = self.batch.rollout(self.steps, control=control, control_spec=_CTRL if xfrc is None else _CTRL_XFRC,
                                 record=_RECORD, ids=ids)
        pos, vel = tr.to_motor_position(rec["qpos"][..., self._iq]), tr.to_motor_velocity(rec["qvel"][..., self._iv])
        pos_before = np.concatenate([self.motor_pos[ids, None], pos[:, :-1]], axis=1)
        vel_before = np.concatenate([self.motor_vel[ids, None], vel[:, :-1]], axis=1)
        tau = ph._driver_torque(*np.moveaxis(setpoints, -1, 0), pos_before, vel_before)
        sensors = rec["sensordata"]
        if region is not None:
            lo, hi = region.bounds(vel_before)
            out = ~((tau >= lo - 1e-9) & (tau <= hi + 1e-9)).all(axis=(1, 2)) & self.bounded[ids]
            if out.any():  # those robots' periods again, from their start, on the per-step law
                self.reruns += int(out.sum())
                pos[out], vel[out], tau[out], sensors[out] = self._rerun(
                    ids[out], setpoints[out], {k: v[out] for k, v in saved.items()}, sensors.shape[-1],
                    None if xfrc is None else xfrc[out])
        self.motor_pos[ids], self.motor_vel[ids], self.motor_tau[ids] = pos[:, -1], vel[:, -1], tau[:, -1]
        window = self._hist["pos"].shape[1]
        s = self._sensor
        for key, new in (("pos", pos), ("vel", vel), ("tau", tau), ("quat", sensors[..., s["imu_quat"]])):
            recent = new if new.shape[1] >= window else np.concatenate([self._hist[key][ids], new], axis=1)
            self._hist[key][ids] = recent[:, -window:]
        gyro, accel = sensors[..., s["imu_gyro"]], sensors[..., s["imu_acc"]]
        if self._imu_mean is None:
            self._imu_mean = (self._gyro_now.copy(), self._accel_now.copy())
        self._imu_mean[0][ids], self._imu_mean[1][ids] = gyro.mean(axis=1), accel.mean(axis=1)

    def _rerun(self, ids: np.ndarray, setpoints: np.ndarray, saved: dict, nsensor: int,
               xfrc: np.ndarray | None) -> tuple[np.ndarray, ...]:
        """The per-step law (``HoundPhysics.step`` with the motor region) for robots ``ids`` from
        their ``saved`` states, under the period's pushes ``xfrc`` (``_pushes``): the period's records
        (motor pos, vel, tau (k, nstep, 12), sensors)."""
        ph, region, tr, b = self.physics, self.motor_region, self.transmission, self.batch
        for name, v in saved.items():
            self._state[name][ids] = v
        ia, pd = robot.actuator_indices(self.model), ph._pd
        p_now, v_now = self.motor_pos[ids].copy(), self.motor_vel[ids].copy()
        sd = b.bind("sensordata")
        k_ids = len(ids)
        pos, vel, tau = (np.empty((k_ids, self.steps, 12)) for _ in range(3))
        sensors = np.empty((k_ids, self.steps, nsensor))
        for k in range(self.steps):
            t = region.limit(ph._driver_torque(*np.moveaxis(setpoints[:, k], -1, 0), p_now, v_now), v_now)
            ctrl = self._ctrl[ids]
            ctrl[:, ia], ctrl[:, pd[0]], ctrl[:, pd[1]] = t, 0.0, 0.0
            self._ctrl[ids] = ctrl
            if xfrc is not None:
                self._xfrc[ids] = xfrc[:, k].reshape(len(ids), *self._xfrc.shape[1:])
            b.step(ids=ids)
            p_now = tr.to_motor_position(self._state["qpos"][ids][:, self._iq])
            v_now = tr.to_motor_velocity(self._state["qvel"][ids][:, self._iv])
            pos[:, k], vel[:, k], tau[:, k], sensors[:, k] = p_now, v_now, t, sd[ids]
        return pos, vel, tau, sensors

    # --- truth ----------------------------------------------------------------------------------
    def velocity_body(self) -> np.ndarray:
        """(n, 3) [m/s] base velocity over the ground in the body frame."""
        rot = self._xmat[:, self._trunk].reshape(-1, 3, 3)
        return np.einsum("nji,nj->ni", rot, self._state["qvel"][:, 0:3])

    @property
    def qpos(self) -> np.ndarray:
        return self._state["qpos"]

    @property
    def qvel(self) -> np.ndarray:
        return self._state["qvel"]

    def trunk_over_feet(self) -> np.ndarray:
        """(n,) [m] the trunk's height over its feet' mean height (``episode.fall_reason``'s measure)."""
        return self._state["qpos"][:, 2] - self._geom_xpos[:, self.foot_geoms, 2].mean(axis=1)
