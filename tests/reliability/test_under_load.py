"""``hound-deploy --hw sim`` with both cores busy (two spinning processes made here): it either
runs, ends on a (named) fault, or stops with a start-up failure naming the silent motors; never a
traceback, and the robot always ends off."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from tests.deploy.test_deploy_cli import deploy

SPIN = "import time\nend = time.monotonic() + 60\nwhile time.monotonic() < end: pass\n"


def test_a_loaded_machine_gives_a_run_or_a_named_failure(tmp_path):
    load = [subprocess.Popen([sys.executable, "-c", SPIN]) for _ in range(os.cpu_count() or 2)]
    try:
        report = tmp_path / "r.json"
        r = deploy("--hw", "sim", "--duration", "4", "--no-dashboard", "--report", str(report), timeout=180)
    finally:
        for p in load:
            p.kill()
            p.wait()
    assert "Traceback" not in r.stderr and r.returncode in (0, 3, 4), r.stderr
    rep = json.loads(report.read_text())
    if r.returncode == 4:  # what did not answer is named, on the line and in the report
        assert "start-up failed" in r.stderr and rep["startup_failure"] in r.stderr, r.stderr
    else:
        assert rep["final_state"] == "DISABLED" and all(f["reason"] for f in rep["faults"])
