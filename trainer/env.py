"""Batched HOUND environment on ``mujoco.batch``: 100 Hz control, joint PD at the physics rate.

Shapes (n = num_envs): actions (n, 12) unitless, joint targets q* = q_nom + action_scale · clip(a);
observations (n, obs_size) float32 from ``hound_deploy.observation.ObservationBuilder``;
privileged state (n, 11) = [base linear velocity, body frame (3) | foot contacts (4) |
foot height above the highest terrain sample within 5 cm (4)], the estimator's targets.

PD runs in motor space, as HOUND's drivers do: each motor is a position servo on its own fixed
tendon, whose length is the motor angle θ_m = C q of the configured per-leg coupling (``hw.config``
``TransmissionConfig``; the knee motor moves with hip and knee). So τ_m = k_m (θ*_m − θ_m) − d_m ω_m,
clamped to the drivers' torque range, acts on the joints as Cᵀ τ_m, with motor gains
k_m = k_j / C_ii² from the manifest's joint gains (``Transmission.gains_to_motor``, what the
runtime sends) — the coupling that sim2sim's faithful robot applies. It runs inside MuJoCo at
every physics step (actuator damping is integrated implicitly, which keeps a 5 ms step stable).
Latency: the newest action reaches the servos ``latency_substeps`` physics steps after the
observation it answers (randomised per env; ``decimation`` = one full control tick, as the
deployment loop).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import mujoco.batch
import numpy as np

from hound_deploy import robot
from hound_deploy.gait import GaitClock
from hound_deploy.observation import ObservationBuilder, raw_inputs
from hound_deploy.rotations import nominal_frame, quat_mul, quat_to_rot
from hound_deploy.stand import DEFAULT_KD, DEFAULT_KP
from hound_deploy.supervisor import SupervisorConfig, near_joint_limit, shape_targets, target_limits
from hound_deploy.training_contract import NOMINAL_ORIENTATION
from hw.config import load_config
from hw.protocol import RangeTable
from hw.transmission import Transmission
from sim2sim.actuator_params import ActuatorParams, params_from_dict
from sim2sim.terrain import COURSE_PAST, FLOOR_CONTACT, WIDTH, steps
from trainer.rewards import barrier_reward, standard_reward

PRIVILEGED = (("base_lin_vel", 3), ("foot_contact", 4), ("foot_clearance", 4))
"""Privileged state x_t: the critics' extra inputs and the estimator's outputs, in this order."""
PRIVILEGED_SIZE = sum(s for _, s in PRIVILEGED)
TERRAIN_SAMPLE_RADIUS = 0.05
RESET_CLEARANCE = 0.004
"""[m] the lowest foot above the ground at an episode's start (it drops onto its feet)."""
_STAGE_VEL = int(mujoco.mjtStage.mjSTAGE_VEL)
STEP_COURSE = steps(0.0)
"""The shape of the 'steps' terrain's course (the evaluation's: three consecutive steps); each env
draws its rise and start."""
STEP_START_X = (0.8, 2.0)
"""[m] where an env's first step edge lies ahead of the robot (world x)."""
STEP_MIN_THICKNESS = 0.01
"""[m] a block's height when its course is flat (sunk below the floor)."""


def motor_coupling() -> np.ndarray:
    """C (12, 12): unsigned motor angles θ_m = C q (JOINT_NAMES order) of the configured transmission."""
    return Transmission(load_config().transmission).coupling


