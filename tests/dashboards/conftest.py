"""Shared helpers: free ports, synthetic and recorded run logs, the browser (skipped when absent)."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hound_deploy.gait import TROT, GaitClock
from hound_deploy.robot import NOMINAL_POSE
from hound_deploy.runlog import RunLog
from hound_deploy.telemetry import TelemetryRing

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = Path(__file__).with_name("artifacts")
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]
DEPLOY = [sys.executable, "-c", "import sys; from hound_deploy.cli import deploy_main; sys.exit(deploy_main())"]
DASHBOARD = [sys.executable, "-c", "import sys; from dashboards.cli import main; sys.exit(main())"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def synthetic_rows(n: int = 1500, period: float = 0.01, t0: float = 1000.0) -> list[dict]:
    """A trotting run's telemetry: DAMPING, STAND_UP, then POLICY at 0.5 m/s; the estimate is
    missing (NaN) for the first 50 rows, so those rows fall back to the true contacts."""
    clock = GaitClock(TROT)
    rng = np.random.default_rng(0)
    rows = []
    for k in range(n):
        mode = 1 if k < 100 else 2 if k < 300 else 3
        cmd = np.array([0.5, 0.0, 0.1]) if mode == 3 else np.zeros(3)
        gs = clock.step(period, cmd[None]) if mode == 3 else clock.state(np.zeros((1, 3)))
        g = gs.g[0]
        th = np.radians(3.0) * np.sin(2 * np.pi * k * period / TROT.period)
        est = (g > 0.05 * rng.standard_normal(4)).astype(float)
        rows.append({"t": t0 + k * period, "tick": k, "state": mode, "period_error": 1e-4 * rng.random(),
                     "overrun": float(k == 500), "t_compute": 6e-4, "t_tick": 2e-3, "q": NOMINAL_POSE,
                     "quat": np.array([np.cos(th / 2), 0.0, np.sin(th / 2), 0.0]), "command": cmd,
                     "vel_est": cmd + 0.02 * rng.standard_normal(3), "vel_true": cmd * 0.97,
                     "height_est": 0.6, "height_true": 0.61, "phase": gs.phase[0], "gait_g": g,
                     "stand": float(gs.stand[0]), "contact_est": np.full(4, np.nan) if k < 50 else est,
                     "contact_true": (g >= -0.1).astype(float)})
    return rows


def write_log(path: Path, rows: list[dict], summary: dict | None = None) -> Path:
    ring = TelemetryRing(capacity=len(rows) + 10)
    log = RunLog(path, ring).start()
    for r in rows:
        ring.write(r)
    log.event("transition", {"tick": 300, "t": rows[300]["t"], "src": "STAND_UP", "dst": "POLICY",
                             "reason": "stand-up done: policy in control"})
    log.close(summary or {"policy": str(ROOT / "policies" / "stand.pt"), "ticks": len(rows)})
    return path


@pytest.fixture(scope="session")
def synthetic_log(tmp_path_factory) -> Path:
    return write_log(tmp_path_factory.mktemp("synth") / "synthetic.mcap", synthetic_rows())


@pytest.fixture(scope="session")
def deploy_log(tmp_path_factory) -> Path:
    """A log written by ``hound-deploy --hw sim --log`` (stand-up, then the stand bundle)."""
    d = tmp_path_factory.mktemp("deploy")
    log = d / "run.mcap"
    r = subprocess.run([*DEPLOY, "--hw", "sim", "--duration", "5", "--stand-up-time", "1", "--no-dashboard",
                        "--log", str(log), "--report", str(d / "r.json")], capture_output=True, text=True,
                       timeout=180, cwd=ROOT)
    assert r.returncode in (0, 3), r.stdout + r.stderr
    assert json.loads((d / "r.json").read_text())["ticks"] > 100
    return log


def demote_chromium(nice: int = 19) -> int:
    """Lower every thread of our chromium processes to ``nice``; returns how many were lowered.

    As root, chromium raises its GPU and compositor threads above normal priority; rendering in
    software on the robot's own two cores, it would then outrank the control loop, which a real
    operator's browser (on another machine) never does."""
    me, n = os.getpid(), 0
    parents = {}
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            parents[int(pid)] = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            pass

    def ours(pid: int) -> bool:
        while pid > 1:
            pid = parents.get(pid, 0)
            if pid == me:
                return True
        return False

    for pid in parents:
        try:
            if "chromium" not in os.readlink(f"/proc/{pid}/exe") or not ours(pid):
                continue
            for tid in os.listdir(f"/proc/{pid}/task"):
                os.setpriority(os.PRIO_PROCESS, int(tid), nice)
                n += 1
        except OSError:
            pass
    return n


@pytest.fixture(scope="package")
def browser():
    """Debian chromium through playwright (no browser download); skipped with the reason when absent.
    Package-scoped: the browser (and its software-GL GPU process) ends with the dashboard tests, so it
    cannot load the CPU under the later real-time tests."""
    if not Path(CHROMIUM).exists():
        pytest.skip(f"browser tests need Debian chromium at {CHROMIUM} (CI: .ci/browser_deps.sh)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("browser tests need the playwright Python package (CI: .ci/browser_deps.sh)")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
        yield b
        b.close()


def colored_pixels(page) -> list[int]:
    """Per uPlot canvas on the page: how many pixels are clearly coloured (series, not axes/grid)."""
    return page.evaluate("""() => Array.from(document.querySelectorAll('.uplot canvas')).map(c => {
        if (!c.width || !c.height) return 0;  // not laid out yet
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let n = 0;
        for (let i = 0; i < d.length; i += 4) {
            const mx = Math.max(d[i], d[i+1], d[i+2]), mn = Math.min(d[i], d[i+1], d[i+2]);
            if (d[i+3] > 200 && mx - mn > 80) n++;
        }
        return n;
    })""")
