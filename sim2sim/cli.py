"""``hound-eval`` (sim-to-sim evaluations) and ``hound-sim-robot`` (a simulated HOUND on a CAN bus)."""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
from pathlib import Path

from hound_deploy import timebase
from hound_deploy.errors import HoundError, HoundInputError
from hound_deploy.training_contract import MODES
from sim2sim.sweep import BATCH_ROBOTS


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
    t.add_argument("--estimator", action="store_true",
                   help="the deploy loop's state estimator in the loop; the figures' contacts are its own")
    _fidelity_file_arg(t)
    t.add_argument("--out", default="eval_out", help="output folder (default %(default)s)")
    u = sub.add_parser("push", help="push recovery over impulse × direction × gait phase; survival heatmap",
                       description="Impulses at the trunk (0.08 s) over a grid, ideal and faithful; survival, "
                                   "recovery time and peak speed per cell; JSON + heatmap PNGs.")
    u.add_argument("--policy", default="policies/stand.pt")
    u.add_argument("--impulses", default="10,30,60,100", metavar="I[,I...]", help="N·s (default %(default)s)")
    u.add_argument("--directions", default="0,90,180,270", metavar="DEG[,...]", help="(default %(default)s)")
    u.add_argument("--phases", default="0,0.5", metavar="P[,...]", help="gait phase 0..1 (default %(default)s)")
    u.add_argument("--out", default="eval_out")
    _fidelity_file_arg(u)
    _runner_args(u, "the cells")
    k = sub.add_parser("track", help="velocity tracking over randomised commands: error norms, survival, CoT, limits",
                       description="Many episodes, each one command (vx, vy, wz) drawn uniformly from the ranges, "
                                   "ideal and faithful on the same commands: mean tracking-error norms of vx, vy, wz "
                                   "(the paper's delta-sensitivity measure), survival, cost of transport, time at "
                                   "the motors' torque and speed limits, and the transfer ratio; JSON + PNG.")
    k.add_argument("--policy", default="policies/stand.pt")
    _track_args(k)
    k.add_argument("--terrain", default="flat", help="flat, slope:DEG, stairs:RISE, rough:HEIGHT, steps:RISE "
                                                    "(default %(default)s)")
    k.add_argument("--payload", type=float, default=0.0, help="kg fixed on the trunk (default %(default)s)")
    k.add_argument("--seed", type=int, default=0, help="battery seed: commands and noise (default %(default)s)")
    k.add_argument("--out", default="eval_out")
    _fidelity_file_arg(k)
    _runner_args(k, "the episodes")
    s = sub.add_parser("steps", help="three consecutive steps per height and speed: Max-Height",
                       description="Trials of climbing three consecutive steps of one height at a forward command, "
                                   "ideal and faithful; Max-Height per speed = highest height whose success rate "
                                   "exceeds 50 % (the paper's definition); JSON + PNG.")
    s.add_argument("--policy", default="policies/stand.pt")
    s.add_argument("--heights", default="0.05,0.1,0.15,0.2,0.25,0.3", metavar="H[,H...]",
                   help="step heights [m] (default %(default)s)")
    s.add_argument("--speeds", default="0.3,0.6,1.0", metavar="V[,V...]", help="forward commands [m/s] "
                                                                               "(default %(default)s)")
    s.add_argument("--trials", type=int, default=4, help="random starts per height, speed and fidelity "
                                                          "(default %(default)s)")
    s.add_argument("--time-factor", type=float, default=1.5,
                   help="time limit = 2 s + FACTOR x course length / speed (default %(default)s)")
    s.add_argument("--payload", type=float, default=0.0, help="kg fixed on the trunk (default %(default)s)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", default="eval_out")
    _fidelity_file_arg(s)
    _runner_args(s, "the trials")
    w = sub.add_parser("sweep", help="the tracking battery over policies x seeds x fidelities x terrains x payloads",
                       description="Every combination of the given policies, seeds, fidelities, terrains and payloads "
                                   "runs the velocity-tracking battery; all episodes share one pool (or Ray); "
                                   "sweep.json and sweep.csv (one row per condition).")
    w.add_argument("--policy", action="append", required=True, help="policy bundle; repeatable")
    w.add_argument("--seeds", default="0", metavar="S[,S...]", help="battery seeds (default %(default)s)")
    w.add_argument("--fidelity", default="ideal,faithful", help="ideal and/or faithful (default %(default)s); "
                   "ideal-reference, faithful-reference: the same with the drivers' law stepped in Python (slower); "
                   "a fidelity file (FILE.toml: hound-eval sysid's): the faithful robot with its figures")
    w.add_argument("--terrain", default="flat", metavar="T[,T...]", help="terrains as for track (default %(default)s)")
    w.add_argument("--payload", default="0", metavar="KG[,KG...]", help="trunk payloads (default %(default)s)")
    _track_args(w)
    w.add_argument("--out", default="eval_out")
    _runner_args(w, "the episodes")
    c = sub.add_parser("scorecard", help="a small battery of every scenario with pass/fail gates; index.html",
                       description="Treadmill, push, velocity tracking and steps at small sizes (a few minutes on "
                                   "two cores), ideal and faithful; JSON, PNGs and an index.html report with the "
                                   "gates. Exit status 1 when a gate fails.")
    c.add_argument("--policy", default="policies/stand.pt")
    c.add_argument("--gates", default=None, help="TOML [gates] table overriding the shipped sim2sim/gates.toml "
                   "(its [gates], and for a shipped policy its [policy.NAME]: treadmill speeds and gates)")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--out", default="scorecard")
    _fidelity_file_arg(c)
    _runner_args(c, "its push cells, tracking episodes and step trials")
    a = sub.add_parser("analyze", help="the treadmill measures from a hound-deploy --log MCAP file",
                       description="Stance times vs the desirable range, contact-schedule agreement, pitch and "
                                   "speed tracking from a run log (simulated or real robot); JSON + PNG.")
    a.add_argument("log", help="MCAP file written by hound-deploy --log")
    a.add_argument("--policy", required=True, help="the bundle that ran (its gait spec defines the schedule)")
    a.add_argument("--out", default="eval_out")
    r = sub.add_parser("replay", help="a robot's log against the simulator: the gap per signal, defaults vs identified",
                       description="The policy that ran, closed-loop in lockstep MuJoCo (faithful robot, its "
                                   "observation as old as the deploy loop's, the state estimator in the loop) on the "
                                   "log's own command stream, with the robot file's "
                                   "actuator figures and with each --fidelity file; per signal (joint tracking and "
                                   "torque per joint kind, forward speed, pitch, stance time per leg) the gap replay "
                                   "- log, in one table; replay.json, index.html and the paper's contact/pitch PNGs.")
    r.add_argument("log", help="MCAP file written by hound-deploy --log")
    r.add_argument("--policy", required=True, help="the bundle that ran")
    r.add_argument("--fidelity", action="append", default=[], metavar="TOML",
                   help="a fidelity file (hound-eval sysid's fidelity.toml) to replay with too; repeatable")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--out", default="replay_out", help="output folder (default %(default)s)")
    y = sub.add_parser("sysid", help="identify the robot's actuators and latency from its hound-deploy logs",
                       description="From hound-deploy --log runs (MCAP + candump): the command-to-reply latency per "
                                   "motor, and from a hung-up excitation run (--excite ... --hung-up) each joint's "
                                   "armature, viscous damping and Coulomb friction (the logged commands replayed in "
                                   "MuJoCo, least squares, 95 % intervals) and the gyro bias; says what the logs cannot tell. "
                                   "Writes fidelity.toml (hound-sim-robot --params), sysid.json and fit.png.")
    y.add_argument("log", nargs="+", help="MCAP file(s) written by hound-deploy --log (the .can.log beside each)")
    y.add_argument("--config", help="hardware TOML the runs used (default: the shipped one): the motors' ids")
    y.add_argument("--max-evaluations", type=int, default=None, metavar="N",
                   help="evaluations of the replay the fit may take before it counts as not converging "
                        "(default: sim2sim.sysid.MAX_EVALUATIONS)")
    y.add_argument("--out", default="sysid_out", help="output folder (default %(default)s)")
    return p


