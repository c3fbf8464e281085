"""The control loop: read → estimate → observe → policy → supervise → write, once per period.

The same ``Controller`` runs on the robot (``WallClock``, ``hw.CanRobot``) and in lockstep
simulation (``SimClock``, ``sim2sim.LockstepRobot``): the clock and the ``RobotInterface`` are
injected. Deadlines are absolute (tick k at t0 + k·period), so compute never accumulates into
drift; after a stall longer than half a period the deadlines already missed are skipped (counted
in ``RunResult.skipped``), not run back to back. The garbage collector is kept out of the tick
(frozen at start, collected in slack).
"""

from __future__ import annotations

import gc
import queue
import sys
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from hound_deploy.errors import HoundInputError
from hound_deploy.bundle import Bundle
from hound_deploy.clock import Clock
from hound_deploy.commands import CommandSchedule
from hound_deploy.gait import GaitClock
from hound_deploy.faults import Fault
from hound_deploy.interface import RobotInterface, RobotState
from hound_deploy.kinematics import Kinematics
from hound_deploy.observation import ObservationBuilder, raw_inputs
from hound_deploy.rotations import nominal_frame
from hound_deploy.supervisor import Mode, SafetySupervisor, SupervisorConfig
from hound_deploy.telemetry import TelemetryRing

SWITCH_INTERVAL_S = 0.0005
"""While the loop runs, another Python thread (log writer, dashboard bridge, simulated robot)
hands the interpreter lock back within 0.5 ms of the loop asking for it (CPython's default: 5 ms)."""

IDLE_LEAD_S = 0.0015
"""Besides right after each tick, ``RobotInterface.idle`` runs once more this long before the next
deadline (when the slack allows), so that frames that arrived in the meantime (motor replies,
IMU samples) are handled outside the tick and the tick reads only the newest; then
``Bundle.warm`` brings the policy back into the CPU's caches if ``WARM_MARGIN_S`` is left."""

WARM_MARGIN_S = 0.0008
"""``Bundle.warm`` (0.1–0.8 ms once per period on the CI VM) runs only this long or longer before
the deadline: the tick itself must start on time."""

STAGES = ("read", "estimate", "policy", "supervise", "write", "compute", "tick")
"""Per-tick timings: the five stages; compute = read..supervise (CPU work); tick = all (with bus I/O)."""


class _Series:
    """Growable (n, k) float array (amortised doubling; no per-tick allocation on average)."""

    def __init__(self, width: int, capacity: int = 4096) -> None:
        self.a = np.empty((capacity, width))
        self.n = 0

    def append(self, row) -> None:
        if self.n == len(self.a):
            self.a = np.concatenate([self.a, np.empty_like(self.a)])
        self.a[self.n] = row
        self.n += 1

    @property
    def values(self) -> np.ndarray:
        return self.a[: self.n]


@dataclass
class RunResult:
    ticks: int
    overruns: int
    final_mode: str
    stage_times: np.ndarray  # (ticks, 6) s, STAGES order
    period_error: np.ndarray  # (ticks,) s, tick start minus its deadline
    transitions: list = field(default_factory=list)
    faults: list = field(default_factory=list)
    stopped_by: str = "duration"
    skipped: int = 0  # deadlines skipped after stalls (no tick ran for them)