def build_model(terrain: str = "flat", physics_dt: float = 0.005, kp=DEFAULT_KP, kd=DEFAULT_KD,
                params: ActuatorParams | None = None) -> mujoco.MjModel:
    """The robot scene with one motor-space position servo per motor (joint gains kp, kd [N·m/rad,
    N·m·s/rad] mapped to motor gains) and, for 'steps', the blocks of a consecutive-step course
    (``STEP_COURSE``, each env's own rise and start: ``HoundEnv._reset``); ``params``: actuator
    figures other than the robot file's (the joints' and the drivers' effective gains and torque limits)."""
    spec = mujoco.MjSpec.from_file(str(robot.SCENE_PATH))
    if terrain == "steps":
        for k in range(STEP_COURSE.count):
            spec.worldbody.add_geom(name=f"step_box_{k}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[1.0, WIDTH / 2, 0.01],
                                    pos=[0.0, 0.0, -1.0], friction=list(spec.geom("floor").friction), **FLOOR_CONTACT)
    hw = load_config()
    transmission = Transmission(hw.transmission)
    robot.add_motor_tendons(spec, transmission.coupling)
    model = spec.compile()
    robot._check_names(model)
    model.opt.timestep = physics_dt
    act = robot.actuator_indices(model)
    kp_m, kd_m = transmission.gains_to_motor(kp), transmission.gains_to_motor(kd)
    effort = RangeTable(hw.ranges).t_max
    if params is not None:
        params.apply(model)
        kp_m, kd_m = kp_m * params.kp_scale, kd_m * params.kd_scale
        effort = np.minimum(effort, params.torque_limit)
    model.actuator_gaintype[act] = mujoco.mjtGain.mjGAIN_FIXED
    model.actuator_biastype[act] = mujoco.mjtBias.mjBIAS_AFFINE
    model.actuator_gainprm[act, :] = 0.0
    model.actuator_biasprm[act, :] = 0.0
    model.actuator_gainprm[act, 0] = kp_m
    model.actuator_biasprm[act, 1] = -kp_m
    model.actuator_biasprm[act, 2] = -kd_m
    model.actuator_ctrllimited[act] = 0
    model.actuator_forcelimited[act] = 1
    model.actuator_forcerange[act] = np.stack([-effort, effort], axis=-1)
    return model


def foot_positions_body(site_xpos: np.ndarray, trunk_pos: np.ndarray, trunk_rot: np.ndarray) -> np.ndarray:
    """Foot sites (n, 4, 3) world -> trunk frame: R^T (p − p_trunk); equals Pinocchio's body-frame feet."""
    return np.einsum("nji,nkj->nki", trunk_rot, site_xpos - trunk_pos[:, None, :])


@dataclass
class StepInfo:
    """What ``step`` returns besides observations (all (n,) unless noted)."""

    rewards: dict[str, np.ndarray]  # {"barrier": (n,), "standard": (n,)}
    done: np.ndarray  # bool: episode ended (termination or timeout)
    timeout: np.ndarray  # bool: ended by the time limit (bootstrap the value)
    log: dict[str, float]  # scalar means for TensorBoard