def _runner_args(p: argparse.ArgumentParser, batched: str | None = None) -> None:
    """``batched``: what of the scenario runs batched (adds ``--batch``)."""
    p.add_argument("--workers", type=int, default=2, help="local processes (default %(default)s; 1: in this process)")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run the episodes on Ray instead: 'local', 'auto' or HOST:PORT (needs the [ray] extra)")
    if batched:
        p.add_argument("--batch", type=int, default=None, metavar="N",
                       help=f"{batched}: N robots a run on the batched loop (sim2sim.batch_loop; default "
                            f"{BATCH_ROBOTS}); 0: each on its own lockstep deploy Controller, the reference (what "
                            "an --estimator run always takes)")


def _fidelity_file_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fidelity", metavar="TOML", help="the faithful robot's actuator figures: a fidelity file "
                                                      "(hound-eval sysid's fidelity.toml), else the robot file's")


def _fidelity_file(args):
    """The ``--fidelity`` file's figures (``ActuatorParams``), or None."""
    from sim2sim.actuator_params import load_params

    return load_params(args.fidelity) if args.fidelity else None


def _track_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--episodes", type=int, default=20, help="episodes per condition (default %(default)s)")
    p.add_argument("--duration", type=float, default=20.0, help="seconds of command per episode (default %(default)s)")
    p.add_argument("--vx", default="-0.6,1.2", metavar="LO,HI",
                   help="vx range [m/s] (default %(default)s; a negative LO needs the = form: --vx=-0.5,1)")
    p.add_argument("--vy", default="-0.4,0.4", metavar="LO,HI", help="vy range [m/s] (default %(default)s)")
    p.add_argument("--wz", default="-0.8,0.8", metavar="LO,HI", help="wz range [rad/s] (default %(default)s)")
    p.add_argument("--estimator", action="store_true", help="the deploy loop's state estimator in the loop")


