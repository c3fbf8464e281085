"""``hound-deploy``: run a policy bundle on HOUND over CAN (or on the simulated HOUND) at 100 Hz.

    hound-deploy --hw sim                                  # simulated robot, stand bundle
    hound-deploy --hw can0 --policy gallop.pt              # the robot (one bus; or can0,can1,can2,can3)

Exit status: 0 clean run; 2 bad input (nothing was started on the bus); 3 the run ended on a
fault (the report and log say which); 4 a start-up failure (the report says what answered).
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
from pathlib import Path

from hound_deploy import timebase
from hound_deploy.child import START_TIMEOUT_S
from hound_deploy.errors import HoundError, HoundInitError, HoundInputError
from hound_deploy.policy_runtime import RUNTIMES
from hound_deploy.supervisor import STAND_UP_S

DEFAULT_POLICY = Path(__file__).resolve().parents[1] / "policies" / "stand.pt"


def deploy_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="hound-deploy", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Run a policy bundle on HOUND at its control rate: CAN motor drivers + IMU, state estimator, "
                    "safety supervisor (DISABLED → DAMPING → STAND_UP → POLICY → DAMPING).",
        epilog="Exit status: 0 clean, 2 bad input (nothing started), 3 ended on a fault, 4 start-up failure (a "
               "helper process, the motors or the IMU did not answer in time: every bus closed, the report says "
               "what was sent and who answered).")
    p.add_argument("--hw", required=True, metavar="sim|CHANNEL[,CHANNEL...]",
                   help="'sim': the simulated HOUND in a process of its own, on a CAN link (a socket pair); "
                        "otherwise CAN channel(s), "
                        "one for all motors (e.g. vcan0) or one per bus of the config (can0,can1,can2,can3)")
    p.add_argument("--interface", default=None,
                   help="python-can interface for the channels (default socketcan; 'sim' has its own link)")
    p.add_argument("--config", help="hardware TOML (default: the shipped hw/config/hound.toml)")
    p.add_argument("--policy", default=None,
                   help="policy bundle: TorchScript .pt or exported .onnx (default: policies/stand.pt)")
    p.add_argument("--policy-runtime", default="auto", choices=("auto", *RUNTIMES),
                   help="how the policy is evaluated: 'auto' (default) measures each runtime that reproduces the "
                        "TorchScript outputs (to 1e-5) on this host at start and takes the fastest; the start line "
                        "and report name it")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--command", default="0,0,0", metavar="VX,VY,WZ",
                   help="constant velocity command [m/s, m/s, rad/s] (default %(default)s)")
    g.add_argument("--command-file", metavar="CSV",
                   help="timed schedule: CSV with header t,vx,vy,wz; t [s] counts from the loop's start, stand-up "
                        "included (the policy takes control after --stand-up-time, 2 s by default)")
    p.add_argument("--duration", type=float, default=None, help="stop cleanly after S seconds (default: until Ctrl-C)")
    p.add_argument("--report", metavar="PATH", help="write a JSON summary (ticks, timing, faults, transitions)")
    p.add_argument("--log", metavar="PATH.mcap", help="telemetry as MCAP; raw CAN as PATH.can.log (candump format)")
    p.add_argument("--sim-fault", action="append", default=[], metavar="SPEC@T",
                   help="with --hw sim: inject a fault at T s, e.g. silent=RH_knee@5, drop=0.5@3, error=LF_hip:3@4, "
                        "imu-stale@6, bus-off@2, tilt=70@5 (repeatable)")
    p.add_argument("--excite", metavar="SPEC",
                   help="instead of a policy, drive joints through an identification signal around the default "
                        "pose (the supervisor's limits active), e.g. chirp,joints=knee,amp=0.3,band=0.3-3,duration=20 "
                        "or multisine,joints=LF_hip+LF_knee,...; with --log, the input of hound-eval sysid "
                        "(README 'Identify your robot'). Default --duration: stand-up + signal + 1 s")
    p.add_argument("--hung-up", action="store_true",
                   help="the robot hangs on a stand, feet off the ground: no height or state-estimate checks "
                        "(the estimate is still logged); implied by --sim-fixed-base")
    p.add_argument("--sim-params", metavar="TOML",
                   help="with --hw sim: actuator figures the simulated robot plays instead of the robot file's "
                        "(armature, damping, friction, reply latency: README 'Identify your robot')")
    p.add_argument("--sim-fixed-base", action="store_true",
                   help="with --hw sim: the trunk held 1 m above the ground, as a robot hung up on a stand")
    p.add_argument("--stand-up-time", type=float, default=None,
                   help="seconds to interpolate to the default pose (default: the policy's mode's, "
                        + ", ".join(f"{m} {t:g} s" for m, t in STAND_UP_S.items())
                        + ": a biped policy starts upright in its posture)")
    p.add_argument("--start-timeout", type=float, default=None, metavar="S",
                   help="the longest wait [wall s] for each part of the start-up: a helper process's ready message "
                        "(the estimator's, the simulated robot's, the dashboard's) and the motors' answers to "
                        "enter-motor-mode, asked again with doubling waits "
                        f"(default {START_TIMEOUT_S:g} s / the realtime factor)")
    p.add_argument("--realtime-factor", default=None, metavar="F",
                   help="robot seconds per wall second, in (0, 1]: below 1 the loop runs in slow motion (every "
                        "period, deadline and timeout stretched by 1/F) against a simulated robot run at the same "
                        "factor, for a machine too slow for 10 ms deadlines; a real adapter always runs at 1 "
                        "(default: $HOUND_REALTIME_FACTOR, else 1; README: 'On a slow machine')")
    p.add_argument("--rt", action=argparse.BooleanOptionalAction, default=None,
                   help="SCHED_FIFO 80 + mlockall for the loop (and its log and dashboard threads; the simulated "
                        "robot's threads just below it). Default: on where permitted (root or an rtprio limit), "
                        "else the default scheduler, as the start line and report say; --rt warns when refused")
    p.add_argument("--cpu", default="auto", metavar="N|auto|off",
                   help="a CPU of the loop's own: the loop is pinned to CPU N and the process's other threads "
                        "(log, dashboard bridge, simulated robot) to the rest, as on a control core; "
                        "'auto' (default): the last CPU when there are two or more and the loop runs SCHED_FIFO; "
                        "'off': no pinning")
    p.add_argument("--cpu-latency", default="0", metavar="US|off",
                   help="hold the CPU wake-up latency limit (/dev/cpu_dma_latency) at US µs while running, warning "
                        "when not permitted: idle CPUs then poll instead of sleeping and the loop wakes on time "
                        "(default %(default)s; 'off' leaves the system's idle states alone)")
    p.add_argument("--estimator-process", action=argparse.BooleanOptionalAction, default=True,
                   help="run the state estimator in a process of its own on another CPU (default): the tick only "
                        "hands each reading over, and the estimate the supervisor and telemetry see is one reading "
                        "(10 ms) behind; --no-estimator-process runs it inside the tick, before the policy")
    p.add_argument("--accept-mismatch", action="store_true",
                   help="run a bundle whose training assumed another transmission (coupling, signs) than the "
                        "config's: a logged warning instead of an error")
    p.add_argument("--no-dashboard", action="store_true", help="do not start the browser dashboard")
    p.add_argument("--dashboard-port", type=int, default=8080, help="dashboard port (default %(default)s)")
    p.add_argument("--dashboard-host", default="127.0.0.1", help="dashboard bind address (default %(default)s)")
    p.add_argument("--dashboard-rate", type=float, default=30.0, metavar="HZ",
                   help="dashboard redraws per second, at most 30 (default %(default)s); lower it when a browser "
                        "on the robot's own computer costs the loop time")
    p.add_argument("--allow-control", action="store_true",
                   help="dashboard control panel: velocity command, stand / walk / damping (e-stop is always there)")
    return p


EXIT_OK, EXIT_INPUT, EXIT_FAULT, EXIT_STARTUP = 0, 2, 3, 4
OVERRUN_SHARE_SLOW = 0.05
"""A run with more of its ticks overrunning than this was on a machine too slow for the loop."""


def slow_machine_hint(result, period: float, simulated: bool, startup: dict | None = None) -> str | None:
    """One line, what to change, when the loop could not keep its deadlines (None when it did):
    its ticks overran, or it faulted on timing (``faults.TIMING_KINDS``) after the drivers had
    answered enter-motor-mode later than the reply deadline (``startup``: ``MotorBus.startup``,
    the start-up's round trip), or a simulated robot fell silent as a whole (``_machine_stall``).
    Against a simulated robot it names the realtime factor at which both fit
    (``timebase.HEADROOM`` of the stretched period and of the reply deadline; half the present
    one where no figure says more); on a robot, what is too slow."""
    import numpy as np

    from hound_deploy.controller import STAGES
    from hound_deploy.faults import TIMING_KINDS

    if result.ticks == 0:
        return None
    said, fits = [], []
    if result.overruns > OVERRUN_SHARE_SLOW * result.ticks:
        p99 = float(np.percentile(result.stage_times[:, STAGES.index("compute")], 99))
        said.append(f"{result.overruns} of {result.ticks} ticks overran (compute p99 {1e3 * p99:.1f} ms against a "
                    f"{1e3 * period / timebase.factor():.1f} ms period)")
        fits.append(timebase.factor_for(p99, period))
    replies = (startup or {}).get("reply_ms") or {}
    deadline = (startup or {}).get("reply_deadline_ms", math.inf)
    slowest = max(replies.values(), default=0.0)
    timing = sorted({f["kind"] for f in result.faults} & TIMING_KINDS)
    if timing and slowest > deadline:
        said.append(f"the run faulted on {', '.join(timing)} after the drivers had answered enter-motor-mode in up "
                    f"to {slowest:.1f} ms against the config's {deadline:.1f} ms reply deadline")
        fits.append(timebase.factor_for(slowest / 1e3 / timebase.factor(), deadline / 1e3))
    elif simulated and not said and (stalled := _machine_stall(result.faults)):
        said.append(f"the run faulted on {stalled} (the whole simulated robot fell silent: a stall of this machine)")
        fits.append(timebase.factor())  # no figure to fit: slower than now (below)
    if not said:
        return None
    said = "; ".join(said)
    if not simulated:
        return (f"{said}: this computer or bus cannot keep the loop's deadlines (a late bus: raise reply_timeout "
                "and miss_budget in a copy of the config, --config; README: 'On a slow machine')")
    f = min(fits)
    f = f if f < timebase.factor() else max(0.01, math.floor(50 * timebase.factor()) / 100)
    return (f"{said}: this machine is too slow for the simulated robot in real time; run both in slow motion, "
            f"e.g. HOUND_REALTIME_FACTOR={f:g} for hound-sim-robot and hound-deploy (README: 'On a slow machine')")


def _machine_stall(faults: list[dict]) -> str | None:
    """A timing fault that a stall of the machine running a simulated robot causes, not one of its
    motors or the bus (those name one motor or a few): missing replies of at least half the
    motors at once, a stale IMU, an overrun streak. The fault's reason, or None."""
    from hound_deploy.robot import JOINT_NAMES

    for f in faults:
        kind = f.get("kind")
        if (kind == "missing_replies" and 2 * len(f.get("motors", ())) >= len(JOINT_NAMES)) \
                or kind in ("stale_imu", "overrun_streak"):
            return f.get("reason", kind)
    return None


def _fail(msg: str, code: int = EXIT_INPUT) -> int:
    print(f"hound-deploy: {msg}", file=sys.stderr)
    return code


def deploy_main(argv: list[str] | None = None) -> int:
    try:
        return _deploy(argv)
    except KeyboardInterrupt:  # Ctrl-C before the loop's own handler: whatever started was stopped
        print("hound-deploy: interrupted during start-up (everything started has been stopped)", file=sys.stderr)
        return EXIT_STARTUP


def _deploy(argv: list[str] | None) -> int:
    args = deploy_parser().parse_args(argv)
    from hound_deploy import bundle as bundle_mod
    from hound_deploy.commands import CommandError, CommandSchedule, parse_command

    # --- validate everything before touching a bus --------------------------------------------
    try:  # the time line first: every clock, timeout and helper process reads it
        timebase.set_factor(timebase.requested(args.realtime_factor))
    except HoundInputError as e:
        return _fail(str(e))
    if args.start_timeout is None:
        args.start_timeout = START_TIMEOUT_S / timebase.factor()
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        return _fail(f"--duration must be a positive number of seconds, got {args.duration}")
    if args.stand_up_time is not None and not (math.isfinite(args.stand_up_time) and args.stand_up_time > 0):
        return _fail(f"--stand-up-time must be a positive number of seconds, got {args.stand_up_time}")
    if not (math.isfinite(args.start_timeout) and args.start_timeout > 0):
        return _fail(f"--start-timeout must be a positive number of seconds, got {args.start_timeout}")
    if not (math.isfinite(args.dashboard_rate) and args.dashboard_rate > 0):
        return _fail(f"--dashboard-rate must be a positive number of redraws per second, got {args.dashboard_rate}")
    if args.cpu_latency == "off":
        args.cpu_latency = None
    elif not args.cpu_latency.isdigit():
        return _fail(f"--cpu-latency must be microseconds >= 0 or 'off', got {args.cpu_latency!r}")
    else:
        args.cpu_latency = int(args.cpu_latency)
    from hound_deploy.realtime import parse_cpu

    try:
        args.cpu = parse_cpu(args.cpu)
    except ValueError as e:
        return _fail(str(e))
    try:
        schedule = CommandSchedule.from_file(args.command_file) if args.command_file \
            else CommandSchedule.constant(parse_command(args.command))
    except CommandError as e:
        return _fail(str(e))
    try:
        policy = _policy(args)
        _check_outputs(args)
    except HoundError as e:
        return _fail(str(e))
    mode = policy.manifest.training.mode if policy.manifest.training is not None else "quadruped"
    if args.stand_up_time is None:
        args.stand_up_time = STAND_UP_S[mode]
    from hound_deploy.backends import RobotOptions, robot_backend

    sim_faults = []
    for text in args.sim_fault:
        spec, _, at = text.rpartition("@") if "@" in text else (text, "", "0")
        try:
            t_fault = float(at)
        except ValueError:
            t_fault = math.nan
        if not (math.isfinite(t_fault) and t_fault >= 0):
            return _fail(f"--sim-fault {text!r}: the time after @ must be seconds >= 0")
        sim_faults.append((t_fault, spec))
    try:
        backend = robot_backend(args.hw)
        backend.prepare(RobotOptions(None if args.hw == "sim" else tuple(args.hw.split(",")), args.interface,
                                     args.config, tuple(sorted(sim_faults)), args.start_timeout,
                                     args.sim_params, args.sim_fixed_base, mode))
        if backend.config.reply_timeout >= policy.manifest.control_period:
            raise HoundInputError(f"the config's reply_timeout {backend.config.reply_timeout:g} s is not shorter than "
                                  f"the policy's {policy.manifest.control_period:g} s control period")
        contract = _check_contract(args, policy, schedule, backend.config)
        if not args.no_dashboard:
            _check_port(args.dashboard_host, args.dashboard_port)
    except HoundError as e:
        return _fail(str(e))
    return _run(args, policy, schedule, backend, tuple(sorted(sim_faults)), contract)


def _policy(args):
    """The bundle to run: ``--policy``'s, or the ``--excite`` spec's (then the default duration
    covers the stand-up and the signal)."""
    from hound_deploy import bundle

    if not args.excite:
        return bundle.load(args.policy or DEFAULT_POLICY, runtime=args.policy_runtime)
    from hound_deploy.excitation import ExcitationBundle, ExcitationSpec

    if args.policy:
        raise HoundInputError("--excite plays its own signal instead of a policy: drop --policy")

    spec = ExcitationSpec.parse(args.excite)
    if args.duration is None:
        args.duration = (args.stand_up_time or STAND_UP_S["quadruped"]) + spec.duration + 1.0
    return ExcitationBundle(spec)


def _check_contract(args, policy, schedule, config) -> dict:
    """What training assumed against this robot and these commands: ValueError (exit 2) for a
    transmission mismatch unless ``--accept-mismatch``; notes and warnings said once, returned
    for the report."""
    from hound_deploy.training_contract import COMMAND_AXES
    from hw.contract import gains_beyond_range, mismatches

    m = policy.manifest
    out: dict = {"notes": list(m.notes), "warnings": [], "trained_command_ranges": None}
    for note in m.notes:
        print(f"hound-deploy: note: {policy.path.name}: {note}", file=sys.stderr)
    out["warnings"] += gains_beyond_range(m.kp, m.kd, config)
    if m.training is None:
        for w in out["warnings"]:
            print(f"hound-deploy: warning: {w}", file=sys.stderr)
        return out
    found = mismatches(m.training, config.transmission)
    if found and not args.accept_mismatch:
        raise HoundInputError(f"{policy.path.name}: {'; '.join(found)} (--accept-mismatch runs it anyway)")
    out["warnings"] += found
    limits = m.training.command_limits()
    out["trained_command_ranges"] = m.training.to_dict()["command_ranges"]
    if limits is not None:
        import numpy as np

        ranges = out["trained_command_ranges"]
        outside = ((schedule.values < np.array(limits[0])) | (schedule.values > np.array(limits[1]))).any(axis=0)
        named = [f"{a} to {ranges[a]}" for a, o in zip(COMMAND_AXES, outside) if o]
        if named:
            out["warnings"].append(f"commands outside the ranges the policy was trained on are clamped: "
                                   f"{', '.join(named)}")
    for w in out["warnings"]:
        print(f"hound-deploy: warning: {w}", file=sys.stderr)
    return out


def _run(args, policy, schedule, backend, sim_faults, contract: dict) -> int:
    from hound_deploy.clock import WallClock
    from hound_deploy.controller import Controller, timing_summary
    from hound_deploy.realtime import LOOP_PRIORITY, CpuLatencyHold, LoopCpu, configure, cpu_model, scheduler_name
    from hound_deploy.estimation import loop_estimator
    from hound_deploy.supervisor import SupervisorConfig
    from hound_deploy.telemetry import TelemetryRing

    # RT before any thread starts, so that the log writer and dashboard bridge threads inherit it
    # (they hold the GIL the loop needs); the simulated robot's process inherits it too (its threads
    # go just below it) and the dashboard process goes back to normal. The loop's CPU is reserved
    # last, once every thread and the simulated robot run.
    rt = args.rt is not False
    rt_warnings = configure(LOOP_PRIORITY if rt else None, rt)
    for w in rt_warnings if args.rt else []:
        print(f"hound-deploy: warning: {w}", file=sys.stderr)
    scheduler = scheduler_name()
    latency = CpuLatencyHold(args.cpu_latency) if args.cpu_latency is not None else None
    if latency is not None and latency.warning:
        print(f"hound-deploy: warning: {latency.warning}", file=sys.stderr)
    opened = estimator = robot_if = None
    config = backend.config
    loop_cpu = LoopCpu(None)
    ring = TelemetryRing()
    log = None

    def startup_failure(e: HoundError) -> int:
        """A part did not start: the report says what was sent and who answered; exit 4."""
        startup = getattr(robot_if, "startup_report", lambda: None)()
        if args.report:
            Path(args.report).parent.mkdir(parents=True, exist_ok=True)
            Path(args.report).write_text(json.dumps({
                "policy": str(policy.path), "hw": args.hw, "interface": config.interface, "startup_failure": str(e),
                "startup": startup, "bus": robot_if.health() if robot_if is not None else None,
                "scheduler": scheduler, "host_cpu": cpu_model()}, indent=2))
        if log is not None:
            log.close({"startup_failure": str(e), "startup": startup})
        return _fail(f"start-up failed: {e}", EXIT_STARTUP)

    try:
        if args.log:
            from hound_deploy.runlog import RunLog

            log = RunLog(args.log, ring)
        try:
            opened = backend.open(can_log=str(log.can_log_path) if log else None)
        except HoundInitError as e:  # the simulated robot's process did not start
            return startup_failure(e)
        except HoundError as e:  # a channel or interface that cannot be opened: nothing was started
            if log is not None:
                log.discard()
                log = None
            return _fail(str(e))
        robot_if = opened.robot
        try:  # launched now, its imports overlapping the loop's set-up and the dashboard's; ready() below
            estimator = loop_estimator(args.estimator_process, args.start_timeout)
        except HoundError as e:
            return startup_failure(e)
        controller = Controller(robot_if, policy, WallClock(), estimator=estimator,
                                supervisor_config=SupervisorConfig(stand_up_time=args.stand_up_time,
                                                                   hung_up=args.hung_up or args.sim_fixed_base),
                                telemetry=ring, truth=opened.truth)
        stop: dict[str, str] = {}
        injected: list[dict] = []
        pending = sorted(sim_faults)

        def on_signal(signum, _frame):
            stop.setdefault("reason", signal.Signals(signum).name)

        def between_ticks() -> str | None:
            """Called by the loop before each tick: due simulated faults, then stop requests."""
            elapsed = controller.clock.now() - controller.t0
            while pending and pending[0][0] <= elapsed:
                at, spec = pending.pop(0)
                opened.apply_fault(spec)
                injected.append({"spec": spec, "at_s": at, "tick": controller.tick_index})
            return stop.get("reason")

        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, on_signal)
        dashboard = None
        if not args.no_dashboard:
            try:
                dashboard = _start_dashboard(args, controller, ring, config)
            except HoundError as e:  # the dashboard's errors (its port was checked before anything started)
                return startup_failure(e)
        try:
            estimator.ready()
        except HoundError as e:
            return startup_failure(e)
        if log:
            log.follow("transition", controller.supervisor.transitions, lambda x: x.to_dict())
            log.follow("fault", controller.supervisor.faults)
            log.start()
        helpers = opened.processes + ((estimator.pid,) if getattr(estimator, "pid", None) else ())
        loop_cpu = LoopCpu(args.cpu, processes=helpers)
        if loop_cpu.warning:
            print(f"hound-deploy: warning: {loop_cpu.warning}", file=sys.stderr)
        print(f"hound-deploy: {policy.path.name} on {args.hw} ({config.interface}), "
              f"{1 / policy.manifest.control_period:.0f} Hz" + (f" for {args.duration} s" if args.duration else "")
              + f", {scheduler}" + (f", CPU {loop_cpu.cpu}" if loop_cpu.cpu is not None else "")
              + f", policy runtime {policy.selection.describe()}"
              + (f", slow motion at {timebase.factor():g}x real time" if timebase.factor() < 1 else ""), flush=True)
        try:
            result = controller.run(args.duration if args.duration else math.inf, schedule,
                                    should_stop=between_ticks)
        except HoundInitError as e:  # the motors or the IMU did not answer at start-up
            return startup_failure(e)
        except HoundError as e:  # a bus that failed while running
            if log:
                log.close({"error": str(e)})
                log = None
            return _fail(str(e))
        finally:
            if dashboard is not None:
                dashboard.stop()
        report = {
            "policy": str(policy.path), "hw": args.hw, "interface": config.interface,
            "excitation": policy.manifest.provenance.get("excitation"), "hung_up": controller.supervisor.config.hung_up,
            "control_period_s": policy.manifest.control_period, "realtime_factor": timebase.factor(),
            "ticks": result.ticks,
            "overruns": result.overruns, "skipped_ticks": result.skipped, "final_state": result.final_mode,
            "stopped_by": result.stopped_by,
            "faults": result.faults, "transitions": result.transitions, "injected_sim_faults": injected,
            "timing_ms": timing_summary(result),
            "supervisor": {"clamped_target_ticks": controller.supervisor.clamped_targets,
                           "rate_limited_ticks": controller.supervisor.rate_limited},
            "bus": robot_if.health(), "startup": getattr(robot_if, "startup_report", lambda: None)(),
            "cpu_latency_us": latency.limit_us if latency is not None and latency.held else None,
            "scheduler": scheduler, "realtime_refused": rt_warnings, "loop_cpu": loop_cpu.cpu,
            "estimator": estimator.name, "estimator_readings_dropped": getattr(estimator, "dropped", 0),
            "policy_runtime": policy.selection.to_dict(), "host_cpu": cpu_model(),
            "contract": contract | {"commands_clamped_ticks": controller.commands_clamped,
                                    "first_clamped_command": controller.first_clamp},
        }
        if controller.truth_stats:
            report["sim_truth_in_policy"] = controller.truth_stats
        if args.report:
            Path(args.report).parent.mkdir(parents=True, exist_ok=True)
            Path(args.report).write_text(json.dumps(report, indent=2))
        if log:
            log.close(report)
            log = None
        tm = report["timing_ms"]
        print(f"hound-deploy: {result.ticks} ticks, {result.overruns} overruns, {result.skipped} skipped, compute p99 "
              f"{tm['compute'].get('p99', float('nan')):.3f} ms, period error p99 "
              f"{tm['period_error'].get('p99', float('nan')):.3f} ms, final {result.final_mode}, "
              f"{len(result.faults)} faults" + "".join(f"\n  fault at tick {f['tick']}: {f['reason']}"
                                                        for f in result.faults), flush=True)
        hint = slow_machine_hint(result, policy.manifest.control_period, backend.simulated, report["startup"])
        if hint or (report["startup"] or {}).get("warning"):  # one line: the hint covers a slow start-up
            print(f"hound-deploy: {hint or 'warning: ' + report['startup']['warning']}", file=sys.stderr)
        return 3 if result.faults else 0
    finally:
        if log:
            log.close()
        if robot_if is not None:
            robot_if.stop()  # every bus closed, whatever happened (a second stop only closes)
        if opened is not None:
            opened.close()
        if estimator is not None:
            estimator.close()
        if latency is not None:
            latency.close()
        loop_cpu.release()


