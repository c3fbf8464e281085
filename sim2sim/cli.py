"""``hound-eval`` (sim-to-sim evaluations) and ``hound-sim-robot`` (a simulated HOUND on a CAN bus)."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from hound_deploy.cli_util import not_built, run_not_built


def main(argv: list[str] | None = None) -> int:
    return run_not_built(not_built("hound-eval", "Sim-to-sim evaluations: treadmill, push, steps, scorecard", 6), argv)


def _timed_fault(text: str) -> tuple[float, str]:
    spec, _, at = text.partition("@")
    try:
        return (float(at) if at else 0.0), spec
    except ValueError:
        raise argparse.ArgumentTypeError(f"bad fault time in {text!r}: use SPEC@SECONDS") from None


def sim_robot_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="hound-sim-robot",
        description="A simulated HOUND (MuJoCo) behind twelve emulated motor drivers and an IMU, answering "
                    "on a CAN bus exactly like the robot. Stop with Ctrl-C.")
    p.add_argument("--can", required=True, metavar="CHANNEL[,CHANNEL...]",
                   help="CAN channel(s): one for all motors (e.g. vcan0) or one per bus of the config")
    p.add_argument("--interface", default="socketcan", help="python-can interface (default %(default)s)")
    p.add_argument("--config", help="hardware TOML (default: the shipped hw/config/hound.toml)")
    p.add_argument("--fixed-base", action="store_true", help="trunk welded 1 m above the ground (a test stand)")
    p.add_argument("--reply-bytes", type=int, choices=(6, 8), default=8,
                   help="reply length: 6 (classic) or 8 (with temperature and error code)")
    p.add_argument("--fault", action="append", default=[], type=_timed_fault, metavar="SPEC[@T]",
                   help="inject a fault at T seconds (default 0): drop=P, delay=S, corrupt=P, silent=JOINT, "
                        "error=JOINT:CODE, imu-stale, bus-off, tilt=DEG; repeatable")
    p.add_argument("--realtime-factor", type=float, default=1.0,
                   help="simulated seconds per wall second (below 1 on slow machines; default %(default)s)")
    p.add_argument("--control", action="store_true",
                   help="read commands on stdin, one per line: 'fault SPEC', 'status' (prints one JSON line), "
                        "'reply-bytes 6|8', 'quit'")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: run until "
                                                                  "interrupted)")
    return p


def _control_loop(sim, stop: threading.Event) -> None:
    """Line commands on stdin for test harnesses: answers are single lines on stdout."""
    import json

    for line in sys.stdin:
        cmd, _, arg = line.strip().partition(" ")
        if cmd == "fault":
            try:
                sim.apply_fault(arg)
                print("control: ok", flush=True)
            except ValueError as e:
                print(f"control: error: {e}", flush=True)
        elif cmd == "status":
            ph = sim.physics
            with ph.lock:
                status = {"enabled": ph.enabled.tolist(), "setpoint": ph.setpoint.tolist(),
                          "motor_tau": ph.motor_tau.tolist(), "q": ph.joint_positions().tolist(),
                          "sim_time": ph.sim_time, "commands_received": sim.commands_received}
            print("control: " + json.dumps(status), flush=True)
        elif cmd == "reply-bytes" and arg in ("6", "8"):
            sim.reply_bytes = int(arg)
            print("control: ok", flush=True)
        elif cmd == "quit":
            break
        elif cmd:
            print(f"control: error: unknown command {cmd!r} (fault SPEC, status, reply-bytes 6|8, quit)", flush=True)
    stop.set()


def sim_robot_main(argv: list[str] | None = None) -> int:
    args = sim_robot_parser().parse_args(argv)
    from hw.config import ConfigError, load_config
    from sim2sim.bus_robot import SimulatedHound, validate_fault

    try:
        config = load_config(args.config).with_channels(args.can.split(","), args.interface)
        for _, spec in args.fault:
            validate_fault(spec)  # every fault checked before anything starts
    except (ConfigError, ValueError) as e:
        print(f"hound-sim-robot: {e}", file=sys.stderr)
        return 2
    try:
        sim = SimulatedHound(config, fixed_base=args.fixed_base, reply_bytes=args.reply_bytes,
                             realtime_factor=args.realtime_factor)
    except ValueError as e:
        print(f"hound-sim-robot: {e}", file=sys.stderr)
        return 2
    except Exception as e:  # python-can raises many types for a missing channel or interface
        print(f"hound-sim-robot: cannot open {args.can!r} on {args.interface!r}: {e}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    pending = sorted(args.fault)
    if args.control:
        threading.Thread(target=_control_loop, args=(sim, stop), daemon=True, name="sim-control").start()
    with sim:
        print(f"hound-sim-robot: serving {len(sim.ids)} motors and the IMU on {args.can} ({args.interface})",
              flush=True)
        t0 = time.monotonic()
        while not stop.is_set():
            elapsed = time.monotonic() - t0
            while pending and pending[0][0] <= elapsed:
                sim.apply_fault(pending.pop(0)[1])
                print(f"hound-sim-robot: fault on at {elapsed:.2f} s: {sim.faults}", flush=True)
            if args.duration is not None and elapsed >= args.duration:
                break
            stop.wait(0.01)
    print(f"hound-sim-robot: stopped after {time.monotonic() - t0:.1f} s, "
          f"{sim.commands_received} commands received", flush=True)
    return 0