def main(argv: list[str] | None = None) -> int:
    args = eval_parser().parse_args(argv)
    from hound_deploy.bundle import BundleError
    from hound_deploy.commands import parse_command

    try:
        out = getattr(args, "out", None)
        if out is not None and Path(out).exists() and not Path(out).is_dir():
            raise HoundInputError(f"--out {out} is a file: give a folder for the results")
        if args.scenario == "estimator":
            command = parse_command(args.command)
            if not args.duration > 0:
                raise HoundInputError(f"--duration must be positive, got {args.duration}")
        if args.scenario == "treadmill":
            return _treadmill(args)
        if args.scenario == "analyze":
            return _analyze(args)
        if args.scenario == "sysid":
            return _sysid(args)
        if args.scenario == "replay":
            return _replay(args)
        if args.scenario == "push":
            return _push(args)
        if args.scenario in ("track", "steps", "sweep", "scorecard"):
            return {"track": _track, "steps": _steps, "sweep": _sweep, "scorecard": _scorecard}[args.scenario](args)
    except (HoundError, ValueError) as e:  # the root; a ValueError from argument arithmetic
        print(f"hound-eval: {e}", file=sys.stderr)
        return 2
    if args.scenario == "estimator":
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


def _replay(args) -> int:
    from hound_deploy.bundle import load
    from sim2sim.actuator_params import load_params
    from sim2sim.replay import replay, table_rows

    load(args.policy)  # a bad bundle is bad input before anything runs
    fidelities = {"defaults": None} | {f: load_params(f) for f in args.fidelity}
    report = replay(args.log, args.policy, fidelities, Path(args.out), seed=args.seed)
    names = list(report["gaps"])
    print("hound-eval: gap (replay - log) " + " | ".join(f"{n:>12}" for n in names))
    for label, row in table_rows(report):
        print(f"hound-eval: {label:<34}" + " | ".join("           -" if x is None else f"{x:+12.4g}" for x in row))
    print(f"hound-eval: wrote {Path(args.out) / 'replay.json'} and {Path(args.out) / 'index.html'}")
    return 0