MCAP_MAGIC = b"\x89MCAP"


def _check_outputs(args) -> None:
    """HoundInputError before anything starts for an output path that would overwrite an input (the
    policy, the config, a command file) or a file of another kind, or that is a directory."""
    inputs = {Path(p).resolve() for p in (args.policy, args.config, args.command_file) if p}
    outputs = [("--report", args.report, lambda head: head.lstrip()[:1] in (b"{", b""))]
    if args.log:
        from hound_deploy.runlog import can_log_path

        outputs += [("--log", args.log, lambda head: head.startswith(MCAP_MAGIC) or not head),
                    ("--log (its CAN log)", str(can_log_path(args.log)), lambda head: head[:1] in (b"(", b""))]
    for flag, path, same_kind in outputs:
        if path is None:
            continue
        p = Path(path)
        if p.resolve() in inputs:
            raise HoundInputError(f"{flag} {path} is one of the run's inputs: choose another path")
        if p.is_dir():
            raise HoundInputError(f"{flag} {path} is a directory: give a file path")
        if p.exists():
            try:
                with open(p, "rb") as f:
                    head = f.read(16)
            except OSError as e:
                raise HoundInputError(f"{flag} {path}: cannot be written ({e.strerror})") from None
            if not same_kind(head):
                raise HoundInputError(f"{flag} {path} exists and is not an earlier output of this kind: "
                                      "not overwritten (remove it or choose another path)")
        elif not p.parent.is_dir() and flag == "--log":
            raise HoundInputError(f"{flag} {path}: no directory {p.parent}")


def _check_port(host: str, port: int) -> None:
    """HoundInputError unless the dashboard could listen on host:port (checked before anything starts)."""
    import socket

    try:
        with socket.create_server((host, port), reuse_port=False):
            pass
    except OSError as e:
        raise HoundInputError(f"the dashboard cannot listen on port {port} of {host} ({e.strerror or e}): "
                              "another --dashboard-port, or --no-dashboard") from None


def _start_dashboard(args, controller, ring, config):
    from hound_deploy.backends import dashboard_starter

    start_live_dashboard = dashboard_starter()
    if start_live_dashboard is None:
        print("hound-deploy: dashboard not available in this build; use --no-dashboard to silence this",
              file=sys.stderr)
        return None
    return start_live_dashboard(controller, ring, host=args.dashboard_host, port=args.dashboard_port,
                                allow_control=args.allow_control, rate_hz=args.dashboard_rate,
                                start_timeout=args.start_timeout)
