"""Benchmark: what the live dashboard costs the 100 Hz loop (``--hw sim``, stand bundle + estimator).

Four configurations, interleaved ``--repeat`` times: no dashboard; the dashboard with no
browser; the dashboard with one connected browser (Debian chromium, headless, driven by
playwright in a separate process, its threads at SCHED_IDLE); and, as the control, the same
browser on a static viser page of another process with no dashboard (what a software-rendered
browser on the loop's own machine costs by itself).
Prints, per configuration, the loop's period error p50 / p99 and overruns, and for the
dashboard the cost of each update in the loop's process — the bridge's ``update()`` (poll the
ring, send the new rows to the dashboard process) wall and thread-CPU time (p50 / p99 / mean),
and all CPU the dashboard's threads used in the loop's process (bridge + action listener, from
their thread CPU clocks) over the number of updates — and, for reference, one redraw in the
dashboard process (viser), which is not the loop's process. Targets (issue 8): ≤ 2 ms of the loop process's CPU per
update; period error p99 within 0.2 ms of the run without the dashboard. As ``hound-deploy``, idle CPUs
are held polling (``/dev/cpu_dma_latency`` = 0) unless ``--cpu-latency-off``.

    python benchmarks/bench_dashboard.py --duration 20 --repeat 2 [--no-rt] [--cpu-latency-off]
"""

from __future__ import annotations