def _sysid(args) -> int:
    from hw.config import load_config
    from sim2sim.sysid import MAX_EVALUATIONS, identify, write_outputs

    budget = MAX_EVALUATIONS if args.max_evaluations is None else args.max_evaluations
    if budget < 1:
        raise HoundInputError(f"--max-evaluations must be at least 1, got {budget}")
    result = identify(args.log, load_config(args.config), max_evaluations=budget)
    paths = write_outputs(result, args.out, [str(p) for p in args.log])
    if result.latency:
        print(f"hound-eval: command-to-reply latency {result.latency['median_ms']:.2f} ms "
              f"(jitter {result.latency['jitter_ms']:.2f} ms)")
    for joint, figures in result.joints.items():
        told = ", ".join(f"{f} {x.value:.3g} ± {x.half_width:.2g}" for f, x in figures.items() if x.identified)
        if told:
            print(f"hound-eval: {joint}: {told}")
    if result.gyro_lag is not None:
        print(f"hound-eval: gyro lag {1e3 * result.gyro_lag.value:.2f} ± {1e3 * result.gyro_lag.half_width:.2f} ms")
    for line in result.not_identified:
        print(f"hound-eval: not identified: {line}")
    print(f"hound-eval: wrote {paths['fidelity']}, {paths['report']} and {paths['figure']}")
    return 0


def _numbers(text: str, what: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise HoundInputError(f"bad --{what} {text!r}: expected comma-separated numbers") from None
    if not all(math.isfinite(v) for v in values):
        raise HoundInputError(f"bad --{what} {text!r}: numbers must be finite")
    return values


def _runner(args):
    from sim2sim.sweep import Runner

    if args.ray is not None:
        try:
            import ray  # noqa: F401
        except ImportError:
            raise HoundInputError("--ray needs Ray: pip install -e '.[ray]'") from None
    batch = getattr(args, "batch", None)
    if batch is None:
        batch = 0 if getattr(args, "estimator", False) else BATCH_ROBOTS
    return Runner(args.workers, args.ray, batch)


def _policies(paths: list[str]) -> list[str]:
    """Load each bundle once here (a clear error before any worker starts; a ``.pt`` through its
    cached ONNX twin, ``episode.load_bundle``: no torch here when it is cached); absolute paths,
    which workers in another directory (Ray) also find."""

    from sim2sim.episode import load_bundle

    for p in paths:
        load_bundle(p)
    return [str(Path(p).resolve()) for p in paths]


def _write(out, name: str, report: dict):
    import json

    path = Path(out) / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=2))
    return path


def _push(args) -> int:

    from sim2sim.push import evaluate

    (policy,) = _policies([args.policy])
    imps, dirs, phases = (_numbers(args.impulses, "impulses"), _numbers(args.directions, "directions"),
                          _numbers(args.phases, "phases"))
    if any(i < 0 for i in imps) or any(not 0 <= p < 1 for p in phases):
        raise HoundInputError("impulses must be >= 0 N·s and phases in [0, 1)")
    report = evaluate(policy, imps, dirs, phases, Path(args.out), _runner(args), _fidelity_file(args))
    for name, run in report["runs"].items():
        print(f"hound-eval: push {name}: survival {run['survival']:.0%} over {len(run['cells'])} cells")
    report["fidelity_file"] = args.fidelity
    print(f"hound-eval: wrote {_write(args.out, 'push', report)} and heatmaps")
    return 0


def _range(text: str, what: str) -> tuple[float, float]:
    values = _numbers(text, what)
    if len(values) != 2 or values[0] > values[1]:
        raise HoundInputError(f"bad --{what} {text!r}: expected LO,HI with LO <= HI")
    return values[0], values[1]


