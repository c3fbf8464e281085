"""``hound-deploy --hw sim`` end to end: the real loop, the simulated HOUND on a virtual CAN bus,
the supervisor, reports and logs; faults injected on the simulated robot; bad input."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from hound_deploy.realtime import CPU_LATENCY_DEVICE
from hound_deploy.runlog import read_log

DEPLOY = [sys.executable, "-c", "import sys; from hound_deploy.cli import deploy_main; sys.exit(deploy_main())"]


def deploy(*args, timeout=120):
    return subprocess.run([*DEPLOY, *args], capture_output=True, text=True, timeout=timeout)


def test_stand_bundle_30s_holds_the_pose(tmp_path):
    """The acceptance run: stands up, holds Table I's heights, ends in DAMPING then off."""
    r = deploy("--hw", "sim", "--policy", "policies/stand.pt", "--duration", "30", "--no-dashboard",
               "--report", str(tmp_path / "r.json"))
    rep = json.loads((tmp_path / "r.json").read_text())
    # Zero faults and overruns is the quiet-machine figure (benchmarks/bench_loop.py); on a loaded
    # machine only timing faults may appear, and the robot must still end damped and off.
    timing = ("loop overrun streak", "stale IMU", "missing motor replies")
    assert all(f["reason"].startswith(timing) for f in rep["faults"]), rep["faults"]
    assert r.returncode == (3 if rep["faults"] else 0), r.stdout + r.stderr
    assert rep["final_state"] == "DISABLED" and rep["transitions"][-1]["dst"] == "DISABLED"
    assert [t["dst"] for t in rep["transitions"]][:2] == ["DAMPING", "STAND_UP"]
    if not rep["faults"]:
        assert [t["dst"] for t in rep["transitions"]] == ["DAMPING", "STAND_UP", "POLICY", "DAMPING", "DISABLED"]
    # the robot stood under the policy, whatever came after: no early fault lets this pass unstood
    policy = next(t for t in rep["transitions"] if t["dst"] == "POLICY")
    h = rep["sim_truth_in_policy"]
    assert 0.52 <= h["roll_height_min_m"] and h["roll_height_max_m"] <= 0.66
    left = [t for t in rep["transitions"] if t["tick"] > policy["tick"]][0]
    assert left["tick"] - policy["tick"] >= 100, left  # at least 1 s of standing under the policy
    assert rep["ticks"] >= 3000
    assert rep["interface"] == "socketpair"  # the simulated robot answered from its own process
    assert rep["estimator"] == "linear_kf (own process)"
    # --policy-runtime auto: the fastest runtime that reproduces TorchScript, named in both places
    rt = rep["policy_runtime"]
    assert rt["requested"] == "auto" and rt["runtime"] in rt["candidates"]
    assert f"policy runtime {rt['runtime']} (auto" in r.stdout
    assert rep["host_cpu"]
    # the run held idle CPUs awake where the system lets it (root, as in CI), and let go after
    writable = os.access(CPU_LATENCY_DEVICE, os.W_OK)
    assert rep["cpu_latency_us"] == (0 if writable else None)
    assert ("CPU latency not held" in r.stderr) == (not writable)
    # the loop ran SCHED_FIFO unless the system refused it (then quietly: --rt was not given)
    refused = any("SCHED_FIFO" in w for w in rep["realtime_refused"])
    assert rep["scheduler"] == ("SCHED_OTHER" if refused else "SCHED_FIFO 80")
    assert rep["scheduler"] in r.stdout and "SCHED_FIFO" not in r.stderr
    # on two or more CPUs a SCHED_FIFO loop had the last one to itself
    cpus = os.sched_getaffinity(0)
    pinned = len(cpus) > 1 and not refused
    assert rep["loop_cpu"] == (max(cpus) if pinned else None)
    assert (f"CPU {rep['loop_cpu']}" in r.stdout) == pinned


# fault spec, expected reason prefix, ticks allowed from injection to DAMPING
FAULTS = [
    ("silent=RH_knee@3", "missing motor replies past budget: RH_knee", 12),  # sim's budget: 10 misses
    ("drop=0.97@3", "missing motor replies past budget", 15),
    ("drop=0.5@3", "missing motor replies past budget", 60),  # rarely 10 in a row: the window's share
    ("error=LF_hip:3@3", "motor error code: LF_hip=3", 2),
    ("imu-stale@3", "stale IMU", 8),  # sim's IMU stale limit: 50 ms
    ("tilt=70@3", "tilt", 3),
]


