"""``hound-eval`` (sim-to-sim evaluations) and ``hound-sim-robot`` (a simulated HOUND on a CAN bus)."""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time

import numpy as np



def eval_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hound-eval", description="Sim-to-sim evaluations in MuJoCo, with reports.")
    sub = p.add_subparsers(dest="scenario", required=True, metavar="SCENARIO")
    e = sub.add_parser("estimator", help="state estimator vs MuJoCo truth (KF and naive baseline)",
                       description="Run a policy in lockstep with MuJoCo (IMU noise and bias on) and score the "
                                   "state estimators against ground truth; JSON report and a PNG plot.")
    e.add_argument("--policy", default="policies/stand.pt", help="policy bundle (default %(default)s)")
    e.add_argument("--duration", type=float, default=10.0, help="simulated seconds (default %(default)s)")
    e.add_argument("--command", default="1,0,0", metavar="VX,VY,WZ", help="velocity command (default %(default)s)")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--no-imu-noise", action="store_true", help="ideal IMU")
    e.add_argument("--report", default="estimator.json", help="JSON report path (default %(default)s)")
    e.add_argument("--plot", default=None, help="PNG path (default: the report path with .png)")
    t = sub.add_parser("treadmill", help="speeds on a moving belt: tracking, stance times, contacts, pitch",
                       description="The policy on a treadmill belt at each speed, ideal and faithful (motor region, "
                                   "CAN quantisation, latency, IMU noise); JSON + the paper's contact/pitch PNGs.")
    t.add_argument("--policy", default="policies/stand.pt")
    t.add_argument("--speeds", default="0", metavar="V[,V...]", help="belt speeds [m/s] (default %(default)s)")
    t.add_argument("--segment", type=float, default=10.0, help="seconds per speed (default %(default)s)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", default="eval_out", help="output folder (default %(default)s)")
    u = sub.add_parser("push", help="push recovery over impulse × direction × gait phase; survival heatmap",
                       description="Impulses at the trunk (0.08 s) over a grid, ideal and faithful; survival, "
                                   "recovery time and peak speed per cell; JSON + heatmap PNGs.")
    u.add_argument("--policy", default="policies/stand.pt")
    u.add_argument("--impulses", default="10,30,60,100", metavar="I[,I...]", help="N·s (default %(default)s)")
    u.add_argument("--directions", default="0,90,180,270", metavar="DEG[,...]", help="(default %(default)s)")
    u.add_argument("--phases", default="0,0.5", metavar="P[,...]", help="gait phase 0..1 (default %(default)s)")
    u.add_argument("--workers", type=int, default=2, help="local processes (default %(default)s)")
    u.add_argument("--out", default="eval_out")
    a = sub.add_parser("analyze", help="the treadmill measures from a hound-deploy --log MCAP file",
                       description="Stance times vs the desirable range, contact-schedule agreement, pitch and "
                                   "speed tracking from a run log (simulated or real robot); JSON + PNG.")
    a.add_argument("log", help="MCAP file written by hound-deploy --log")
    a.add_argument("--policy", required=True, help="the bundle that ran (its gait spec defines the schedule)")
    a.add_argument("--out", default="eval_out")
    return p


def main(argv: list[str] | None = None) -> int:
    args = eval_parser().parse_args(argv)
    from hound_deploy.bundle import BundleError
    from hound_deploy.commands import CommandError, parse_command

    try:
        if args.scenario == "estimator":
            command = parse_command(args.command)
            if not args.duration > 0:
                raise ValueError(f"--duration must be positive, got {args.duration}")
        if args.scenario == "treadmill":
            return _treadmill(args)
        if args.scenario == "analyze":
            return _analyze(args)
        if args.scenario == "push":
            return _push(args)
    except (CommandError, ValueError, BundleError) as e:
        print(f"hound-eval: {e}", file=sys.stderr)
        return 2
    if args.scenario == "estimator":
        from pathlib import Path

        from sim2sim.estimator_eval import evaluate, plot, to_json

        try:
            result = evaluate(args.policy, duration=args.duration, command=command, seed=args.seed,
                              imu_noise=not args.no_imu_noise)
        except BundleError as e:
            print(f"hound-eval: {e}", file=sys.stderr)
            return 2
        to_json(result, args.report)
        png = args.plot or str(Path(args.report).with_suffix(".png"))
        plot(result, png)
        for name, m in result["estimators"].items():
            x, y, z = m["velocity_rmse_axis"]
            print(f"hound-eval: {name}: body velocity RMSE {m['velocity_rmse']:.4f} m/s (x {x:.4f}, y {y:.4f}, "
                  f"z {z:.4f}), height RMSE {m['height_rmse']:.4f} m, contact F1 {m['contact']['f1']:.3f}")
        print(f"hound-eval: wrote {args.report} and {png}")
    return 0