def _track_config(args):
    from sim2sim.track import CommandRanges, TrackConfig

    ranges = CommandRanges(_range(args.vx, "vx"), _range(args.vy, "vy"), _range(args.wz, "wz"))
    return TrackConfig(episodes=args.episodes, duration=args.duration, ranges=ranges, estimator=args.estimator)


def _track(args) -> int:

    from sim2sim.terrain import Scene, parse_terrain
    from sim2sim.track import AXES, evaluate

    config = _track_config(args)
    scene = Scene(parse_terrain(args.terrain), payload=args.payload)
    (policy,) = _policies([args.policy])
    report = evaluate(policy, config, Path(args.out), scene, args.seed, _runner(args), _fidelity_file(args))
    for name, run in report["runs"].items():
        err = ", ".join(f"{k} {run['error'][k]['mean']:.3f}" if run["error"][k] else f"{k} -" for k in AXES)
        print(f"hound-eval: track {name}: survival {run['survival']:.0%} of {run['episodes']}, "
              f"mean |error| {err}")
    ratio = report["transfer"]["error"]
    print("hound-eval: transfer (faithful / ideal |error|): "
          + ", ".join(f"{k} {ratio[k]:.2f}" if ratio[k] is not None else f"{k} -" for k in AXES))
    report["fidelity_file"] = args.fidelity
    print(f"hound-eval: wrote {_write(args.out, 'track', report)} and track.png")
    return 0


def _steps(args) -> int:

    from sim2sim.steps import StepsConfig, evaluate
    from sim2sim.terrain import Scene

    config = StepsConfig(heights=tuple(_numbers(args.heights, "heights")), speeds=tuple(_numbers(args.speeds, "speeds")),
                         trials=args.trials, time_factor=args.time_factor)
    Scene(payload=args.payload)  # validates the payload
    (policy,) = _policies([args.policy])
    report = evaluate(policy, config, Path(args.out), args.seed, args.payload, _runner(args), _fidelity_file(args))
    for name, run in report["runs"].items():
        mh = {v: r["max_height"] for v, r in run["per_speed"].items()}
        print(f"hound-eval: steps {name}: Max-Height [m] per speed [m/s] {mh}")
    report["fidelity_file"] = args.fidelity
    print(f"hound-eval: wrote {_write(args.out, 'steps', report)} and steps.png")
    return 0