@pytest.mark.parametrize("fault, reason, budget", FAULTS, ids=[f[0] for f in FAULTS])
def test_injected_fault_reaches_damping(tmp_path, fault, reason, budget):
    log = tmp_path / "run.mcap"
    r = deploy("--hw", "sim", "--duration", "4.5", "--no-dashboard", "--stand-up-time", "1",
               "--sim-fault", fault, "--report", str(tmp_path / "r.json"), "--log", str(log))
    assert r.returncode == 3, r.stdout + r.stderr
    rep = json.loads((tmp_path / "r.json").read_text())
    injected = rep["injected_sim_faults"][0]["tick"]
    # the injected fault is detected and named within the budget (an unrelated earlier fault, e.g. a
    # loaded machine's overrun streak, may already have damped the robot: it must be damped by then)
    first = next(f for f in rep["faults"] if f["reason"].startswith(reason))
    assert 0 <= first["tick"] - injected <= budget, (first, injected, rep["faults"])
    to_damping = [t for t in rep["transitions"] if t["dst"] == "DAMPING" and t["reason"].startswith("fault")]
    assert to_damping[0]["tick"] <= first["tick"]
    assert rep["final_state"] == "DISABLED"
    # the log is complete and readable, and says the same
    d = read_log(log)
    assert d["summary"]["faults"] == rep["faults"]
    assert any(e["event"] == "fault" and e["reason"] == first["reason"] and e["kind"] == first["kind"]
               for e in d["events"])
    assert len(d["telemetry"]["t"]) == rep["ticks"]
    assert (tmp_path / "run.can.log").stat().st_size > 0


def test_nan_bundle_reaches_damping(tmp_path, nan_bundle):
    r = deploy("--hw", "sim", "--duration", "3", "--no-dashboard", "--stand-up-time", "1", "--no-estimator-process",
               "--policy", str(nan_bundle), "--report", str(tmp_path / "r.json"))
    assert r.returncode == 3
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["estimator"] == "linear_kf"  # inside the tick
    enter = next((t["tick"] for t in rep["transitions"] if t["dst"] == "POLICY"), None)
    if enter is None:
        pytest.skip(f"a timing fault before POLICY on a loaded machine: {rep['faults']}")
    nan = next(f for f in rep["faults"] if f["reason"] == "non-finite action from the policy")
    assert nan["tick"] - enter <= 1


