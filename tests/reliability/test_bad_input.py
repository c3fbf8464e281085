"""Every bad input to ``hound-deploy`` is one line and exit 2, no traceback, and nothing written:
no log, no CAN log, no report (nothing was started)."""

from __future__ import annotations

import pytest

from tests.deploy.test_deploy_cli import deploy

BAD_INPUT = [
    (["--hw", "nonexistent0"], "cannot open CAN channel 'nonexistent0'"),
    (["--hw", "x0", "--interface", "carrier-pigeon"], "carrier-pigeon"),
    (["--hw", "sim", "--policy", "README.md"], "not a TorchScript bundle"),
    (["--hw", "sim", "--policy", "missing.pt"], "no such file"),
    (["--hw", "sim", "--command", "fast"], "bad command"),
    (["--hw", "sim", "--command-file", "README.md"], "header t,vx,vy,wz"),
    (["--hw", "sim", "--config", "README.md"], "not valid TOML"),
    (["--hw", "sim", "--duration", "-1"], "--duration"),
    (["--hw", "sim", "--dashboard-rate", "0"], "--dashboard-rate"),
    (["--hw", "sim", "--cpu-latency", "-5"], "--cpu-latency"),
    (["--hw", "sim", "--cpu", "first"], "--cpu must be a CPU number"),
    (["--hw", "sim", "--sim-fault", "explode@1"], "bad fault"),
    (["--hw", "vcan0", "--sim-fault", "drop=0.1@1"], "--sim-fault needs --hw sim"),
    (["--hw", "sim", "--command-file", "policies/stand.pt"], "not a text (UTF-8) CSV file"),
    (["--hw", "sim", "--command", "1e300,0,0"], "within ±10"),
    (["--hw", "sim", "--stand-up-time", "nan"], "--stand-up-time must be a positive"),
    (["--hw", "sim", "--stand-up-time", "0"], "--stand-up-time must be a positive"),
    (["--hw", "sim", "--stand-up-time", "-1"], "--stand-up-time must be a positive"),
    (["--hw", "sim", "--sim-fault", "drop=0.1@nan"], "the time after @ must be seconds"),
    (["--hw", "sim", "--sim-fault", "tilt=nan@1"], "a finite angle"),
    (["--hw", "sim", "--start-timeout", "nan"], "--start-timeout"),
    (["--hw", "sim", "--excite", "chirp,joints=tail"], "'tail' is not a joint"),
    (["--hw", "sim", "--excite", "chirp,joints=knee,amp=3"], "amp must lie in"),
    (["--hw", "sim", "--excite", "chirp,joints=knee", "--policy", "policies/stand.pt"], "drop --policy"),
    (["--hw", "sim", "--sim-params", "missing.toml"], "no such actuator params file"),
    (["--hw", "sim", "--sim-params", "README.md"], "not valid TOML"),
    (["--hw", "vcan0", "--sim-fixed-base"], "--sim-fixed-base needs --hw sim"),
]
"""(arguments, what the one line must say)."""


@pytest.mark.parametrize("args, message", BAD_INPUT, ids=[" ".join(a[2:]) or a[1] for a, _ in BAD_INPUT])
def test_bad_input_is_one_line_and_leaves_nothing(tmp_path, args, message):
    log, report = tmp_path / "run.mcap", tmp_path / "r.json"
    extra = [] if "--duration" in args else ["--duration", "1"]
    r = deploy(*args, *extra, "--no-dashboard", "--log", str(log), "--report", str(report), timeout=60)
    assert r.returncode == 2, r.stderr
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in r.stderr, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == [], "a refused run wrote files"
