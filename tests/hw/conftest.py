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
# SocketCAN runs a longer reply deadline and tick period (same counts, same assertions).
TIMING = {"virtual": {"reply_timeout": 0.005, "period": 0.01, "imu_stale": 0.02, "sim_rt": 1.0},
          "socketcan": {"reply_timeout": float(os.environ.get("HOUND_CAN_TIMEOUT", "0.04")),
                        "period": float(os.environ.get("HOUND_CAN_PERIOD", "0.1")),
                        "imu_stale": float(os.environ.get("HOUND_CAN_IMU_STALE", "0.3")),
                        "sim_rt": float(os.environ.get("HOUND_SIM_RT", "0.2"))}}


def make_config(interface: str, channel: str):
    """The shipped config on one channel, with this interface's timing."""
    import dataclasses

    from hw.config import load_config

    cfg = load_config().with_channels([channel], interface)
    t = TIMING[interface]
    return dataclasses.replace(cfg, reply_timeout=t["reply_timeout"],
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
