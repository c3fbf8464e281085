"""Benchmark: one 12-motor exchange per tick against the simulated HOUND, plus bus-load arithmetic.

    python benchmarks/bench_bus.py                          # python-can virtual bus, in-process
    python benchmarks/bench_bus.py --interface socketcan --channel vcan0   # e.g. inside the CI VM

Prints exchange time (send 12 commands -> all 12 replies) and worst reply latency per tick,
p50 / p99 / max in ms, and the load of a 1 Mbit/s bus at 100 Hz, 500 Hz and 1 kHz.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from hound_deploy import robot
from hound_deploy.interface import JointCommand
from hw.busload import motor_bus_load
from hw.can_robot import CanRobot
from hw.config import load_config
from sim2sim.bus_robot import SimulatedHound


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--interface", default="virtual")
    ap.add_argument("--channel", default="bench0")
    ap.add_argument("--ticks", type=int, default=1000)
    ap.add_argument("--rate", type=float, default=100.0, help="exchanges per second")
    ap.add_argument("--reply-timeout", type=float, default=0.005, help="s")
    args = ap.parse_args()
    cfg = dataclasses.replace(load_config().with_channels([args.channel], args.interface),
                              reply_timeout=args.reply_timeout)
    cmd = JointCommand(q=robot.NOMINAL_POSE.copy(), kp=np.tile([300.0, 300, 400], 4), kd=np.tile([6.0, 6, 8], 4))
    durations = []
    with SimulatedHound(cfg, fixed_base=True):
        r = CanRobot(cfg)
        r.start()
        period = 1.0 / args.rate
        t0 = time.monotonic()
        for k in range(args.ticks):
            a = time.perf_counter()
            r.write(cmd)
            durations.append(time.perf_counter() - a)
            time.sleep(max(0.0, t0 + (k + 1) * period - time.monotonic()))
        r.stop()
    h = r.health()
    d = np.array(durations) * 1e3
    misses = sum(m["misses"] for m in h["motors"].values())
    print(f"12-motor exchange on {args.interface}:{args.channel}, {args.ticks} ticks at {args.rate:g} Hz")
    print(f"  exchange time   p50 {np.percentile(d, 50):.3f} ms  p99 {np.percentile(d, 99):.3f} ms  max {d.max():.3f} ms")
    lat = h["latency_ms"]
    print(f"  worst reply     p50 {lat['p50']:.3f} ms  p99 {lat['p99']:.3f} ms  max {lat['max']:.3f} ms")
    print(f"  missed replies  {misses} of {12 * args.ticks} ({100 * misses / (12 * args.ticks):.2f} %)")
    print("Bus load at 1 Mbit/s (command + 8-byte reply per motor, the config's probes; min = no stuffing, "
          "max = worst case):")
    print("  rate     motors/bus  frames/s   load %")
    for rate in (100, 500, 1000):
        for per_bus in (12, 6, 3):
            b = motor_bus_load(rate, per_bus, probe_every=cfg.probe_every)
            flag = "" if b.percent_max < 100 else "  (over capacity)"
            print(f"  {rate:5d} Hz  {per_bus:5d}      {b.frames_per_s:7.0f}   {b.percent_min:5.1f}-{b.percent_max:5.1f}{flag}")


if __name__ == "__main__":
    main()
