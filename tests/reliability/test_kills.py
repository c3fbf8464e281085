"""A loop killed at random times (SIGKILL: no cleanup of any kind) keeps its log: every telemetry
row up to about the last sync (``hound_deploy.runlog.SYNC_PERIOD_S``) is read back, whole and in
order, with the transitions that happened before it."""

from __future__ import annotations

import subprocess
import time

import numpy as np
import pytest

from hound_deploy.runlog import SYNC_PERIOD_S, read_log
from tests.deploy.test_deploy_cli import DEPLOY

RUNS = 20
AT_RISK_S = SYNC_PERIOD_S + 1.0
"""The most a kill may lose: a sync period, plus the writer's drain and a loaded machine's lag."""


@pytest.mark.parametrize("run", range(RUNS))
def test_a_killed_run_keeps_its_log(tmp_path, run):
    kill_after = np.random.default_rng(run).uniform(0.3, 3.0)  # s after the loop's start line
    log = tmp_path / "run.mcap"
    p = subprocess.Popen([*DEPLOY, "--hw", "sim", "--duration", "60", "--no-dashboard", "--stand-up-time", "1",
                          "--log", str(log)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert "hound-deploy: stand.pt on sim" in p.stdout.readline()
        time.sleep(kill_after)
        killed_at = time.monotonic()  # the telemetry's clock
        p.kill()
        p.wait(timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
    got = read_log(log)
    assert got["summary"] is None  # the run never finished
    ticks, t = got["telemetry"]["tick"][:, 0], got["telemetry"]["t"][:, 0]
    assert len(ticks) and ticks[0] == 0 and np.all(np.diff(ticks) == 1)  # whole rows, none lost between
    assert killed_at - t[-1] <= AT_RISK_S, (killed_at - t[-1], kill_after)
    states = [e["dst"] for e in got["events"] if e.get("event") == "transition"]
    assert states[:1] == ["DAMPING"] and set(states) <= {"DAMPING", "STAND_UP", "POLICY"}
    if t[-1] - t[0] > 1.0 + AT_RISK_S:  # the stand-up had ended well before the last sync
        assert states[:3] == ["DAMPING", "STAND_UP", "POLICY"]
