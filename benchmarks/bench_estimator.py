"""Benchmark: state-estimator update cost per tick, and where it goes.

    python benchmarks/bench_estimator.py                 # scripted trot readings, 3 replays
    python benchmarks/bench_estimator.py --json out.json

Readings come from MuJoCo (``sim2sim.estimator_eval`` with a scripted trot, IMU noise on), so the
contact estimator and the KF see real stance / swing switching. Prints, per estimator, the update
cost p5 / p50 / p99 / max / mean [µs] of a clean run, then an instrumented run's split into
Pinocchio (``Kinematics.foot_frame_kinematics_body``), the compiled kernels (``estimation.kernels``:
leg odometry; contact fusion with the leg trust; the KF's measurement tick, with filterpy's
``predict`` on ticks without a leg measurement), input checks, and the rest (the Python around
them: gait prior, outputs), as medians per tick. The split's timers add a little overhead of their
own; the clean run has none. p5 is close to what an otherwise idle machine gives.
Targets (issues 5 and 18): p99 ≤ 150 µs, mean ≤ 80 µs. Other processes on the machine show up in
p99: the load average is printed with the figures.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import time

import numpy as np

from hound_deploy.estimation import LinearKalmanEstimator, NaiveEstimator
from hound_deploy.estimation import kernels, linear_kf as est_kf
from hound_deploy.kinematics import Kinematics
from sim2sim.estimator_eval import ScriptedTrot, evaluate


def _percentiles(x: np.ndarray) -> dict:
    p5, p50, p99 = np.percentile(x, [5, 50, 99])
    return {"p5": float(p5), "p50": float(p50), "p99": float(p99), "max": float(x.max()), "mean": float(x.mean())}


def _clean(est, readings, replays: int) -> np.ndarray:
    cost = []
    pc = time.perf_counter
    for _ in range(replays):
        est.reset()
        for state, gait, dt in readings:
            t0 = pc()
            est.update(state, dt, gait)
            cost.append(pc() - t0)
    return np.array(cost) * 1e6


class _Timer:
    def __init__(self) -> None:
        self.total = 0.0

    def wrap(self, f):
        pc = time.perf_counter

        def timed(*a, **k):
            t0 = pc()
            try:
                return f(*a, **k)
            finally:
                self.total += pc() - t0
        return timed


def _split(readings, replays: int) -> dict:
    """Instrumented KF run: per part, the median over ticks of its time in that tick [µs]
    (medians: robust to the preemptions a busy machine adds to single ticks)."""
    est = LinearKalmanEstimator(kinematics=Kinematics())
    parts = {k: _Timer() for k in ("pinocchio", "leg_odometry", "contact_fusion", "kalman", "input_checks")}
    est.kin.foot_frame_kinematics_body = parts["pinocchio"].wrap(est.kin.foot_frame_kinematics_body)
    est.kf.predict = parts["kalman"].wrap(est.kf.predict)
    # the compiled kernels, where their callers look them up
    patched = [(kernels, "leg_odometry", "leg_odometry"), (kernels, "contact_fusion", "contact_fusion"),
               (kernels, "leg_trust", "contact_fusion"), (est_kf, "kf_measurement_tick", "kalman"),
               (est_kf, "check_inputs", "input_checks")]
    saved = [(mod, name, getattr(mod, name)) for mod, name, _ in patched]
    for mod, name, part in patched:
        setattr(mod, name, parts[part].wrap(getattr(mod, name)))
    rows = []
    pc = time.perf_counter
    try:
        for _ in range(replays):
            est.reset()
            for state, gait, dt in readings:
                for t in parts.values():
                    t.total = 0.0
                t0 = pc()
                est.update(state, dt, gait)
                total = pc() - t0
                rows.append([t.total for t in parts.values()] + [total])
    finally:
        for mod, name, f in saved:
            setattr(mod, name, f)
    rows = np.array(rows) * 1e6
    rows = np.c_[rows[:, :-1], rows[:, -1] - rows[:, :-1].sum(axis=1), rows[:, -1]]
    med = np.median(rows, axis=0)
    return dict(zip([*parts, "rest", "total"], med.tolist()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds of readings (100 Hz)")
    ap.add_argument("--replays", type=int, default=3)
    ap.add_argument("--json", help="write the figures here")
    ap.add_argument("--nice", type=int, default=0,
                    help="niceness to run at (e.g. -20 as root: what a robot loop's priority gives it "
                         "on a machine busy with other work)")
    args = ap.parse_args()
    if args.nice:
        os.nice(args.nice - os.nice(0))
    r = evaluate(ScriptedTrot(sweep=0.2), duration=args.seconds, command=(0.5, 0.0, 0.0), seed=0,
                 keep_readings=True, estimators={})
    readings = r["readings"]
    gc.collect()
    gc.disable()  # the loop's own choice; reported figures are the estimator's
    try:
        report = {"ticks": len(readings) * args.replays, "load_average": os.getloadavg(), "cpus": os.cpu_count(),
                  "niceness": os.nice(0), "estimators": {}}
        kin = Kinematics()
        for name, est in (("linear_kf", LinearKalmanEstimator(kinematics=kin)),
                          ("naive", NaiveEstimator(kinematics=kin))):
            _clean(est, readings[:50], 1)  # warm up
            report["estimators"][name] = _percentiles(_clean(est, readings, args.replays))
        split = _split(readings, args.replays)
        report["linear_kf_split_us"] = split
        parts_sum = sum(v for k, v in split.items() if k != "total")
        report["linear_kf_split_percent"] = {k: 100 * v / parts_sum for k, v in split.items() if k != "total"}
    finally:
        gc.enable()
    la = report["load_average"]
    print(f"estimator update cost per tick over {report['ticks']} ticks (load average {la[0]:.2f} on "
          f"{report['cpus']} CPUs, niceness {report['niceness']})")
    for name, p in report["estimators"].items():
        print(f"  {name:10s} p5 {p['p5']:6.1f} µs   p50 {p['p50']:7.1f} µs   p99 {p['p99']:7.1f} µs   "
              f"max {p['max']:8.1f} µs   mean {p['mean']:6.1f} µs")
    print(f"  linear_kf split (instrumented; medians per tick, total {split['total']:.1f} µs):")
    for k in ("pinocchio", "leg_odometry", "contact_fusion", "kalman", "input_checks", "rest"):
        print(f"    {k:15s} {split[k]:6.1f} µs  {report['linear_kf_split_percent'][k]:5.1f} %")
    kf = report["estimators"]["linear_kf"]
    for what, value, bound in (("p99", kf["p99"], 150.0), ("mean", kf["mean"], 80.0)):
        print(f"  target {what} <= {bound:.0f} µs: {'met' if value <= bound else 'NOT met'}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)


if __name__ == "__main__":
    main()
