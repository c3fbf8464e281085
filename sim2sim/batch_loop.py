"""``BatchController``: the deploy loop's tick over n robots at once, on a ``RobotBatch``.

Each tick does for every robot what ``hound_deploy.controller.Controller.tick`` does for one:
read → observe (``raw_inputs`` + ``ObservationBuilder``; the feet by Pinocchio from the reading)
→ one policy call for all robots → ``Manifest.joint_targets`` → the supervisor's checks and
target shaping (``shape_targets``, ``stand_up_target``, ``tilt_angle``, ``near_joint_limit``: the
supervisor's own functions) → write. The modes advance together: every robot starts damped,
stands up and enters POLICY on the same ticks, kept by one ``SafetySupervisor``; each robot's
faults are its own and latched (it is damped from then on); the caller's ``hook`` ends a robot's
run (the tracking battery's at its first fault, as ``episode.fall_reason`` ends a lockstep
episode). ``Controller.run``'s loop is ``run``'s: the hook sees every tick's start, before the
command is read.

Not here (the lockstep ``Controller`` is the reference for them): the state estimator and its
height and estimate checks, operator requests, overrun and stale-reply checks, telemetry.

Shapes: n robots; commands (n, 3) [v_x, v_y m/s, ω_z rad/s] in the policy's frame.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from hound_deploy import robot
from hound_deploy.bundle import Bundle
from hound_deploy.clock import SimClock
from hound_deploy.faults import Fault
from hound_deploy.gait import GaitClock
from hound_deploy.kinematics import Kinematics
from hound_deploy.observation import ObservationBuilder, raw_inputs
from hound_deploy.rotations import nominal_frame
from hound_deploy.supervisor import (Mode, SafetySupervisor, SupervisorConfig, near_joint_limit, shape_targets,
                                     stand_up_target, tilt_angle)
from sim2sim.batch_robot import BatchReading, RobotBatch


class BatchController:
    """n robots, one bundle, one simulated clock (module docstring)."""

    def __init__(self, robots: RobotBatch, bundle: Bundle, clock: SimClock,
                 supervisor_config: SupervisorConfig | None = None) -> None:
        self.robots, self.bundle, self.clock = robots, bundle, clock
        self.manifest = m = bundle.manifest
        self.period = m.control_period
        n = self.n = robots.n
        self.supervisor = SafetySupervisor(kp=m.kp.copy(), kd=m.kd.copy(), default_pose=m.default_pose.copy(),
                                           config=supervisor_config or SupervisorConfig(),
                                           locomotion=m.training.mode if m.training is not None else "quadruped")
        self.obs = ObservationBuilder(m.observation_terms, num_envs=n)
        self.gait = GaitClock(m.gait, num_envs=n)
        self.frame = nominal_frame(m.nominal_orientation)
        self.kin = Kinematics()
        limits = m.training.command_limits() if m.training is not None else None
        self.command_limits = None if limits is None else (np.array(limits[0]), np.array(limits[1]))
        self.tick_index = 0
        self.t0 = 0.0
        self.prev_action = np.zeros((n, 12))
        self.prev_target = np.tile(m.default_pose, (n, 1))
        self.live = np.ones(n, dtype=bool)
        """Robots still running: not ended by the caller's hook."""
        self.faults: list[list[Fault]] = [[] for _ in range(n)]
        """Each robot's faults, each kind once, in the order found (damped from the first on)."""
        self.latched = np.zeros(n, dtype=bool)
        """(n,) the robots that faulted."""
        self._stand_from: np.ndarray | None = None
        self._last_target: np.ndarray | None = None
        self._in_policy = False
        self._feet = np.zeros((n, 4, 3))

    def _fault(self, found: np.ndarray, make: Callable[[int], Fault]) -> None:
        """Record ``make(i)`` for the live robots ``found`` (an ended robot's run is over: its lockstep
        twin reads nothing more)."""
        for i in np.flatnonzero(found & self.live):
            fault = make(i)
            if all(f.kind != fault.kind for f in self.faults[i]):
                self.faults[i].append(fault)
                self.latched[i] = True

    def _check(self, state: BatchReading) -> None:
        """The supervisor's checks of a reading (``SafetySupervisor.check``, in its order) per robot."""
        sup, cfg = self.supervisor, self.supervisor.config
        q_finite = np.isfinite(state.q).all(axis=1)
        self._fault(~(q_finite & np.isfinite(state.dq).all(axis=1)), lambda i: Fault("non_finite_reading"))
        quat_finite = np.isfinite(state.quat_wxyz).all(axis=1)
        self._fault(~quat_finite, lambda i: Fault("stale_imu"))
        tilt = np.where(quat_finite, tilt_angle(np.where(quat_finite[:, None], state.quat_wxyz, 1.0), sup.gravity_nominal), 0.0)
        self._fault(tilt > cfg.max_tilt, lambda i: Fault(
            "tilt", f"beyond {np.degrees(cfg.max_tilt):.0f} deg: {np.degrees(tilt[i]):.0f} deg"))
        if sup.mode == Mode.POLICY:  # a robot that faulted is damped: in DAMPING, not POLICY
            near = near_joint_limit(np.where(q_finite[:, None], state.q, 0.0), cfg) & (q_finite & ~self.latched)[:, None]

            def joint_limit(i: int) -> Fault:
                names = tuple(robot.JOINT_NAMES[j] for j in np.flatnonzero(near[i]))
                return Fault("joint_limit", ", ".join(names), names)

            self._fault(near.any(axis=1), joint_limit)

    def _observe_act(self, state: BatchReading, command: np.ndarray, gait_state) -> tuple[np.ndarray, np.ndarray]:
        """Every robot's action (n, 12) and joint targets (n, 12)."""
        finite = np.isfinite(state.q).all(axis=1)
        for i in np.flatnonzero(self.live & finite):
            self._feet[i] = self.kin.foot_positions_body(state.q[i])
        raw = raw_inputs(quat_wxyz=state.quat_wxyz, gyro=state.gyro, q=state.q, dq=state.dq,
                         q_target_prev=self.prev_target, foot_pos_body=self._feet, prev_action=self.prev_action,
                         command=command, cyclic=gait_state.cyclic, stand=gait_state.stand,
                         nominal_pose=self.manifest.default_pose, frame=self.frame)
        in_policy = self.supervisor.mode == Mode.POLICY
        if in_policy and not self._in_policy:
            self.bundle.reset()
        self._in_policy = in_policy
        action = self.bundle.act(self.obs.build(raw))
        return action, self.manifest.joint_targets(action)

    def tick(self, command: np.ndarray) -> BatchReading:
        """One tick for every robot at ``command`` (n, 3)."""
        sup, k, t, n = self.supervisor, self.tick_index, self.clock.now(), self.n
        state = self.robots.read()
        gait_state = self.gait.step(self.period, command) if sup.mode == Mode.POLICY else self.gait.state(np.zeros((n, 3)))
        action = targets = None
        if sup.mode in (Mode.STAND_UP, Mode.POLICY):
            action, targets = self._observe_act(state, command, gait_state)
        self._check(state)
        if sup.mode == Mode.STAND_UP and sup.enter_policy(k, t):
            self.obs.reset()
        m, cfg = self.manifest, sup.config
        kp, kd = np.tile(m.kp, (n, 1)), np.tile(m.kd, (n, 1))
        if sup.mode == Mode.POLICY:
            peak, policy = np.abs(action).max(axis=1), ~self.latched
            self._fault(policy & ~np.isfinite(peak), lambda i: Fault("non_finite_action"))
            self._fault(policy & np.isfinite(peak) & (peak > cfg.action_bound),
                        lambda i: Fault("action_range", f"|a| = {peak[i]:.1f}"))
            q, _, _ = shape_targets(targets, self._last_target, sup.lo, sup.hi, cfg.max_target_rate * self.period)
        elif sup.mode == Mode.STAND_UP:
            q = np.clip(stand_up_target(self._stand_from, m.default_pose, sup.stand_progress(t)), sup.lo, sup.hi)
        else:
            q = None
        self._last_target = q
        damped = self.latched if q is not None else np.ones(n, dtype=bool)
        if damped.any():  # ``JointCommand.damping``: kp = 0, kd = damping_kd at the measured pose
            q = np.array(q if q is not None else m.default_pose * np.ones((n, 1)))
            finite = np.isfinite(state.q).all(axis=1, keepdims=True)
            q[damped] = np.where(finite, state.q, m.default_pose)[damped]
            kp[damped], kd[damped] = 0.0, cfg.damping_kd
        in_policy = sup.mode == Mode.POLICY
        self.prev_action = action if in_policy else np.zeros((n, 12))
        self.prev_target = q if in_policy else np.tile(m.default_pose, (n, 1))
        zeros = np.zeros((n, 12))
        self.robots.write(q, zeros, kp, kd, zeros, live=np.flatnonzero(self.live))
        self.clock.advance(self.robots.steps * self.robots.physics.dt)
        self.tick_index += 1
        return state

    def run(self, duration: float, commands: Callable[[float], np.ndarray],
            hook: Callable[[float], np.ndarray | None] = lambda elapsed: None) -> None:
        """Stand up and run the policy until ``duration`` [s] or until no robot is live.
        ``commands(elapsed)``: (n, 3), clamped to the trained ranges; ``hook(elapsed)`` at each
        tick's start returns the robots whose run ends there (bool (n,)), or None."""
        sup, clock = self.supervisor, self.clock
        t0 = self.t0 = clock.now()
        sup.enable(0, t0)
        k = 0
        while True:
            clock.sleep_until(t0 + k * self.period)
            elapsed = clock.now() - t0
            ended = hook(elapsed)
            if ended is not None:
                self.live &= ~ended
            if elapsed >= duration or not self.live.any():
                break
            command = commands(elapsed)
            if self.command_limits is not None:
                command = np.clip(command, *self.command_limits)
            state = self.tick(command)
            if k == 0:
                self._stand_from = state.q.copy()
                sup.stand_up(self.tick_index, clock.now(), state.q[0])
            k += 1