class HoundEnv:
    """n HOUND simulations stepping together at 100 Hz (see module docstring for shapes)."""

    def __init__(self, task, seed: int = 0, num_envs: int | None = None) -> None:
        self.task = task
        cfg = self.cfg = task.env
        self.num_envs = n = num_envs or cfg.num_envs
        self.rng = np.random.default_rng(seed)
        self.dt = cfg.physics_dt * cfg.decimation
        self.max_steps = int(round(cfg.episode_s / self.dt))
        self.actuators = None if cfg.actuator_figures is None else params_from_dict(cfg.actuator_figures,
                                                                                     ActuatorParams.defaults())
        """The fidelity file's figures training runs with (None: the robot file's)."""
        self.model = build_model(cfg.terrain, cfg.physics_dt, params=self.actuators)
        m = self.model
        self.batch = mujoco.batch.Batch(m, n, nthread=cfg.nthread, persistent=True)
        b = self.batch
        self.qpos, self.qvel, self.ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        self.site_xpos, self.xpos, self.cfrc = b.bind("site_xpos"), b.bind("xpos"), b.bind("cfrc_ext")
        self.act_force = b.bind("actuator_force")
        self.iq = robot.qpos_indices(m)
        self.iv = robot.dof_indices(m)
        self.iact = robot.actuator_indices(m)
        self.foot_sites = np.array([m.site(s).id for s in robot.FOOT_SITES])
        self.foot_bodies = np.array([m.body(b).id for b in robot.FOOT_BODIES])
        self.roll_bodies = np.array([m.body(r).id for r in robot.ROLL_BODIES])
        bad = ["trunk"] + [f"{leg}_{p}" for leg in robot.LEG_NAMES for p in ("roll_link", "thigh")]
        self.bad_bodies = np.array([m.body(x).id for x in bad])
        """Bodies whose contact ends the episode: trunk, roll links, thighs (calves and feet may touch)."""
        self.trunk = m.body("trunk").id
        self.nominal = robot.NOMINAL_POSES[task.mode].copy()  # the mode's posture (quadruped, biped)
        self.nominal_quat = np.array(NOMINAL_ORIENTATION[task.mode])
        self.kp0 = m.actuator_gainprm[self.iact, 0].copy()  # motor gains (see build_model)
        self.kd0 = -m.actuator_biasprm[self.iact, 2].copy()
        self.coupling_t = motor_coupling().T  # joint targets (n, 12) @ Cᵀ = motor targets
        self._setup_randomisation()
        self.step_boxes = (np.array([m.geom(f"step_box_{k}").id for k in range(STEP_COURSE.count)])
                           if cfg.terrain == "steps" else None)
        self.step_rise = np.zeros(n)  # [m] each env's course (STEP_COURSE's shape)
        self.step_x0 = np.full(n, 1e9)  # [m] world x of its first edge
        self.step_level = cfg.step_curriculum.start
        """[m] the rise's current upper bound (the step curriculum's level)."""
        self.step_success = np.nan
        """The last judged pool's share of crossed courses (NaN before the first)."""
        self._step_results: list[np.ndarray] = []
        self._commanded_x = np.zeros(n)
        """[m] Σ v_x* dt over each episode so far: how far its commands would have carried it."""

        self.frame = nominal_frame(NOMINAL_ORIENTATION[task.mode])
        """The mode's frame (``rotations.nominal_frame``): the biped's turned 90° nose up, None for
        the quadruped; base velocities, gravity and the observation are expressed in it."""
        self.gait = GaitClock(task.gait, n)
        self.obs_builder = ObservationBuilder(task.observation_terms, n)
        self.obs_size = self.obs_builder.size
        self.priv_size = PRIVILEGED_SIZE
        self.num_actions = len(robot.JOINT_NAMES)

        z = lambda *s: np.zeros((n, *s))
        self.command = z(3)
        self.actions, self.prev_actions, self.prev2_actions = z(12), z(12), z(12)
        self.target = np.tile(self.nominal, (n, 1))
        self.supervisor = supervisor = SupervisorConfig()
        self.target_lo, self.target_hi = target_limits(supervisor)
        self.max_target_step = supervisor.max_target_rate * cfg.physics_dt * cfg.decimation
        self.cos_max_tilt = float(np.cos(supervisor.max_tilt))
        """Episodes end where the supervisor faults: the trunk tilted past ``max_tilt``."""
        self.prev_target, self.prev2_target = self.target.copy(), self.target.copy()
        self.latency = np.zeros(n, dtype=int)
        self.reading_age = np.zeros(n, dtype=int)  # control periods (cfg.reading_age_ticks)
        self._last_reading: tuple[np.ndarray, ...] | None = None  # (q, dq, feet_body) of the tick before
        self.episode_step = np.zeros(n, dtype=int)
        self.cmd_timer = np.zeros(n, dtype=int)
        curriculum = cfg.commands.curriculum
        self.vx_max = curriculum.start if curriculum else cfg.commands.vx[1]
        """The forward command's current upper bound [m/s] (the speed curriculum's level)."""
        self.vx_success = np.nan
        """The last judged pool's share of tracked segments (NaN before the first)."""
        self._segment_error = z()  # Σ |v_x^cmd − v_x| over the settled part of the segment [m/s]
        self._segment_steps = np.zeros(n, dtype=int)  # steps since the segment's start
        self._settle_steps = round(curriculum.settle_s / self.dt) if curriculum else 0
        self._segment_results: list[np.ndarray] = []  # per judged segment: tracked (bool)
        self.push_timer = np.zeros(n, dtype=int)
        self.air_time = z(4)
        self.last_contact = np.ones((n, 4), dtype=bool)
        self.prev_foot_world = z(4, 3)
        self.episode_return = {c: z() for c in ("barrier", "standard")}
        self.record: list | None = None
        """Set to a list to record env 0's raw inputs, reset flag and observation at every step."""
        self._reset_qpos = self._nominal_qpos()
        self._nominal_feet = self._nominal_foot_positions()
        self.reset_all()

    # --- set-up ---------------------------------------------------------------------------------
    def _setup_randomisation(self) -> None:
        b, m, n = self.batch, self.model, self.num_envs
        self.friction = b.expand("geom_friction")
        self.foot_geoms = np.array([m.geom(f"{leg}_foot_geom").id for leg in robot.LEG_NAMES])
        self.body_mass = b.expand("body_mass")
        self.base_mass = float(m.body_mass[self.trunk])
        self.gainprm = b.expand("actuator_gainprm")
        self.biasprm = b.expand("actuator_biasprm")
        self._randomise(np.arange(n))

    def _randomise(self, ids: np.ndarray) -> None:
        cfg, k, rng = self.cfg, len(ids), self.rng
        self.friction[np.ix_(ids, self.foot_geoms, [0])] = rng.uniform(*cfg.friction, (k, 1, 1))
        self.body_mass[ids, self.trunk] = self.base_mass + rng.uniform(*cfg.added_mass, k)
        gs = rng.uniform(*cfg.gain_scale, (k, 1))
        kp, kd = self.kp0 * gs, self.kd0 * rng.uniform(*cfg.gain_scale, (k, 1))
        self.gainprm[np.ix_(ids, self.iact, [0])] = kp[..., None]
        self.biasprm[np.ix_(ids, self.iact, [1])] = -kp[..., None]
        self.biasprm[np.ix_(ids, self.iact, [2])] = -kd[..., None]

    def _nominal_qpos(self) -> np.ndarray:
        """qpos (19,) of the mode's nominal stance: its posture and trunk orientation, the lowest
        foot ``RESET_CLEARANCE`` above the ground (the quadruped's trunk at 0.58 m)."""
        return robot.nominal_qpos(self.task.mode, self.model, RESET_CLEARANCE)

    def _nominal_foot_positions(self) -> np.ndarray:
        """Foot positions (4, 3) [m] of the nominal stance in the mode's frame."""
        d = mujoco.MjData(self.model)
        d.qpos[:] = self._nominal_qpos()
        mujoco.mj_kinematics(self.model, d)
        rot = d.xmat[self.trunk].reshape(1, 3, 3)
        feet = foot_positions_body(d.site_xpos[self.foot_sites][None], d.xpos[self.trunk][None], rot)[0]
        return feet if self.frame is None else feet @ self.frame.T

    # --- commands, terrain ------------------------------------------------------------------------
    def _sample_commands(self, ids: np.ndarray) -> None:
        c, k, rng = self.cfg.commands, len(ids), self.rng
        cmd = np.stack([rng.uniform(c.vx[0], self.vx_max, k), rng.uniform(*c.vy, k), rng.uniform(*c.wz, k)], axis=-1)
        u = rng.uniform(size=k)
        fwd = u < c.forward_fraction
        cmd[fwd, 0] = rng.uniform(max(0.0, c.vx[0]), self.vx_max, fwd.sum())
        cmd[fwd, 1:] *= 0.25
        cmd[(u >= c.forward_fraction) & (u < c.forward_fraction + c.zero_fraction)] = 0.0
        self.command[ids] = cmd
        self.cmd_timer[ids] = int(round(c.resample_s / self.dt))
        self._segment_error[ids] = 0.0
        self._segment_steps[ids] = 0

    def _track_segments(self, vx: np.ndarray) -> None:
        """One step of every env's command segment at forward speed ``vx`` (n,) [m/s, policy
        frame]: its error counts once the segment has settled (``SpeedCurriculum.settle_s``)."""
        settled = self._segment_steps >= self._settle_steps
        self._segment_error += np.abs(self.command[:, 0] - vx) * settled
        self._segment_steps += 1

    def _judge_segments(self, ids: np.ndarray, failed: np.ndarray) -> None:
        """The speed curriculum: segments ending for ``ids`` (``failed``: by a fall) that were
        commanded in the top band are judged; a full pool that tracked well raises ``vx_max``."""
        k = self.cfg.commands.curriculum
        if k is None or self.vx_max >= self.cfg.commands.vx[1]:
            return
        top = self.command[ids, 0] >= self.vx_max - k.band
        settled = self._segment_steps[ids] - self._settle_steps
        segment = round(self.cfg.commands.resample_s / self.dt)
        judged = top & (failed | (settled >= (segment - self._settle_steps) // 2))
        if not judged.any():
            return
        mean_error = self._segment_error[ids] / np.maximum(settled, 1)
        self._segment_results.append((~failed & (mean_error < k.max_error))[judged])
        results = np.concatenate(self._segment_results)
        if len(results) >= k.pool:
            self.vx_success = float(results.mean())
            if results.mean() >= k.success:
                self.vx_max = min(self.vx_max + k.step, self.cfg.commands.vx[1])
            self._segment_results.clear()

    def _judge_steps(self, ids: np.ndarray, failed: np.ndarray) -> None:
        """The step curriculum: episodes ending for ``ids`` (``failed``: by a fall) whose rise was in
        the top band are judged if they fell or their commands would have carried the robot across
        (its commanded forward distance from the start, x = 0, less its roll joints' present distance
        behind the trunk: a command too slow for the episode says nothing of climbing); crossed as
        the Max-Height scenario's success: every roll joint ``COURSE_PAST`` past the last edge. A full
        pool that crossed raises ``step_level``."""
        k = self.cfg.step_curriculum
        if self.step_boxes is None or self.step_level >= k.top:
            return
        goal = self.step_x0[ids] + (STEP_COURSE.count - 1) * STEP_COURSE.tread + COURSE_PAST
        roll_x = self.xpos[ids][:, self.roll_bodies, 0].min(axis=1)
        behind = self.base_pos[ids, 0] - roll_x
        judged = ((self.step_rise[ids] > 0) & (self.step_rise[ids] >= self.step_level - k.band)
                  & (failed | (self._commanded_x[ids] - behind >= goal)))
        if not judged.any():
            return
        self._step_results.append((~failed & (roll_x >= goal))[judged])
        results = np.concatenate(self._step_results)
        if len(results) >= k.pool:
            self.step_success = float(results.mean())
            if results.mean() >= k.success:
                self.step_level = min(self.step_level + k.step, k.top)
            self._step_results.clear()

    def curriculum_state(self) -> dict:
        """What a resumed run needs of the curricula (``load_curriculum_state``)."""
        return {"vx_max": float(self.vx_max), "step_level": float(self.step_level)}

    def load_curriculum_state(self, state: dict) -> None:
        self.vx_max = float(state["vx_max"])
        self.step_level = float(state.get("step_level", self.step_level))

    def terrain_height(self, xy: np.ndarray) -> np.ndarray:
        """Terrain height [m] under world points xy (n, k, 2): flat 0, or each env's step course."""
        if self.step_boxes is None:
            return np.zeros(xy.shape[:-1])
        h = STEP_COURSE.height(xy[..., 0], self.step_x0, self.step_rise)
        return np.where(np.abs(xy[..., 1]) <= WIDTH / 2, h, 0.0)

    def _terrain_max_around(self, feet_xy: np.ndarray) -> np.ndarray:
        r = TERRAIN_SAMPLE_RADIUS
        offs = np.array([[0, 0], [r, 0], [-r, 0], [0, r], [0, -r]])
        pts = feet_xy[:, :, None, :] + offs  # (n, 4, 5, 2)
        h = self.terrain_height(pts.reshape(len(pts), -1, 2)).reshape(len(pts), 4, 5)
        return h.max(axis=-1)

    # --- reset ----------------------------------------------------------------------------------
    def reset_all(self) -> np.ndarray:
        self._reset(np.arange(self.num_envs))
        self._last_reading = None
        self.episode_step[:] = self.rng.integers(0, self.max_steps, self.num_envs)  # spread timeouts
        self._update_state()
        return self._observe(self.gait.state(self.command))

    def _reset(self, ids: np.ndarray) -> None:
        if len(ids) == 0:
            return
        k, rng, cfg = len(ids), self.rng, self.cfg
        self._randomise(ids)
        if self.step_boxes is not None:
            sc = cfg.step_curriculum
            self.step_rise[ids] = rng.uniform(0.0, self.step_level, k) * (rng.uniform(size=k) >= sc.flat)
            self.step_x0[ids] = rng.uniform(*STEP_START_X, k)
            x_from, x_to, top = STEP_COURSE.blocks(self.step_x0[ids], self.step_rise[ids])  # (k, count)
            half_z = np.maximum(top, STEP_MIN_THICKNESS) / 2  # from the floor up to its top (a flat course: sunk)
            gpos, gsize = self.batch.expand("geom_pos"), self.batch.expand("geom_size")
            gpos[np.ix_(ids, self.step_boxes)] = np.stack(
                [(x_from + x_to[:, None]) / 2, np.zeros_like(top), np.where(top > 0, half_z, -half_z)], axis=-1)
            gsize[np.ix_(ids, self.step_boxes)] = np.stack(
                [(x_to[:, None] - x_from) / 2, np.full_like(top, WIDTH / 2), half_z], axis=-1)
        self.batch.set_const(ids)  # after every input of mj_setConst: masses, and the blocks' bounding volumes
        qpos = np.tile(self._reset_qpos, (k, 1))  # the mode's nominal stance, turned to a random heading
        yaw = rng.uniform(-np.pi, np.pi, k) if self.step_boxes is None else rng.uniform(-0.3, 0.3, k)
        heading = np.stack([np.cos(yaw / 2), np.zeros(k), np.zeros(k), np.sin(yaw / 2)], axis=-1)
        qpos[:, 3:7] = quat_mul(heading, np.broadcast_to(self.nominal_quat, (k, 4)))
        qpos[:, 7:] += rng.uniform(-1, 1, (k, 12)) * cfg.init_noise
        qpos[:, 7:] = np.clip(qpos[:, 7:], robot.JOINT_LOWER, robot.JOINT_UPPER)
        qvel = np.zeros((k, self.model.nv))
        qvel[:, :6] = rng.uniform(-1, 1, (k, 6)) * cfg.init_noise * np.array([2, 2, 1, 2, 2, 2])
        self.batch.reset(ids, stage=int(mujoco.mjtStage.mjSTAGE_NONE))
        self.qpos[ids] = qpos
        self.qvel[ids] = qvel
        self.batch.forward(ids)
        self.gait.reset(ids, 0.0)
        self.obs_builder.reset(ids)
        self._sample_commands(ids)
        self.actions[ids] = self.prev_actions[ids] = self.prev2_actions[ids] = 0.0
        self.target[ids] = self.prev_target[ids] = self.prev2_target[ids] = qpos[:, 7:]
        self.latency[ids] = rng.integers(cfg.latency_substeps[0], cfg.latency_substeps[1] + 1, k)
        self.reading_age[ids] = rng.integers(cfg.reading_age_ticks[0], cfg.reading_age_ticks[1] + 1, k)
        self.episode_step[ids] = 0
        self._commanded_x[ids] = 0.0
        self.push_timer[ids] = rng.integers(1, max(2, int(cfg.push_interval_s / self.dt)), k)
        self.air_time[ids] = 0.0
        self.last_contact[ids] = True
        self.prev_foot_world[ids] = self.site_xpos[ids][:, self.foot_sites]
        for v in self.episode_return.values():
            v[ids] = 0.0

    # --- state ----------------------------------------------------------------------------------
    def _update_state(self) -> None:
        """Read the batch into (n, ...) arrays used by observations and rewards."""
        qpos, qvel = self.qpos, self.qvel
        self.base_pos = qpos[:, 0:3].copy()
        self.quat = qpos[:, 3:7].copy()
        self.rot = quat_to_rot(self.quat)
        self.lin_vel = np.einsum("nji,nj->ni", self.rot, qvel[:, 0:3])  # body frame
        self.gyro = qvel[:, 3:6].copy()  # body frame (MuJoCo free joint): what the IMU reads
        self.ang_vel = self.gyro
        self.gravity = -self.rot[:, 2, :]  # gravity direction, body frame (third row of R, negated)
        if self.frame is not None:  # the mode's frame: an upright biped walking forward reads +v_x
            self.lin_vel, self.ang_vel, self.gravity = (v @ self.frame.T for v in (self.lin_vel, self.ang_vel,
                                                                                  self.gravity))
        self.q = qpos[:, self.iq].copy()
        self.dq = qvel[:, self.iv].copy()
        self.foot_world = self.site_xpos[:, self.foot_sites].copy()
        self.feet_body = foot_positions_body(self.foot_world, self.base_pos, self.rot)
        self.contact = robot.in_contact(self.cfrc[:, self.foot_bodies])
        self.bad_contact = robot.in_contact(self.cfrc[:, self.bad_bodies]).any(axis=1)
        self.terrain_max = self._terrain_max_around(self.foot_world[..., :2])
        self.foot_height = self.foot_world[..., 2] - robot.FOOT_RADIUS  # lowest point of the foot sphere
        roll = self.xpos[:, self.roll_bodies]
        ground = self.terrain_height(roll[..., :2])
        h = roll[..., 2] - ground
        self.height_hind, self.height_front = h[:, 0:2].mean(1), h[:, 2:4].mean(1)

    def privileged(self) -> np.ndarray:
        """x_t (n, 11): base linear velocity (body), foot contacts, foot height above terrain max."""
        return np.concatenate([self.lin_vel, self.contact.astype(float),
                               self.foot_height - self.terrain_max], axis=1).astype(np.float32)

    def _observe(self, gstate) -> np.ndarray:
        n, rng, s = self.num_envs, self.rng, self.cfg.obs_noise
        q, dq, feet = self._joint_readings()
        quat = self.quat
        if s:
            quat = quat + rng.normal(0, 0.01 * s, quat.shape)
            quat /= np.linalg.norm(quat, axis=1, keepdims=True)
        kw = dict(
            quat_wxyz=quat, gyro=self.gyro + rng.normal(0, 0.1 * s, (n, 3)),
            q=q + rng.normal(0, 0.005 * s, (n, 12)), dq=dq + rng.normal(0, 0.3 * s, (n, 12)),
            q_target_prev=self.target, foot_pos_body=feet + rng.normal(0, 0.003 * s, (n, 4, 3)),
            prev_action=self.actions, command=self.command, cyclic=gstate.cyclic, stand=gstate.stand,
            nominal_pose=self.nominal)
        fresh0 = bool(self.obs_builder._fresh[0])
        obs = self.obs_builder.build(raw_inputs(**kw, frame=self.frame))  # the IMU's body-frame readings, turned
        if self.record is not None:
            self.record.append({"inputs": {k: np.array(v[0:1]) if isinstance(v, np.ndarray) and v.ndim and len(v) == n
                                           else np.array(v) for k, v in kw.items()},
                                "reset": fresh0, "obs": obs[0:1].copy()})
        return obs

    def _joint_readings(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q (n, 12), dq (n, 12), feet (n, 4, 3) as each env's policy reads them: this tick's, or the
        tick before's where its reading age is one period (a fresh episode has none older)."""
        now = (self.q, self.dq, self.feet_body)
        if self._last_reading is None:
            return now
        old = (self.reading_age > 0) & (self.episode_step > 0)
        return tuple(np.where(old.reshape(-1, *[1] * (x.ndim - 1)), prev, x) for prev, x in zip(self._last_reading, now))

    # --- step -----------------------------------------------------------------------------------
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, StepInfo]:
        """Apply actions (n, 12); advance 10 ms; return next observations (n, obs_size) and StepInfo.

        Envs that ended are reset inside; their returned observation is the new episode's first.
        """
        cfg = self.cfg
        a = np.clip(np.asarray(actions, dtype=float), -cfg.action_clip, cfg.action_clip)
        self.prev2_actions[:] = self.prev_actions
        self.prev_actions[:] = self.actions
        self.actions[:] = a
        self.prev2_target[:] = self.prev_target
        self.prev_target[:] = self.target
        # as the robot's supervisor shapes them (one definition: the observation's previous target
        # is what the drivers were sent, in training and on the robot)
        self.target[:] = shape_targets(self.nominal + cfg.action_scale * a, self.prev_target, self.target_lo,
                                       self.target_hi, self.max_target_step)[0]
        self._push()
        dec = cfg.decimation
        for s in range(dec):
            # the action issued k ticks ago (issue time -k*dec substeps) applies once s >= latency - k*dec
            new = (s >= self.latency)[:, None]
            mid = (s >= self.latency - dec)[:, None]
            target = np.where(new, self.target, np.where(mid, self.prev_target, self.prev2_target))
            self.ctrl[:, self.iact] = target @ self.coupling_t
            self.batch.step(nstep=1, stage=_STAGE_VEL if s == dec - 1 else 0)
        self.episode_step += 1
        self._commanded_x += self.command[:, 0] * self.dt
        gstate = self.gait.step(self.dt, self.command)
        self._last_reading = (self.q, self.dq, self.feet_body)  # _update_state makes new arrays
        self._update_state()
        rewards, terminated, log = self._rewards(gstate)
        timeout = self.episode_step >= self.max_steps
        done = terminated | timeout
        for c, r in rewards.items():
            self.episode_return[c] += r
        log["episode_return_standard"] = float(self.episode_return["standard"][done].mean()) if done.any() else np.nan
        log["episode_return_barrier"] = float(self.episode_return["barrier"][done].mean()) if done.any() else np.nan
        log["termination_rate"] = float(terminated.mean())
        self.prev_foot_world[:] = self.foot_world
        self._track_segments(self.lin_vel[:, 0])
        log["curriculum/vx_max"] = self.vx_max
        log["curriculum/vx_success"] = self.vx_success
        if self.step_boxes is not None:
            log["curriculum/step_level"] = self.step_level
            log["curriculum/step_success"] = self.step_success
        # command resampling
        self.cmd_timer -= 1
        resample = np.flatnonzero((self.cmd_timer <= 0) & ~done)
        if len(resample):
            self._judge_segments(resample, np.zeros(len(resample), dtype=bool))
            self._sample_commands(resample)
        ids = np.flatnonzero(done)
        if len(ids):
            self._judge_segments(ids, terminated[ids])
            self._judge_steps(ids, terminated[ids])
            self._reset(ids)
            self._update_state()
            gstate = self.gait.state(self.command)
        obs = self._observe(gstate)
        return obs, StepInfo(rewards, done, timeout & ~terminated, log)

    def _push(self) -> None:
        self.push_timer -= 1
        ids = np.flatnonzero(self.push_timer <= 0)
        if len(ids):
            v = self.cfg.push_velocity
            self.qvel[ids, 0:2] += self.rng.uniform(-v, v, (len(ids), 2))
            self.push_timer[ids] = int(self.cfg.push_interval_s / self.dt)

    # --- rewards --------------------------------------------------------------------------------
    def constraint_values(self, gstate) -> dict[str, np.ndarray]:
        """Every constraint variable of ``hound_deploy.constraints.CONSTRAINTS`` at the current state."""
        f, l = self.gait.constraints(gstate, self.contact, self.foot_height, self.terrain_max)
        err = self.command - np.concatenate([self.lin_vel[:, :2], self.ang_vel[:, 2:3]], axis=1)
        return {
            "gait": f, "foot_clearance": l, "joint_pos": self.q - self.nominal,
            "body_height_front": self.height_front[:, None], "body_height_hind": self.height_hind[:, None],
            "vel_error_x": err[:, 0:1], "vel_error_y": err[:, 1:2], "yaw_rate_error": err[:, 2:3],
            "ang_vel_x": self.ang_vel[:, 0:1], "ang_vel_y": self.ang_vel[:, 1:2], "lin_vel_z": self.lin_vel[:, 2:3],
            "joint_vel": self.dq,
        }

    def _rewards(self, gstate):
        task, sc = self.task, self.task.standard
        values = self.constraint_values(gstate)
        active = {"gait": self.gait.active[None, :], "foot_clearance": self.gait.active[None, :]}
        r_bar, bterms, bviol = barrier_reward(values, task.barrier_table, active, speed=self.command[:, 0])

        err = self.command - np.concatenate([self.lin_vel[:, :2], self.ang_vel[:, 2:3]], axis=1)
        foot_vel = (self.foot_world - self.prev_foot_world) / self.dt
        slip = (self.contact * np.sum(foot_vel[..., :2] ** 2, axis=-1)).sum(1)
        torque_sq = np.sum(self.act_force[:, self.iact] ** 2, axis=1)
        smooth = np.sum((self.actions - 2 * self.prev_actions + self.prev2_actions) ** 2, axis=1)
        g = self.gravity  # in the mode's frame: (0, 0, -1) when the trunk is nominal
        orient = g[:, 0] ** 2 + g[:, 1] ** 2
        hdiff = (self.height_front - self.height_hind) ** 2
        feet = self.feet_body if self.frame is None else self.feet_body @ self.frame.T  # the mode's frame
        fpos = np.sum((feet[..., :2] - self._nominal_feet[None, :, :2]) ** 2, axis=(1, 2))
        first = self.contact & ~self.last_contact
        self.air_time += self.dt
        air = (first * np.minimum(self.air_time, 0.5 * gstate.period[:, None])).sum(1)
        self.air_time[self.contact] = 0.0
        self.last_contact[:] = self.contact
        r_std, r_pos, r_neg = standard_reward(
            sc, vel_err_xy_sq=np.sum(err[:, :2] ** 2, axis=1), yaw_err_sq=err[:, 2] ** 2, foot_slip=slip,
            torque_sq=torque_sq, action_smooth_sq=smooth, orientation_sq=orient, height_diff_sq=hdiff,
            foot_pos_sq=fpos, air_time=air if task.baseline else None)

        gz = g[:, 2]
        tilted = -gz < self.cos_max_tilt  # the deployed supervisor's tilt fault (from the mode's nominal orientation)
        terminated = self.bad_contact | tilted | (self.base_pos[:, 2] - self.terrain_height(self.base_pos[:, None, :2])[:, 0] < 0.25)
        terminated |= near_joint_limit(self.q, self.supervisor).any(axis=1)  # the deployed supervisor's fault
        terminated &= self.episode_step > 1
        r_std = r_std - sc.termination_penalty * terminated
        rewards = {"standard": r_std * self.dt * 100.0}
        if not task.baseline:
            rewards["barrier"] = r_bar
        log = {f"barrier/{k}": float(v.mean()) for k, v in bterms.items()}
        log.update({f"violation/{k}": float(v.mean()) for k, v in bviol.items()})
        moving = ~gstate.stand
        log.update({
            "reward/barrier": float(r_bar.mean()), "reward/standard": float(r_std.mean()),
            "reward/r_pos": float(r_pos.mean()), "reward/r_neg": float(r_neg.mean()),
            "tracking/vx_abs_err": float(np.abs(err[:, 0]).mean()), "tracking/vy_abs_err": float(np.abs(err[:, 1]).mean()),
            "tracking/wz_abs_err": float(np.abs(err[:, 2]).mean()),
            "gait/contact_agreement": float(((self.contact == (gstate.g > 0))[moving]).mean()) if moving.any() else np.nan,
        })
        return rewards, terminated, log