import argparse
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from hound_deploy import bundle
from hound_deploy.estimation import loop_estimator
from sim2sim.backend import simulated_config
from hound_deploy.clock import WallClock
from hound_deploy.controller import Controller
from hound_deploy.realtime import CpuLatencyHold, LoopCpu, configure, normal_priority
from hound_deploy.telemetry import TelemetryRing
from hw.can_robot import CanRobot
from hw.config import load_config
from sim2sim.bus_robot import SimulatedHound

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]
BROWSER = """
import os, sys, time
from playwright.sync_api import sync_playwright

def demote():  # as root, chromium raises its GPU threads above the loop: ours all go to SCHED_IDLE
    parent = {}
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            parent[int(pid)] = int(open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            pass
    for pid in parent:
        p = pid
        while p > 1 and p != os.getpid():
            p = parent.get(p, 0)
        try:
            if p == os.getpid() and "chromium" in os.readlink(f"/proc/{pid}/exe"):
                for tid in os.listdir(f"/proc/{pid}/task"):
                    os.setpriority(os.PRIO_PROCESS, int(tid), 19)
                    os.sched_setscheduler(int(tid), os.SCHED_IDLE, os.sched_param(0))
        except OSError:
            pass

with sync_playwright() as p:
    b = p.chromium.launch(executable_path="/usr/bin/chromium", args=sys.argv[2:])
    page = b.new_page(viewport={"width": 1280, "height": 860})
    page.goto(sys.argv[1])
    time.sleep(1.0)
    demote()
    print("connected", flush=True)
    sys.stdin.read()  # until the benchmark closes our stdin
    b.close()
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


STATIC_PAGE = "import sys, time, viser; s = viser.ViserServer(port=int(sys.argv[1]), verbose=False); " \
              "s.scene.add_grid('/ground'); print('up', flush=True); sys.stdin.read()"


def run(duration: float, dashboard: bool, browser: bool, rt: bool = False, rate_hz: float = 30.0) -> dict:
    """One run; ``browser`` without ``dashboard`` opens a static viser page served by another
    process (the control: what the software-rendered browser alone costs the loop)."""
    b = bundle.load(ROOT / "policies" / "stand.pt")
    cfg = simulated_config(load_config()).with_channels(["hound-sim-bench-dash"], "virtual")
    ring = TelemetryRing()
    out: dict = {}
    if rt:  # as hound-deploy, before any thread starts (the simulated robot's threads go just below
        # the loop, the dashboard process back to normal)
        for w in configure(80, True):
            print(f"warning: {w}", file=sys.stderr)
    with SimulatedHound(cfg) as sim:
        c = Controller(CanRobot(cfg), b, WallClock(), estimator=loop_estimator(), telemetry=ring, truth=sim.truth)
        dash = viewer = static = None
        port = _free_port()
        if dashboard:
            from dashboards.live import start_live_dashboard

            dash = start_live_dashboard(c, ring, host="127.0.0.1", port=port, rate_hz=rate_hz)
        elif browser:
            static = subprocess.Popen([sys.executable, "-c", STATIC_PAGE, str(port)], stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, text=True)
            static.stdout.readline()
        if browser:
            normal = ["chrt", "-o", "0"] if shutil.which("chrt") else []  # never the loop's RT priority
            viewer = subprocess.Popen([*normal, sys.executable, "-c", BROWSER, f"http://127.0.0.1:{port}", *CHROMIUM_FLAGS],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            assert viewer.stdout.readline().strip() == "connected", "browser did not connect"
            time.sleep(3.0)  # the page builds its scene before the measured run
        cpu0 = time.process_time()
        try:
            with LoopCpu("auto" if rt else None):  # as hound-deploy: the loop's own CPU, once every thread runs
                res = c.run(duration)
        finally:
            cpu = time.process_time() - cpu0
            if rt:
                normal_priority()
            if dash is not None:
                out["bridge_cpu"] = dash.thread_cpu()
                out["updates"] = np.array(dash.update_times)
                out["n_updates"] = dash.updates
                dash.stop()
                out["child"] = dash.child_stats
            if viewer is not None:
                viewer.stdin.close()
                viewer.wait(timeout=30)
            if static is not None:
                static.stdin.close()
                static.wait(timeout=30)
    pe = np.abs(res.period_error) * 1e3
    out.update(pe50=np.percentile(pe, 50), pe99=np.percentile(pe, 99), overruns=res.overruns, ticks=res.ticks,
               faults=len(res.faults), cpu=cpu, compute99=np.percentile(res.stage_times[:, 5] * 1e3, 99))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--no-browser", action="store_true", help="skip the configuration with a browser")
    ap.add_argument("--rate", type=float, default=30.0, metavar="HZ",
                    help="dashboard redraws per second (hound-deploy --dashboard-rate; default %(default)s)")
    ap.add_argument("--rt", action=argparse.BooleanOptionalAction, default=True,
                    help="SCHED_FIFO 80 + mlockall for the loop where permitted, as hound-deploy (default on)")
    ap.add_argument("--cpu-latency-off", action="store_true",
                    help="let idle CPUs sleep (hound-deploy --cpu-latency off); by default they poll, as hound-deploy")
    args = ap.parse_args()
    hold = None if args.cpu_latency_off else CpuLatencyHold(0)
    if hold is not None and hold.warning:
        print(f"warning: {hold.warning}")
    configs = {"no dashboard": (False, False), "dashboard": (True, False)}
    if not args.no_browser and Path("/usr/bin/chromium").exists():
        configs["dashboard + browser"] = (True, True)
        configs["browser on a static page"] = (False, True)  # control: the browser's own cost
    results: dict[str, list[dict]] = {k: [] for k in configs}
    for rep in range(args.repeat):
        for name, (d, br) in configs.items():
            r = run(args.duration, d, br, args.rt, args.rate)
            results[name].append(r)
            print(f"[{rep + 1}/{args.repeat}] {name:20s} period error p99 {r['pe99']:.3f} ms, overruns {r['overruns']}, "
                  f"faults {r['faults']}", flush=True)
    base_pe99 = np.median([r["pe99"] for r in results["no dashboard"]])
    print(f"\n{args.duration:.0f} s runs x {args.repeat}{', loop SCHED_FIFO' if args.rt else ''}; medians over repeats")
    print("  configuration           period error p50 / p99 [ms]   overruns   compute p99 [ms]")
    for name, rs in results.items():
        med = {k: np.median([r[k] for r in rs]) for k in ("pe50", "pe99", "overruns", "compute99")}
        delta = "" if name == "no dashboard" else f"   (p99 {med['pe99'] - base_pe99:+.3f} vs. none)"
        print(f"  {name:22s}  {med['pe50']:8.3f} / {med['pe99']:8.3f}        {med['overruns']:6.0f}   "
              f"{med['compute99']:8.3f}{delta}")
    print("\n  dashboard update in the loop's process [ms]   wall p50 / p99 / mean    thread CPU p50 / p99 / mean"
          "    all dashboard threads' CPU per update")
    for name, rs in results.items():
        if not rs[0].get("n_updates"):
            continue
        u = np.concatenate([r["updates"] for r in rs]) * 1e3
        n = sum(r["n_updates"] for r in rs)
        extra = sum(r["bridge_cpu"] for r in rs) / max(n, 1) * 1e3
        print(f"  {name:22s} {np.percentile(u[:, 0], 50):8.3f} / {np.percentile(u[:, 0], 99):6.3f} / "
              f"{u[:, 0].mean():6.3f}    {np.percentile(u[:, 1], 50):8.3f} / {np.percentile(u[:, 1], 99):6.3f} / "
              f"{u[:, 1].mean():6.3f}    {extra:8.3f}   ({n} updates)")
    print("\n  in the dashboard process (not the loop's): one redraw [ms]   p50 / p99 / mean")
    for name, rs in results.items():
        st = [r["child"] for r in rs if r.get("child")]
        if st:
            print(f"  {name:22s} {np.median([x['draw_ms_p50'] for x in st]):8.3f} / "
                  f"{np.median([x['draw_ms_p99'] for x in st]):6.3f} / {np.median([x['draw_ms_mean'] for x in st]):6.3f}")


if __name__ == "__main__":
    main()
