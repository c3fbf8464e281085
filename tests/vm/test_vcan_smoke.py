"""Smoke tests against a real SocketCAN interface (vcan).

Skipped unless the environment variable ``HOUND_VCAN`` names a network
interface that exists (``/sys/class/net/$HOUND_VCAN``).  On a machine whose
kernel has no CAN support, run them inside a small VM::

    bash .ci/vcan_vm.sh -- python3 -m pytest tests/vm -q -rs

which boots a Debian kernel, creates ``vcan0`` and sets ``HOUND_VCAN=vcan0``.

Only python-can and the standard library are imported (the VM runs under
software emulation: keep these light).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest

IFACE = os.environ.get("HOUND_VCAN", "").strip()

pytestmark = [pytest.mark.socketcan, pytest.mark.skipif(
    not IFACE or not Path("/sys/class/net", IFACE).exists(),
    reason=(
        f"HOUND_VCAN={IFACE!r} does not name an existing network interface "
        "(run via .ci/vcan_vm.sh to get a real vcan0)"
    ),
)]

can = pytest.importorskip("can")


def _bus():
    return can.Bus(interface="socketcan", channel=IFACE)


def _drain(bus) -> None:
    while bus.recv(timeout=0) is not None:
        pass


def _recv_matching(bus, arbitration_id: int, timeout: float = 1.0):
    """Receive until a frame with ``arbitration_id`` arrives or ``timeout`` passes."""
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        msg = bus.recv(timeout=left)
        if msg is not None and msg.arbitration_id == arbitration_id:
            return msg


def test_send_receive_standard_frame():
    tx, rx = _bus(), _bus()
    try:
        _drain(rx)
        sent = can.Message(
            arbitration_id=0x123,
            is_extended_id=False,
            data=bytes([0xDE, 0xAD, 0xBE, 0xEF, 0x01, 0x02, 0x03, 0x04]),
        )
        tx.send(sent, timeout=1.0)
        got = _recv_matching(rx, 0x123, timeout=1.0)
        assert got is not None, "no frame received on the second bus within 1 s"
        assert got.arbitration_id == 0x123
        assert not got.is_extended_id
        assert got.dlc == 8
        assert bytes(got.data) == bytes(sent.data)
        assert got.channel == IFACE
    finally:
        tx.shutdown()
        rx.shutdown()


def _wait_for_text(path: Path, text: str, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text(errors="replace"):
            return True
        time.sleep(0.05)
    return False


@pytest.mark.skipif(shutil.which("candump") is None, reason="candump (can-utils) not installed")
def test_candump_log_roundtrip(tmp_path: Path):
    log = tmp_path / "candump.log"
    frames = [
        can.Message(arbitration_id=0x100 + i, is_extended_id=False,
                    data=bytes((i + k) & 0xFF for k in range(8)))
        for i in range(5)
    ]
    probe_id = 0x7FF
    cmd = ["candump", "-L", IFACE]
    if shutil.which("stdbuf"):
        cmd = ["stdbuf", "-oL"] + cmd  # line-buffer candump's stdout into the file
    bus = _bus()
    with open(log, "wb") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.PIPE)
    try:
        # candump gives no readiness signal: send a probe frame until it is logged.
        deadline = time.monotonic() + 10.0
        while True:
            bus.send(can.Message(arbitration_id=probe_id, is_extended_id=False, data=b"\x00"),
                     timeout=1.0)
            if _wait_for_text(log, f"{probe_id:03X}#", 0.2):
                break
            assert proc.poll() is None, f"candump exited early: {proc.stderr.read()!r}"
            assert time.monotonic() < deadline, "candump never logged the probe frame"
        for msg in frames:
            bus.send(msg, timeout=1.0)
        assert _wait_for_text(log, f"{frames[-1].arbitration_id:03X}#", 5.0), log.read_text()
    finally:
        bus.shutdown()
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()

    ours = {m.arbitration_id for m in frames}  # other traffic on the interface is not ours to check
    read = [m for m in can.LogReader(str(log)) if m.arbitration_id in ours]
    assert [m.arbitration_id for m in read] == [m.arbitration_id for m in frames], log.read_text()
    for got, want in zip(read, frames):
        assert not got.is_extended_id
        assert bytes(got.data) == bytes(want.data)
        assert got.channel == IFACE