def test_sigint_damps_then_switches_off(tmp_path):
    log = tmp_path / "run.mcap"
    p = subprocess.Popen([*DEPLOY, "--hw", "sim", "--no-dashboard", "--report", str(tmp_path / "r.json"),
                          "--log", str(log)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert "hound-deploy:" in p.stdout.readline()
    time.sleep(3.0)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=30)
    assert p.returncode in (0, 3), err  # 3: a timing fault on a loaded machine before the signal
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["stopped_by"] == "SIGINT" and rep["final_state"] == "DISABLED"
    assert rep["transitions"][-2]["dst"] == "DAMPING"
    if rep["faults"]:  # a loaded machine: the loop damped on a timing fault before the signal came
        # (or on the height estimate that late replies make run away: issue 21)
        timing = ("loop overrun streak", "stale IMU", "missing motor replies", "height outside")
        assert all(f["reason"].startswith(timing) for f in rep["faults"]), rep["faults"]
    else:
        assert rep["transitions"][-2]["reason"] == "stop: SIGINT"
    assert rep["transitions"][-1]["dst"] == "DISABLED"
    assert read_log(log)["summary"]["stopped_by"] == "SIGINT"


def test_mismatched_bundle(tmp_path):
    import torch

    from hound_deploy.stand import StandPolicy, stand_manifest

    d = stand_manifest().to_dict()
    d["joint_names"] = d["joint_names"][::-1]
    p = tmp_path / "mismatch.pt"
    torch.jit.save(torch.jit.script(StandPolicy(132)), str(p), _extra_files={"manifest.json": json.dumps(d)})
    r = deploy("--hw", "sim", "--policy", str(p), "--no-dashboard", "--duration", "1")
    assert r.returncode == 2 and "joint_names differ" in r.stderr


def test_help_lists_the_options():
    r = deploy("--help")
    for opt in ("--hw", "--interface", "--config", "--policy", "--command", "--command-file", "--duration",
                "--report", "--log", "--sim-fault", "--no-dashboard", "--dashboard-port"):
        assert opt in r.stdout


def test_silent_motors_are_a_start_up_failure(tmp_path):
    """Nobody answers on the channel: exit 4 (not 'bad input'), one line naming the motors, a
    report of what was sent and who answered, every bus closed (python-can's virtual bus)."""
    rep = tmp_path / "r.json"
    r = deploy("--hw", "nowhere0", "--interface", "virtual", "--start-timeout", "0.3", "--no-dashboard",
               "--no-estimator-process", "--duration", "1", "--report", str(rep))
    assert r.returncode == 4, r.stderr
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and "start-up failed: motors did not answer enter-motor-mode" in lines[0], r.stderr
    assert "RH_roll (id 1)" in lines[0] and "LF_knee (id 12)" in lines[0]
    assert "not properly shut down" not in r.stderr and "Traceback" not in r.stderr
    startup = json.loads(rep.read_text())["startup"]
    assert len(startup["silent"]) == 12 and startup["reply_ms"] == {} and startup["attempts"] >= 5
    assert startup["enter_motor_mode_frames"] == 12 * startup["attempts"]


def test_a_busy_dashboard_port_is_found_before_anything_starts():
    import socket

    with socket.create_server(("127.0.0.1", 0)) as busy:
        port = busy.getsockname()[1]
        r = deploy("--hw", "sim", "--dashboard-port", str(port), "--duration", "1")
    assert r.returncode == 2 and f"port {port} of 127.0.0.1" in r.stderr and "--dashboard-port" in r.stderr, r.stderr
    assert "hound-deploy: stand.pt on sim" not in r.stdout  # the loop never started


@pytest.mark.parametrize("flag, target, message", [
    ("--log", "policy", "is one of the run's inputs"),
    ("--log", "README.md", "exists and is not an earlier output"),
    ("--report", "README.md", "exists and is not an earlier output"),
    ("--report", "tests", "is a directory"),
    ("--log", "no/such/dir/run.mcap", "no directory"),
])
def test_output_paths_are_checked_before_anything_starts(tmp_path, flag, target, message):
    import shutil

    policy = tmp_path / "stand.pt"
    shutil.copy("policies/stand.pt", policy)
    path = str(policy) if target == "policy" else target
    before = policy.read_bytes()
    r = deploy("--hw", "sim", "--policy", str(policy), "--no-dashboard", "--duration", "1", flag, path)
    assert r.returncode == 2 and message in r.stderr, r.stderr
    assert len([x for x in r.stderr.splitlines() if x.strip()]) == 1
    assert policy.read_bytes() == before and open("README.md").read(8) == "# HOUND "


class SlowPolicy(torch.nn.Module):
    """A policy that takes ~0.1 s per call (zero actions): far past the drivers' 25 ms watchdog."""

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = torch.ones(256, 256)
        for _ in range(400):
            x = torch.tanh(x @ x * 1e-3)
        return torch.zeros(obs.size(0), 12) + 0.0 * x.sum()


def test_damping_frames_never_wait_for_a_slow_policy(tmp_path):
    """The slow policy overruns in STAND_UP and the supervisor damps; from then on each motor gets
    its damping frame every tick, well inside the 25 ms watchdog (the policy is not run)."""
    import can

    from hound_deploy.stand import stand_manifest

    slow = tmp_path / "slow.pt"
    torch.jit.save(torch.jit.script(SlowPolicy()), str(slow),
                   _extra_files={"manifest.json": json.dumps(stand_manifest().to_dict())})
    log = tmp_path / "run.mcap"
    r = deploy("--hw", "sim", "--policy", str(slow), "--duration", "6", "--no-dashboard", "--log", str(log),
               "--report", str(tmp_path / "r.json"), "--policy-runtime", "torchscript", timeout=180)
    rep = json.loads((tmp_path / "r.json").read_text())
    # its calls hold the loop so long that a fault damps the robot: a timing fault, or a joint-limit
    # approach of a stand-up that its slow ticks made jumpy (which comes first varies)
    assert r.returncode == 3 and rep["faults"], r.stderr
    damped_at = rep["faults"][0]["t"]  # damped from the first fault on (it may come before the stand-up)
    frames = [m for m in can.LogReader(str(log.with_suffix(".can.log")))
              if m.arbitration_id == 1 and not m.is_rx]
    t0 = time.time() - time.monotonic()  # the log's wall-clock stamps against the report's monotonic times
    sent = np.array([m.timestamp for m in frames]) - t0
    tele = read_log(log)["telemetry"]
    ticks = tele["t"][:, 0]
    window = ticks > damped_at + 0.2
    assert window.sum() > 100, window.sum()
    # damped, the policy is never called (it takes ~0.1 s a call) ...
    assert (tele["state"][window, 0] <= 1).all() and (tele["t_policy"][window, 0] < 0.01).all()
    # ... and every tick sends motor 1 its frame (a resend to a motor that missed a reply adds one), each
    # within its tick. How fast the ticks come is the host's business (a starved CI host ran the loop
    # at ~40 Hz): the frames follow the loop, not the policy.
    after = sent[sent > damped_at + 0.2]
    assert len(after) >= window.sum() - 2, (len(after), window.sum())
    lag = after[:, None] - ticks[window][None, :]
    first = np.where(lag >= 0, lag, np.inf).min(axis=0)[:-1]  # each tick to its first frame after it
    assert np.median(first) < 0.005 and (first < 0.025).mean() > 0.95, np.sort(first)[-10:]


@pytest.mark.parametrize("name", ["stand", "trot"])
def test_shipped_onnx_exports_act_as_their_bundles(name):
    from hound_deploy import bundle

    pt, ox = bundle.load(f"policies/{name}.pt"), bundle.load(f"policies/{name}.onnx", runtime="onnx")
    assert ox.manifest.to_dict() == pt.manifest.to_dict()
    obs = np.random.default_rng(0).normal(size=(64, pt.manifest.observation_size)).astype(np.float32)
    np.testing.assert_allclose(ox.act(obs), pt.act(obs), atol=1e-5)


def test_an_onnx_bundle_deploys_without_torch():
    """The robot's computer needs no torch for an ONNX export (and starts much faster)."""
    code = ("import sys; from hound_deploy.cli import deploy_main; "
            "rc = deploy_main(['--hw', 'sim', '--policy', 'policies/stand.onnx', '--duration', '1', '--no-dashboard']); "
            "print('torch imported:', 'torch' in sys.modules); sys.exit(rc)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "policy runtime onnx" in r.stdout and "torch imported: False" in r.stdout


def test_a_reply_deadline_beyond_the_control_period_is_refused(tmp_path):
    from hw.config import DEFAULT_CONFIG_PATH

    cfg = tmp_path / "slow.toml"
    cfg.write_text(DEFAULT_CONFIG_PATH.read_text().replace("reply_timeout = 0.002", "reply_timeout = 0.02"))
    r = deploy("--hw", "vcan0", "--config", str(cfg), "--no-dashboard", "--duration", "1")
    assert r.returncode == 2 and "not shorter than the policy's 0.01 s control period" in r.stderr, r.stderr


def test_gains_the_frames_cannot_carry_are_said_once_at_load(tmp_path):
    from hound_deploy.stand import StandPolicy, stand_manifest

    d = stand_manifest().to_dict()
    d["kp"] = [900.0] + d["kp"][1:]
    p = tmp_path / "stiff.pt"
    torch.jit.save(torch.jit.script(StandPolicy(132)), str(p), _extra_files={"manifest.json": json.dumps(d)})
    r = deploy("--hw", "sim", "--policy", str(p), "--no-dashboard", "--duration", "1", "--report", str(tmp_path / "r.json"))
    warned = [x for x in r.stderr.splitlines() if "beyond the frame's" in x]
    assert len(warned) == 1 and "RH_roll kp 900" in warned[0] and "the drivers get 500" in warned[0], r.stderr
    assert json.loads((tmp_path / "r.json").read_text())["contract"]["warnings"] == [warned[0].split("warning: ")[1]]


def test_ctrl_c_during_start_up_is_one_line_and_stops_everything(tmp_path):
    """SIGINT while the simulated robot and the estimator's process start: one line, exit 4, no
    helper process left behind, the log closed (readable)."""
    log = tmp_path / "run.mcap"
    p = subprocess.Popen([*DEPLOY, "--hw", "sim", "--duration", "30", "--no-dashboard", "--log", str(log)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(1.0)  # in the imports or the helpers' start-up
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    lines = [x for x in err.splitlines() if x.strip()]
    if "hound-deploy: stand.pt on sim" in out:  # a fast machine was already running: a clean stop
        assert p.returncode in (0, 3), err
    else:
        assert p.returncode == 4 and len(lines) == 1 and "interrupted during start-up" in lines[0], err
    assert "Traceback" not in err
    time.sleep(1.0)
    left = subprocess.run(["pgrep", "-f", "sim2sim.sim_process|hound_deploy.estimation.process"],
                          capture_output=True, text=True).stdout.split()
    assert not left, left
