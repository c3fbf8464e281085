"""Benchmark: how fast ``hound-sim-robot`` answers an exchange on a SocketCAN bus, and where its CPU goes.

    HOUND_VCAN=vcan0 python benchmarks/bench_sim_robot_exchange.py [--exchanges 60]
    bash .ci/vcan_vm.sh -- bash -c "HOUND_REALTIME_FACTOR=0.1 python3 benchmarks/bench_sim_robot_exchange.py"

Starts ``hound-sim-robot --can CHANNEL`` in its own process (it takes ``HOUND_REALTIME_FACTOR``
from the environment, as the README's slow-motion sequence does) and plays the host: enter motor mode,
then one exchange per control period of robot time (12 commands, then their replies). It prints the
time to send the 12 frames and the wall time of each exchange's first and last reply after the first
command (p50 / max), and the share of a CPU each of the simulated robot's threads used. Compare the
last reply with the reply window: ``reply_timeout`` [s of robot time] / the factor. Needs a SocketCAN
interface (a real vcan0; CI's VM has one: ``.ci/vcan_vm.sh``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

import can

from hound_deploy import timebase
from hound_deploy.interface import CONTROL_PERIOD_S
from hound_deploy.realtime import cpu_model
from hw import protocol
from hw.config import load_config


def thread_cpu_seconds(pid: int) -> dict[str, float]:
    """CPU time [s] (user + system) of each thread of process ``pid``, by thread id."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{tid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        out[tid] = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return out


def exchange(bus: can.BusABC, ids: list[int], frames: list[bytes], master_id: int,
             timeout: float) -> tuple[float, list[float]]:
    """Send one frame to each motor; (send time [s], reply times after the first send [s])."""
    t0 = time.monotonic()
    for i, data in zip(ids, frames):
        bus.send(can.Message(arbitration_id=i, data=data, is_extended_id=False))
    sent, replies = time.monotonic() - t0, []
    end = t0 + timeout
    while len(replies) < len(ids) and time.monotonic() < end:
        msg = bus.recv(timeout=0.05)
        if msg is not None and msg.arbitration_id == master_id:
            replies.append(time.monotonic() - t0)
    return sent, replies


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--channel", default=os.environ.get("HOUND_VCAN", "vcan0"))
    p.add_argument("--exchanges", type=int, default=60)
    args = p.parse_args()
    if not os.path.exists(f"/sys/class/net/{args.channel}"):
        print(f"bench_sim_robot_exchange: no SocketCAN interface {args.channel!r} (run it in .ci/vcan_vm.sh)")
        return 2
    cfg = load_config()
    ids, factor = [int(i) for i in cfg.motor_ids], timebase.from_environment()
    sim = subprocess.Popen(["hound-sim-robot", "--can", args.channel], stdout=subprocess.PIPE, text=True)
    try:
        print(sim.stdout.readline().strip(), flush=True)
        with can.Bus(interface="socketcan", channel=args.channel) as bus:
            period, timeout = CONTROL_PERIOD_S / factor, 0.5
            exchange(bus, ids, [protocol.ENTER_MOTOR_MODE] * len(ids), cfg.master_id, timeout)
            hold = protocol.encode_command(0.0, 0.0, 0.0, 1.0, 0.0, cfg.motor_range["knee"])
            cpu0, wall0 = thread_cpu_seconds(sim.pid), time.monotonic()
            sends, firsts, lasts, missing = [], [], [], 0
            for _ in range(args.exchanges):
                sent, replies = exchange(bus, ids, [hold] * len(ids), cfg.master_id, timeout)
                sends.append(sent)
                missing += len(ids) - len(replies)
                if replies:
                    firsts.append(replies[0])
                    lasts.append(replies[-1])
                time.sleep(max(0.0, period - (replies[-1] if replies else timeout)))
            cpu1, wall = thread_cpu_seconds(sim.pid), time.monotonic() - wall0
            exchange(bus, ids, [protocol.EXIT_MOTOR_MODE] * len(ids), cfg.master_id, timeout)
    finally:
        sim.terminate()
        sim.wait(timeout=30)

    def ms(x: list[float]) -> str:
        return f"p50 {statistics.median(x) * 1e3:6.1f}  max {max(x) * 1e3:6.1f} ms" if x else "none"

    print(f"{cpu_model()}, {os.cpu_count()} CPUs; {args.channel}, {factor:g}x real time, {args.exchanges} exchanges")
    print(f"  send 12 frames   {ms(sends)}")
    print(f"  first reply      {ms(firsts)}")
    print(f"  last reply       {ms(lasts)}   (reply window {cfg.reply_timeout / factor * 1e3:.1f} ms wall)")
    print(f"  replies missing  {missing}")
    print("  simulated robot's threads, share of a CPU:",
          ", ".join(f"{tid} {(cpu1[tid] - cpu0.get(tid, 0.0)) / wall:.2f}" for tid in sorted(cpu1, key=int)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