class Controller:
    """One robot, one policy bundle, one clock; ``run`` drives the loop."""

    def __init__(self, robot_if: RobotInterface, bundle: Bundle, clock: Clock, *, estimator=None,
                 supervisor_config: SupervisorConfig | None = None, telemetry: TelemetryRing | None = None,
                 truth: Callable[[], dict] | None = None, auto_policy: bool = True,
                 idle_lead: float | None = IDLE_LEAD_S) -> None:
        """``idle_lead`` [s]: the extra ``robot.idle()`` before each deadline (None: none)."""
        torch = sys.modules.get("torch")  # a TorchScript policy loaded it; an ONNX one runs without it
        if torch is not None:
            torch.set_num_threads(1)
        self.robot = robot_if
        self.bundle = bundle
        self.manifest = m = bundle.manifest
        self.clock = clock
        self.period = m.control_period
        self.estimator = estimator
        self.telemetry = telemetry or TelemetryRing()
        self.truth = truth
        self.auto_policy = auto_policy
        self.idle_lead = idle_lead
        self.supervisor = SafetySupervisor(kp=m.kp.copy(), kd=m.kd.copy(), default_pose=m.default_pose.copy(),
                                           config=supervisor_config or SupervisorConfig(),
                                           locomotion=m.training.mode if m.training is not None else "quadruped")
        self.obs = ObservationBuilder(m.observation_terms, num_envs=1)
        self.gait = GaitClock(m.gait, num_envs=1)
        self.frame = nominal_frame(m.nominal_orientation)
        """The frame the policy observes in (its mode's, ``rotations.nominal_frame``): as in training.
        Telemetry's velocities are in it too, the frame of the command."""
        self.kin = Kinematics()
        self.tick_index = 0
        self.prev_action = np.zeros((1, 12))
        self.prev_target = m.default_pose.copy()
        self._in_policy = False  # the policy was last run in POLICY (it is reset as POLICY begins)
        self.estop_reason: str | None = None
        self.command_override: np.ndarray | None = None
        limits = m.training.command_limits() if m.training is not None else None
        self.command_limits = None if limits is None else (np.array(limits[0]), np.array(limits[1]))
        """(low (3,), high (3,)): the trained command ranges every command is clamped to (None: any)."""
        self.commands_clamped = 0
        """Ticks whose command lay outside the trained ranges (``first_clamp``: the first of them)."""
        self.first_clamp: dict | None = None
        self._requests: queue.SimpleQueue = queue.SimpleQueue()
        self.t0 = 0.0  # clock time of tick 0 (set by run)
        self._times = _Series(len(STAGES))
        for _ in range(20):  # warm up TorchScript's profiling executor and Pinocchio outside the loop
            bundle.act(np.zeros((1, m.observation_size), dtype=np.float32))
        self.kin.foot_positions_body(m.default_pose)
        self._perr = _Series(1)
        self.overruns = 0
        self.skipped = 0
        self._t_prev: float | None = None  # clock time of the last tick
        self._overrun = False
        self.truth_stats: dict[str, float] = {}
        """In simulation: min/max of the true roll-joint heights [m] while in POLICY."""

    # --- external requests (thread-safe: queued, applied by the loop at its next tick) ----------
    def request_stop(self, reason: str) -> None:
        """E-stop: DAMPING (latched) at the next tick (signal handler, dashboard, keyboard)."""
        self.estop_reason = reason

    def request(self, action: str, source: str = "dashboard") -> None:
        """Operator request, applied through the supervisor at the next tick and recorded as a
        transition: 'damping', 'stand' (clear a latched fault, stand up again) or 'walk'
        (enter POLICY once stand-up is done)."""
        if action not in ("damping", "stand", "walk"):
            raise HoundInputError(f"unknown request {action!r}: use damping, stand or walk")
        self._requests.put((action, source))

    def set_command(self, command: np.ndarray | None) -> None:
        """Override the command schedule with (v_x, v_y, ω_z), or None to follow it again."""
        self.command_override = None if command is None else np.asarray(command, float).reshape(3).copy()

    def _apply_requests(self, state: RobotState) -> None:
        sup, k, t = self.supervisor, self.tick_index, self.clock.now()
        while not self._requests.empty():
            action, source = self._requests.get()
            if action == "damping":
                sup.damp(k, t, f"{source}: damping requested")
            elif action == "stand" and np.all(np.isfinite(state.q)):
                self.estop_reason = None  # an explicit stand request is the operator's reset
                if sup.latched:
                    sup.clear()
                if sup.stand_up(k, t, state.q) and self.estimator is not None:
                    # damped since a fault or a request, the robot may have fallen or been moved:
                    # the estimate starts again from this reading, not from where it drifted to
                    self.estimator.reset(state)
            elif action == "walk":
                sup.enter_policy(k, t)

    def _within_trained(self, command: np.ndarray) -> np.ndarray:
        """``command`` clamped to the trained ranges; counted, the first one recorded."""
        if self.command_limits is None:
            return command
        clamped = np.clip(command, *self.command_limits)
        if (clamped != command).any():
            self.commands_clamped += 1
            if self.first_clamp is None:
                self.first_clamp = {"tick": self.tick_index, "requested": np.asarray(command).tolist(),
                                    "applied": clamped.tolist()}
        return clamped

    # --- one tick ------------------------------------------------------------------------------
    def tick(self, command: np.ndarray, t_deadline: float) -> RobotState:
        pc = time.perf_counter
        k, t = self.tick_index, self.clock.now()
        period_error = t - t_deadline
        overrun = self._overrun  # the previous tick ended past its successor's deadline
        sup = self.supervisor
        c0 = pc()
        state = self.robot.read()
        c1 = pc()
        est = None
        gait_state = self.gait.step(self.period, command[None]) if sup.mode == Mode.POLICY else \
            self.gait.state(np.zeros((1, 3)))
        if self.estimator is not None:  # the period; after a stall, the time since the last tick
            elapsed = self.period if self._t_prev is None else t - self._t_prev
            est = self.estimator.update(state, elapsed if elapsed > 1.5 * self.period else self.period, gait_state)
        self._t_prev = t
        c2 = pc()
        action = targets = None
        finite = np.isfinite(state.q).all() and np.isfinite(state.dq).all() and np.isfinite(state.quat_wxyz).all()
        if finite and sup.mode in (Mode.STAND_UP, Mode.POLICY):  # damping never waits for the policy
            feet = self.kin.foot_positions_body(state.q)
            raw = raw_inputs(quat_wxyz=state.quat_wxyz[None], gyro=state.gyro[None], q=state.q[None],
                             dq=state.dq[None], q_target_prev=self.prev_target[None], foot_pos_body=feet[None],
                             prev_action=self.prev_action, command=command[None], cyclic=gait_state.cyclic,
                             stand=gait_state.stand, nominal_pose=self.manifest.default_pose, frame=self.frame)
            in_policy = sup.mode == Mode.POLICY
            if in_policy and not self._in_policy:
                self.bundle.reset()  # a policy that keeps state starts over with POLICY
            self._in_policy = in_policy
            action = self.bundle.act(self.obs.build(raw))
            targets = self.manifest.joint_targets(action)[0]
        c3 = pc()
        if not self._requests.empty():
            self._apply_requests(state)
        if self.estop_reason is not None:
            sup.fault(k, t, Fault("estop", self.estop_reason))
        sup.check(k, t, state, overrun, est)
        if sup.mode == Mode.STAND_UP and self.auto_policy:
            if sup.enter_policy(k, t):
                self.obs.reset()
        cmd = sup.command(k, t, state, action[0] if (action is not None and sup.mode == Mode.POLICY) else None,
                          targets, self.period)
        in_policy = sup.mode == Mode.POLICY
        self.prev_action = action if (in_policy and action is not None) else np.zeros((1, 12))
        self.prev_target = cmd.q if in_policy else self.manifest.default_pose.copy()
        c4 = pc()
        self.robot.write(cmd)
        c5 = pc()
        self._overrun = self.clock.now() > t_deadline + self.period + 1e-9  # (lockstep ends exactly on it)
        self.overruns += self._overrun
        times = (c1 - c0, c2 - c1, c3 - c2, c4 - c3, c5 - c4, c4 - c0, c5 - c0)
        self._times.append(times)
        self._perr.append(period_error)
        self._record(k, t, state, est, gait_state, command, cmd.q, times, period_error, overrun)
        self.tick_index += 1
        return state

    def _in_frame(self, v_body: np.ndarray) -> np.ndarray:
        """A body-frame vector (3,) in the policy's frame (the command's: +x forward in every mode)."""
        return v_body if self.frame is None else self.frame @ v_body

    def _record(self, k, t, state, est, gait_state, command, q_target, times, period_error, overrun) -> None:
        row = {"t": t, "tick": k, "state": int(self.supervisor.mode), "period_error": period_error,
               "overrun": float(overrun), "t_read": times[0], "t_estimate": times[1], "t_policy": times[2],
               "t_supervise": times[3], "t_write": times[4], "t_compute": times[5], "t_tick": times[6],
               "q": state.q, "dq": state.dq, "tau": state.tau, "q_target": q_target, "quat": state.quat_wxyz,
               "gyro": state.gyro, "command": command, "phase": gait_state.phase[0], "gait_g": gait_state.g[0],
               "stand": float(gait_state.stand[0]), "motor_fresh": state.motor_fresh}
        if est is not None:
            row.update(vel_est=self._in_frame(est.velocity_body), height_est=est.height, est_valid=float(est.valid),
                       contact_prob=est.contact_probability, contact_est=est.contact)
        if self.truth is not None:
            tr = self.truth()
            row.update(vel_true=self._in_frame(tr["velocity_body"]), height_true=tr["height"], contact_true=tr["contact"])
            if self.supervisor.mode == Mode.POLICY and "roll_heights" in tr:
                h = tr["roll_heights"]
                st = self.truth_stats
                st["roll_height_min_m"] = min(st.get("roll_height_min_m", np.inf), float(h.min()))
                st["roll_height_max_m"] = max(st.get("roll_height_max_m", -np.inf), float(h.max()))
        self.telemetry.write(row)

    def _warm_up(self, state: RobotState, passes: int = 3) -> None:
        """Run the estimator on a real reading before tick 0, then reset it: its first update
        (LAPACK, Pinocchio and filterpy set-up) costs ~10 ms, more than a period."""
        if self.estimator is None:
            return
        gait_state = self.gait.state(np.zeros((1, 3)))
        for _ in range(passes):
            self.estimator.update(state, self.period, gait_state)
        self.estimator.reset()

    # --- the loop ------------------------------------------------------------------------------
    def run(self, duration: float, commands: CommandSchedule | None = None,
            should_stop: Callable[[], str | None] = lambda: None, damp_time: float = 0.5) -> RunResult:
        """Start the robot, stand up, run the policy until ``duration`` [s] or a stop request,
        then damp for ``damp_time`` and switch the motors off. Returns the run's record."""
        commands = commands or CommandSchedule.constant((0.0, 0.0, 0.0))
        sup = self.supervisor
        self.robot.start()
        self._warm_up(self.robot.read())
        realtime = self.clock.realtime
        if realtime:  # no collection inside a tick: one now, then young generations in the slack
            gc.collect()
            gc.freeze()
            gc.disable()
        switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S if realtime else switch_interval)
        t0 = self.t0 = self.clock.now()  # after the collection above: tick 0 is on time
        sup.enable(0, t0)
        stopped_by = "duration"
        try:
            first = True
            k = 0
            while True:
                deadline = t0 + k * self.period
                if k and self.idle_lead is not None and deadline - self.clock.now() > self.idle_lead:
                    self.clock.sleep_until(deadline - self.idle_lead)
                    self.robot.idle()
                    # only where the next tick runs the policy: damping never waits for it
                    if sup.mode in (Mode.STAND_UP, Mode.POLICY) and deadline - self.clock.now() > WARM_MARGIN_S:
                        self.bundle.warm()
                self.clock.sleep_until(deadline)
                elapsed = self.clock.now() - t0
                reason = should_stop()
                if reason is not None or elapsed >= duration:
                    if reason is not None:
                        stopped_by = reason
                    break
                cmd = self._within_trained(self.command_override if self.command_override is not None
                                           else commands.at(elapsed))
                state = self.tick(cmd, deadline)
                if first and np.all(np.isfinite(state.q)):
                    first = not sup.stand_up(self.tick_index, self.clock.now(), state.q)
                k += 1
                late = self.clock.now() - (t0 + k * self.period)
                if late > 0.5 * self.period:  # a stall: resume at the next deadline still ahead
                    skip = int(late // self.period) + 1
                    k += skip
                    self.skipped += skip
                if t0 + k * self.period - self.clock.now() > 0.002:  # in the slack, never inside a tick
                    self.robot.idle()
                    gc.collect(0)
            sup.damp(self.tick_index, self.clock.now(), f"stop: {stopped_by}")
            zero = np.zeros(3)
            for j in range(int(round(damp_time / self.period))):
                deadline = self.clock.now() + self.period
                self.tick(zero, self.clock.now())
                self.clock.sleep_until(deadline)
        finally:
            sys.setswitchinterval(switch_interval)
            if realtime:
                gc.enable()
                gc.unfreeze()
            self.robot.stop()
            sup.disable(self.tick_index, self.clock.now(), "motors off")
        return RunResult(self.tick_index, self.overruns, sup.mode.name, self._times.values.copy(),
                         self._perr.values[:, 0].copy(), [x.to_dict() for x in sup.transitions], list(sup.faults),
                         stopped_by, self.skipped)


def timing_summary(result: RunResult) -> dict:
    """Per-stage p50/p99/max [ms] and period error p50/p99/max [ms]."""
    out = {}
    for i, name in enumerate(STAGES):
        x = result.stage_times[:, i] * 1e3
        out[name] = {q: float(np.percentile(x, p)) for q, p in (("p50", 50), ("p99", 99), ("max", 100))} if len(x) else {}
    pe = np.abs(result.period_error) * 1e3
    out["period_error"] = {q: float(np.percentile(pe, p)) for q, p in (("p50", 50), ("p99", 99), ("max", 100))} \
        if len(pe) else {}
    return out