def _sweep(args) -> int:
    import csv
    import itertools

    from sim2sim.episode import NAMED_FIDELITIES
    from sim2sim.terrain import Scene, parse_terrain
    from sim2sim.track import AXES, Condition, battery

    config = _track_config(args)
    seeds = [int(x) for x in _numbers(args.seeds, "seeds")]
    from sim2sim.actuator_params import load_params

    fids = [f.strip() for f in args.fidelity.split(",")]
    unknown = [f for f in fids if f not in NAMED_FIDELITIES and not f.endswith(".toml")]
    if unknown:
        raise HoundInputError(f"unknown --fidelity {unknown}; known: {sorted(NAMED_FIDELITIES)} or a FILE.toml")
    files = {f: load_params(f) for f in fids if f.endswith(".toml")}  # the faithful robot with each file's figures
    scenes = [Scene(parse_terrain(t), payload=m) for t in args.terrain.split(",")
              for m in _numbers(args.payload, "payload")]
    policies = _policies(args.policy)
    conditions = [Condition(p, "faithful", sc, sd, files[f], f) if f in files else Condition(p, f, sc, sd)
                  for p, sd, f, sc in itertools.product(policies, seeds, fids, scenes)]
    rows = battery(conditions, config, _runner(args))
    out = Path(args.out)
    path = _write(out, "sweep", {"scenario": "sweep", "episodes": config.episodes, "duration_s": config.duration,
                                 "conditions": rows})
    keys = ["policy", "fidelity", "fidelity_file", "terrain", "payload_kg", "seed", "survival"]
    with open(out / "sweep.csv", "w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(keys + [f"error_{k}" for k in AXES] + ["cost_of_transport", "engine"])
        for r in rows:
            wr.writerow([r[k] for k in keys] + [(r["error"][k] or {}).get("mean") for k in AXES]
                        + [(r["cost_of_transport"] or {}).get("mean"), r["engine"]])
    print(f"hound-eval: {len(rows)} conditions x {config.episodes} episodes; wrote {path} and {out / 'sweep.csv'}")
    return 0


def _scorecard(args) -> int:

    import dataclasses

    from sim2sim.gates import Gates, policy_settings
    from sim2sim.scorecard import ScorecardConfig, run

    (policy,) = _policies([args.policy])
    gates = Gates.load(args.gates, policy=policy)
    settings = policy_settings(policy)  # a shipped policy's own treadmill speeds
    config = dataclasses.replace(ScorecardConfig(), **{k: tuple(v) if isinstance(v, list) else float(v)
                                                        for k, v in settings.items()})
    card = run(policy, Path(args.out), gates, config, runner=_runner(args), seed=args.seed,
               fidelity_file=args.fidelity)
    for g in card["gates"]:
        print(f"hound-eval: gate {g['gate']}: {g['value']} vs {g['threshold']}: {'pass' if g['passed'] else 'FAIL'}")
    print(f"hound-eval: scorecard {'PASS' if card['passed'] else 'FAIL'}; wrote {Path(args.out) / 'index.html'}")
    return 0 if card["passed"] else 1


def _treadmill(args) -> int:

    from sim2sim.treadmill import evaluate

    out = Path(args.out)
    report = evaluate(args.policy, _numbers(args.speeds, "speeds"), args.segment, out, seed=args.seed,
                      params=_fidelity_file(args), estimator=args.estimator)
    report["fidelity_file"] = args.fidelity
    _write(out, "treadmill", report)
    for name, run in report["runs"].items():
        for s in run["speeds"]:
            fs = s.get("forward_speed", {})
            pct = {leg: (round(v["percent_of_range"]) if v["percent_of_range"] is not None else None)
                   for leg, v in s.get("legs", {}).items()}
            use = {kind: f"{m['torque_use']:.0%} τ, {m['speed_use']:.0%} ω" for kind, m in s.get("motors", {}).items()}
            print(f"hound-eval: treadmill {name} {s['speed']} m/s: survived {s['survived']}, speed rmse "
                  f"{fs.get('rmse', float('nan')):.3f} m/s, stance % of range {pct}, motors' region used {use}")
    print(f"hound-eval: wrote {out / 'treadmill.json'} and PNGs")
    return 0


def _analyze(args) -> int:
    import json

    from hound_deploy.bundle import read_manifest
    from hound_deploy.runlog import LogError, read_log
    from hound_deploy.supervisor import Mode
    from sim2sim.metrics import gait_analysis, plot_contacts_and_pitch

    manifest = read_manifest(args.policy)
    gait, nominal = manifest.gait, manifest.nominal_orientation
    try:
        log = read_log(args.log)
    except LogError as e:
        raise HoundInputError(str(e)) from None
    tele = log["telemetry"]
    mask = tele["state"][:, 0] == Mode.POLICY
    if mask.sum() < 10:
        raise HoundInputError(f"{args.log}: fewer than 10 ticks with the policy in control")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = {"log": args.log, "policy": args.policy, **gait_analysis(tele, gait, mask, nominal)}
    (out / "analysis.json").write_text(json.dumps(result, indent=2))
    plot_contacts_and_pitch({k: v[mask] for k, v in tele.items()}, gait, out / "analysis.png",
                            title=f"{Path(args.log).name}: contacts and pitch", nominal_orientation=nominal)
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
    p.add_argument("--params", "--fidelity", dest="params", metavar="TOML",
                   help="actuator figures the robot plays instead of the robot file's (a fidelity file: armature, "
                        "damping and friction per joint kind or joint, the drivers' gains, torque limits and reply "
                        "latency, the gyro's lag; a robot whose figures differ, for identification: README "
                        "'Identify your robot')")
    p.add_argument("--stance", choices=MODES, default="quadruped",
                   help="the mode whose nominal stance the robot starts in: biped upright on its hind legs, for a "
                        "biped policy (default %(default)s)")
    p.add_argument("--reply-bytes", type=int, choices=(6, 8), default=8,
                   help="reply length: 6 (classic) or 8 (with temperature and error code)")
    p.add_argument("--fault", action="append", default=[], type=_timed_fault, metavar="SPEC[@T]",
                   help="inject a fault at T seconds (default 0): drop=P, delay=S, corrupt=P, silent=JOINT, "
                        "error=JOINT:CODE, imu-stale, bus-off, tilt=DEG; repeatable")
    p.add_argument("--realtime-factor", default=None, metavar="F",
                   help="simulated seconds per wall second, in (0, 1]: below 1 the robot runs in slow motion for a "
                        "machine too slow for real time; the loop must run at the same factor (default: "
                        "$HOUND_REALTIME_FACTOR, else 1; README: 'On a slow machine')")
    p.add_argument("--set-zero-dead-time", type=float, default=0.0, metavar="S",
                   help="seconds a driver ignores every frame after answering set-zero (default 0: it answers "
                        "and goes on at once, as the public motor-controller firmware)")
    p.add_argument("--rt", action=argparse.BooleanOptionalAction, default=None,
                   help="the drivers' and the physics' threads SCHED_FIFO just below a hound-deploy loop (79, 78: "
                        "where hound-deploy --hw sim puts them), above the loop's estimator process and every "
                        "normal-priority process, as a robot's drivers are never delayed by the host's work. "
                        "Default: on where permitted (root or an rtprio limit); --rt warns when refused")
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
    from hw.config import load_config
    from hound_deploy.realtime import LOOP_PRIORITY, configure, normal_priority
    from sim2sim.actuator_params import load_params
    from sim2sim.bus_robot import SimulatedHound, validate_fault

    try:
        timebase.set_factor(factor := timebase.requested(args.realtime_factor))
        config = load_config(args.config).with_channels(args.can.split(","), args.interface)
        params = load_params(args.params) if args.params else None
        for _, spec in args.fault:
            validate_fault(spec)  # every fault checked before anything starts
    except HoundError as e:
        print(f"hound-sim-robot: {e}", file=sys.stderr)
        return 2
    try:
        sim = SimulatedHound(config, fixed_base=args.fixed_base, reply_bytes=args.reply_bytes,
                             set_zero_dead_time=args.set_zero_dead_time, params=params, stance=args.stance)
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
    refused = configure(LOOP_PRIORITY if args.rt is not False else None)  # the threads started next go below it
    for w in refused if args.rt else []:
        print(f"hound-sim-robot: warning: {w}", file=sys.stderr)
    with sim:
        normal_priority()  # this thread only waits
        slow = f", slow motion at {factor:g}x real time" if factor < 1 else ""
        rt = ", SCHED_FIFO" if args.rt is not False and not refused else ""
        print(f"hound-sim-robot: serving {len(sim.ids)} motors and the IMU on {args.can} ({args.interface}){slow}{rt}",
              flush=True)
        t0 = timebase.now()  # fault times and the duration are simulated seconds
        while not stop.is_set():
            elapsed = timebase.now() - t0
            while pending and pending[0][0] <= elapsed:
                sim.apply_fault(pending.pop(0)[1])
                print(f"hound-sim-robot: fault on at {elapsed:.2f} s: {sim.faults}", flush=True)
            if args.duration is not None and elapsed >= args.duration:
                break
            stop.wait(0.01)
    print(f"hound-sim-robot: stopped after {timebase.now() - t0:.1f} s, "
          f"{sim.commands_received} commands received", flush=True)
    return 0
