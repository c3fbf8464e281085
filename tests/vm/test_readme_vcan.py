"""The README's vcan0 sequence, run exactly as written, on a real SocketCAN vcan0 (the CI VM).

The lines that start ``hound-sim-robot`` and ``hound-deploy`` in the README's "A virtual
SocketCAN bus" block are read from README.md and run in their own processes (the simulated robot
in the background, as ``&`` says), from the repository root. Each report must show a run to its
duration through DAMPING → STAND_UP → POLICY → DAMPING → DISABLED with no fault but timing faults
(which a slow machine causes; they are counted and printed).

Run it where the loop can keep its 10 ms deadlines: a Linux machine with the vcan module (``sudo
modprobe vcan; ip link add dev vcan0 type vcan; ip link set up vcan0; HOUND_VCAN=vcan0 pytest -m
realtime_vcan``), or a slow one with ``HOUND_REALTIME_FACTOR`` exported for the whole sequence
(README: "On a slow machine"), as CI does in its VM: it emulates its CPUs in software (one
MuJoCo step ~2.4 ms, Python ~26× slower), and ``.ci/vm_suite.sh`` runs this test on its own, after
the rest of the SocketCAN suite, at ``HOUND_REALTIME_FACTOR=0.02`` (2026-12-24: both runs 550
ticks, 0 overruns, 0 faults, start-up on time; 12 min for the two).
"""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import subprocess
from pathlib import Path

import pytest

from hound_deploy import timebase
from hound_deploy.faults import TIMING_KINDS

IFACE = os.environ.get("HOUND_VCAN", "").strip()
ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.socketcan, pytest.mark.realtime_vcan, pytest.mark.skipif(
    not IFACE or not Path("/sys/class/net", IFACE).exists(), reason="needs a real vcan0 (run via .ci/vcan_vm.sh)")]

START_ALLOWANCE_S = 900
"""Wall seconds a deploy run may take beyond its stretched duration (imports and start-up: minutes
in CI's emulated VM)."""
PATH = ["DISABLED", "DAMPING", "STAND_UP", "POLICY", "DAMPING", "DISABLED"]


def readme_sequence() -> list[str]:
    """The README's vcan0 command lines: the hound-* ones of the block after 'A virtual SocketCAN bus'."""
    text = (ROOT / "README.md").read_text()
    block = re.search(r"A virtual SocketCAN bus.*?```bash\n(.*?)```", text, re.DOTALL).group(1)
    return [line.split("  #")[0].strip() for line in block.splitlines() if line.startswith("hound-")]


def test_the_readme_names_the_sequence():
    lines = readme_sequence()
    assert lines[0].startswith("hound-sim-robot --can vcan0") and lines[0].endswith("&")
    assert [line.split()[0] for line in lines[1:]] == ["hound-deploy", "hound-deploy"]


def test_readme_vcan0_sequence_end_to_end(tmp_path):
    sim_line, *deploys = readme_sequence()
    sim = subprocess.Popen(shlex.split(sim_line.rstrip("& ")), cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert "serving" in sim.stdout.readline()
        for line in deploys:
            argv = shlex.split(line)
            report = Path(ROOT, argv[argv.index("--report") + 1])
            report.unlink(missing_ok=True)
            duration = float(argv[argv.index("--duration") + 1])
            r = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True,
                               timeout=duration / timebase.from_environment() + START_ALLOWANCE_S)
            print(line, "->", r.returncode, "\n", r.stdout, r.stderr)
            assert r.returncode in (0, 3), r.stderr  # 3: ended on a fault (timing only, checked below)
            rep = json.loads(report.read_text())
            report.unlink()
            states = [rep["transitions"][0]["src"]] + [t["dst"] for t in rep["transitions"]]
            kinds = sorted(f.get("kind", "?") for f in rep["faults"])
            print(f"report: {rep['ticks']} ticks at {rep['realtime_factor']:g}x real time, states {states}, "
                  f"faults {kinds}, overruns {rep['overruns']}, startup {rep['startup'].get('warning', 'on time')}")
            assert rep["stopped_by"] == "duration" and rep["ticks"] >= 0.9 * duration / rep["control_period_s"]
            assert states == PATH, states
            assert set(kinds) <= TIMING_KINDS, rep["faults"]
    finally:
        sim.send_signal(signal.SIGINT)
        sim.wait(timeout=60)