def _numbers(text: str, what: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"bad --{what} {text!r}: expected comma-separated numbers") from None
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"bad --{what} {text!r}: numbers must be finite")
    return values


def _push(args) -> int:
    import json
    from pathlib import Path

    from hound_deploy.bundle import load
    from sim2sim.push import grid, heatmap

    load(args.policy)  # a clear error before any worker starts
    imps, dirs, phases = (_numbers(args.impulses, "impulses"), _numbers(args.directions, "directions"),
                          _numbers(args.phases, "phases"))
    if any(i < 0 for i in imps) or any(not 0 <= p < 1 for p in phases):
        raise ValueError("impulses must be >= 0 N·s and phases in [0, 1)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report = {"scenario": "push", "policy": args.policy, "duration_s": 0.08, "runs": {}}
    for name in ("ideal", "faithful"):
        cells = grid(args.policy, imps, dirs, phases, faithful=name == "faithful", workers=args.workers)
        report["runs"][name] = {"survival": float(np.mean([c["survived"] for c in cells])), "cells": cells}
        heatmap(cells, out / f"push_{name}.png", f"{Path(args.policy).name}: push survival ({name})")
        print(f"hound-eval: push {name}: survival {report['runs'][name]['survival']:.0%} over {len(cells)} cells")
    ideal, faithful = report["runs"]["ideal"]["survival"], report["runs"]["faithful"]["survival"]
    report["transfer_ratio"] = faithful / ideal if ideal else None
    (out / "push.json").write_text(json.dumps(report, indent=2))
    print(f"hound-eval: wrote {out / 'push.json'} and heatmaps")
    return 0


def _treadmill(args) -> int:
    import json
    from pathlib import Path

    from sim2sim.treadmill import evaluate

    out = Path(args.out)
    report = evaluate(args.policy, _numbers(args.speeds, "speeds"), args.segment, out, seed=args.seed)
    (out / "treadmill.json").write_text(json.dumps(report, indent=2))
    for name, run in report["runs"].items():
        for s in run["speeds"]:
            fs = s.get("forward_speed", {})
            pct = {leg: (round(v["percent_of_range"]) if v["percent_of_range"] is not None else None)
                   for leg, v in s.get("legs", {}).items()}
            print(f"hound-eval: treadmill {name} {s['speed']} m/s: survived {s['survived']}, speed rmse "
                  f"{fs.get('rmse', float('nan')):.3f} m/s, stance % of range {pct}")
    print(f"hound-eval: wrote {out / 'treadmill.json'} and PNGs")
    return 0


def _analyze(args) -> int:
    import json
    from pathlib import Path

    from hound_deploy.bundle import read_manifest
    from hound_deploy.runlog import LogError, read_log
    from sim2sim.metrics import gait_analysis, plot_contacts_and_pitch

    gait = read_manifest(args.policy).gait
    try:
        log = read_log(args.log)
    except LogError as e:
        raise ValueError(str(e)) from None
    tele = log["telemetry"]
    mask = tele["state"][:, 0] == 3  # POLICY ticks
    if mask.sum() < 10:
        raise ValueError(f"{args.log}: fewer than 10 ticks with the policy in control")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = {"log": args.log, "policy": args.policy, **gait_analysis(tele, gait, mask)}
    (out / "analysis.json").write_text(json.dumps(result, indent=2))
    plot_contacts_and_pitch({k: v[mask] for k, v in tele.items()}, gait, out / "analysis.png",
                            title=f"{Path(args.log).name}: contacts and pitch")
    print(f"hound-eval: {mask.sum()} policy ticks; wrote {out / 'analysis.json'} and analysis.png")
    return 0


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
