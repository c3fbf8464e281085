"""One bus suite, parametrised by interface (python-can's own pattern): ``virtual`` always,
``socketcan`` when ``HOUND_VCAN`` names an existing interface (the CI VM sets it to vcan0)."""

import os
import uuid
from pathlib import Path

import pytest

VCAN = os.environ.get("HOUND_VCAN", "")
HAS_VCAN = bool(VCAN) and Path(f"/sys/class/net/{VCAN}").exists()
needs_vcan = pytest.mark.skipif(not HAS_VCAN, reason="no SocketCAN interface (set HOUND_VCAN=vcan0; CI runs this in a VM)")


# Under the CI VM's software emulation everything runs several times slower: give the real
# SocketCAN runs a longer reply deadline and tick period (same counts, same assertions). The
# virtual runs share this process's interpreter lock with the simulated drivers' threads: on a
# slow or loaded host their replies come 5-10 ms late now and then, so the deadline is 12 ms and
# the period 20 ms (inside the drivers' 25 ms watchdog); the tests count events, not the clock.
# The SocketCAN runs' simulated robot runs at sim_rt of real time: one 150 ms period is then 15 ms
# of its time, inside the watchdog too (at 0.2 it was 30 ms: the motors went limp between commands
# whenever its physics kept up).
TIMING = {"virtual": {"reply_timeout": 0.012, "period": 0.02, "imu_stale": 0.04, "sim_rt": 1.0, "probe_every": 12},
          "socketcan": {"reply_timeout": float(os.environ.get("HOUND_CAN_TIMEOUT", "0.08")),
                        "period": float(os.environ.get("HOUND_CAN_PERIOD", "0.15")),
                        "imu_stale": float(os.environ.get("HOUND_CAN_IMU_STALE", "0.3")),
                        "sim_rt": float(os.environ.get("HOUND_SIM_RT", "0.1")), "probe_every": 0}}


EMULATED_MISS_SHARE = 0.75
"""Share of replies that may miss even the VM's roomy deadline under its software emulation on a
slow host (25-57 % seen on 2026-12-17; they are counted, as on a real bus). What the SocketCAN
runs check is the kernel path: frames, ids, codecs, capture; the timing is the virtual runs'."""


def make_config(interface: str, channel: str):
    """The shipped config on one channel, with this interface's timing."""
    import dataclasses

    from hw.config import load_config

    cfg = load_config().with_channels([channel], interface)
    t = TIMING[interface]
    # the probes judge replies by their timing, which the emulated VM's stalls make meaningless (its
    # runs check the kernel path): they run on the virtual interface, as every timing test does
    # (and the emulated VM misses a share of replies that the shipped window budget would call stale)
    share = EMULATED_MISS_SHARE if interface == "socketcan" else cfg.miss_share
    return dataclasses.replace(cfg, reply_timeout=t["reply_timeout"], probe_every=t["probe_every"], miss_share=share,
                               imu=dataclasses.replace(cfg.imu, stale_after=t["imu_stale"]))


def eventually(predicate, timeout: float = 3.0) -> bool:
    """Poll until predicate() holds (simulated time runs slower than wall time in the VM)."""
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


@pytest.fixture(params=["virtual", pytest.param("socketcan", marks=[needs_vcan, pytest.mark.socketcan])])
def can_channel(request):
    """(interface, channel) for one test: a fresh virtual channel, or the real vcan."""
    if request.param == "virtual":
        return "virtual", f"test-{uuid.uuid4().hex[:8]}"
    return "socketcan", VCAN


class LocalSim:
    """The simulated HOUND in this process (python-can virtual buses are in-process only)."""

    def __init__(self, cfg, reply_bytes: int = 8) -> None:
        from sim2sim.bus_robot import SimulatedHound

        self.sim = SimulatedHound(cfg, fixed_base=True, reply_bytes=reply_bytes,
                                  realtime_factor=TIMING[cfg.interface]["sim_rt"]).start()

    def apply(self, spec: str) -> None:
        self.sim.apply_fault(spec)

    def status(self) -> dict:
        ph = self.sim.physics
        with ph.lock:
            return {"enabled": ph.enabled.copy(), "setpoint": ph.setpoint.copy(), "motor_tau": ph.motor_tau.copy(),
                    "q": ph.joint_positions(), "commands_received": self.sim.commands_received}

    def close(self) -> None:
        self.sim.stop()


class RemoteSim:
    """``hound-sim-robot --control`` as its own process on a real SocketCAN interface.

    Starting it costs ~20 s under the CI VM's emulation, so one process serves every test:
    ``close()`` clears its faults instead of ending it."""

    _shared: "RemoteSim | None" = None

    @classmethod
    def get(cls, cfg, reply_bytes: int = 8) -> "RemoteSim":
        if cls._shared is None or cls._shared.p.poll() is not None:
            cls._shared = cls(cfg)
        cls._shared._ask(f"reply-bytes {reply_bytes}")
        return cls._shared

    def __init__(self, cfg) -> None:
        import shutil
        import subprocess

        exe = shutil.which("hound-sim-robot")
        assert exe, "hound-sim-robot is not installed (pip install -e .)"
        self.p = subprocess.Popen([exe, "--can", cfg.buses[0].channel, "--interface", cfg.interface, "--fixed-base",
                                   "--control",
                                   "--realtime-factor", str(TIMING[cfg.interface]["sim_rt"])],
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self._wait("serving")

    def _wait(self, text: str) -> str:
        while True:
            line = self.p.stdout.readline()
            if not line:
                raise AssertionError(f"hound-sim-robot exited before printing {text!r}")
            if text in line:
                return line

    def _ask(self, line: str) -> str:
        self.p.stdin.write(line + "\n")
        self.p.stdin.flush()
        return self._wait("control: ")[len("control: "):].strip()

    def apply(self, spec: str) -> None:
        answer = self._ask(f"fault {spec}")
        assert answer == "ok", answer

    def status(self) -> dict:
        import json

        import numpy as np

        d = json.loads(self._ask("status"))
        return {k: np.array(v) if isinstance(v, list) else v for k, v in d.items()}

    def close(self) -> None:
        """Leave it running for the next test, without faults and with 8-byte replies."""
        self.apply("clear")
        self._ask("reply-bytes 8")

    def quit(self) -> None:
        try:
            self.p.stdin.write("quit\n")
            self.p.stdin.close()
        except BrokenPipeError:
            pass
        self.p.wait(timeout=60)


def start_sim(cfg, reply_bytes: int = 8):
    """A simulated HOUND on cfg's bus: in-process on virtual, its own (shared) process on SocketCAN."""
    if cfg.interface == "virtual":
        return LocalSim(cfg, reply_bytes)
    return RemoteSim.get(cfg, reply_bytes)


@pytest.fixture(scope="package", autouse=True)
def _end_remote_sim():
    """The shared simulated robot ends with this package's tests (its IMU frames would disturb others)."""
    yield
    if RemoteSim._shared is not None:
        RemoteSim._shared.quit()
