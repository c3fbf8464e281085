"""hw.socketpair_bus: the point-to-point CAN link between two processes (``--hw sim``'s)."""

import os
import socket
import subprocess
import sys
import time

import can
import pytest

from hw.socketpair_bus import SocketPairBus, socket_pair


@pytest.fixture
def link():
    a, b = socket_pair()
    ends = SocketPairBus("a", sock=a), SocketPairBus("b", sock=b)
    yield ends
    for e in ends:
        e.shutdown()


def test_frames_arrive_in_order_as_sent(link):
    a, b = link
    sent = [can.Message(arbitration_id=0x001, data=bytes(range(8)), is_extended_id=False),
            can.Message(arbitration_id=0x18FF0001, data=b"\x01\x02\x03", is_extended_id=True),
            can.Message(arbitration_id=0x002, is_remote_frame=True, dlc=4, is_extended_id=False),
            can.Message(arbitration_id=0x004, is_error_frame=True, is_extended_id=False),
            can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False)]
    t0 = time.time()
    for m in sent:
        a.send(m)
    got = [b.recv(timeout=1.0) for _ in sent]
    for s, g in zip(sent, got):
        assert g.equals(s, timestamp_delta=None, check_channel=False, check_direction=False), (s, g)
        assert t0 <= g.timestamp <= time.time() and g.channel == "b" and g.is_rx
    b.send(sent[0])  # and back
    assert a.recv(timeout=1.0).data == sent[0].data
    assert b.recv(timeout=0.0) is None and b.recv(timeout=0.01) is None  # nothing of its own comes back


def test_a_closed_peer_is_a_broken_bus(link):
    a, b = link
    b.shutdown()
    with pytest.raises(can.CanOperationError, match="closed the link"):
        a.recv(timeout=0.1)
    with pytest.raises(can.CanOperationError, match="gone"):
        a.send(can.Message(arbitration_id=1, data=b"", is_extended_id=False))
    with pytest.raises(can.CanOperationError, match="shut down"):
        b.send(can.Message(arbitration_id=1, data=b"", is_extended_id=False))


def test_a_full_link_times_out_instead_of_blocking(link):
    a, _ = link
    msg = can.Message(arbitration_id=1, data=bytes(8), is_extended_id=False)
    with pytest.raises(can.CanOperationError, match="transmit buffer full"):
        for _ in range(1_000_000):  # the peer never reads
            a.send(msg, timeout=0.0)


def test_can_fd_and_bad_descriptors_are_refused(link):
    a, _ = link
    with pytest.raises(can.CanOperationError, match="CAN FD"):
        a.send(can.Message(arbitration_id=1, data=bytes(12), is_fd=True, is_extended_id=False))
    with pytest.raises(can.CanInitializationError, match="exactly one"):
        SocketPairBus("x")
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        with pytest.raises(can.CanInitializationError, match="seqpacket"):
            SocketPairBus("x", sock=s)
    r, w = os.pipe()
    try:
        with pytest.raises(can.CanInitializationError, match="not a socket"):
            SocketPairBus("x", fd=r)
    finally:
        os.close(r)
        os.close(w)


def test_a_frame_crosses_to_another_process():
    here, there = socket_pair()
    child = subprocess.Popen(
        [sys.executable, "-c", "import sys; from hw.socketpair_bus import SocketPairBus; "
         "b = SocketPairBus('robot', fd=int(sys.argv[1])); m = b.recv(timeout=10); "
         "m.data[0] += 1; b.send(m); b.shutdown()", str(there.fileno())], pass_fds=[there.fileno()])
    there.close()
    bus = SocketPairBus("host", sock=here)
    try:
        bus.send(can.Message(arbitration_id=0x141, data=b"\x07\x00", is_extended_id=False))
        reply = bus.recv(timeout=20)
        assert reply is not None and reply.arbitration_id == 0x141 and bytes(reply.data) == b"\x08\x00"
        assert child.wait(timeout=20) == 0
    finally:
        bus.shutdown()
