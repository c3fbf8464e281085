"""``SocketPairBus``: a python-can bus between two processes of one host.

One end of an AF_UNIX seqpacket socket pair: what one end sends, the other receives, frame by
frame, in order (a point-to-point CAN link: no arbitration, no own messages). Frames carry the
sender's ``time.time()`` as their timestamp, as python-can's virtual bus stamps them. Error
frames travel like data frames (a simulated bus-off reaches the host as on a virtual bus). A
closed peer is a broken bus: ``recv`` and ``send`` raise ``can.CanOperationError``.

    host, robot = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    bus = SocketPairBus("hound-sim", sock=host)          # this process
    # the other process: SocketPairBus("hound-sim", fd=<robot's descriptor, inherited>)

``sim2sim.sim_process`` runs the simulated HOUND on such a link in a process of its own.
"""

from __future__ import annotations

import select
import socket
import struct
import time

import can

_FRAME = struct.Struct("<dIBB8s")
"""timestamp [s, time.time()], arbitration id, dlc, flags, data (padded to 8 bytes)."""
_EXTENDED, _REMOTE, _ERROR = 1, 2, 4


def _pack(msg: can.Message) -> bytes:
    if msg.is_fd:
        raise can.CanOperationError("SocketPairBus carries classic CAN frames only, not CAN FD")
    flags = (_EXTENDED if msg.is_extended_id else 0) | (_REMOTE if msg.is_remote_frame else 0) \
        | (_ERROR if msg.is_error_frame else 0)
    return _FRAME.pack(time.time(), msg.arbitration_id, msg.dlc, flags, bytes(msg.data))


def _unpack(raw: bytes, channel: str) -> can.Message:
    try:
        stamp, aid, dlc, flags, data = _FRAME.unpack(raw)
    except struct.error:
        raise can.CanOperationError(f"{channel}: malformed frame of {len(raw)} bytes on the socket pair") from None
    return can.Message(timestamp=stamp, arbitration_id=aid, is_extended_id=bool(flags & _EXTENDED),
                       is_remote_frame=bool(flags & _REMOTE), is_error_frame=bool(flags & _ERROR),
                       dlc=dlc, data=b"" if flags & _REMOTE else data[:min(dlc, 8)], channel=channel, is_rx=True, check=False)


class SocketPairBus(can.BusABC):
    """One end of a socket-pair CAN link (see the module)."""

    def __init__(self, channel: str = "socketpair", sock: socket.socket | None = None, fd: int | None = None,
                 **kwargs) -> None:
        """``sock``: this end of the pair; or ``fd``: its file descriptor (inherited by this process)."""
        if (sock is None) == (fd is None):
            raise can.CanInitializationError("SocketPairBus needs exactly one of sock= and fd=")
        try:
            self.socket = sock if sock is not None else socket.socket(fileno=fd)
        except OSError as e:
            raise can.CanInitializationError(f"{channel}: descriptor {fd} is not a socket ({e})") from None
        if self.socket.family != socket.AF_UNIX or self.socket.type != socket.SOCK_SEQPACKET:
            raise can.CanInitializationError(f"{channel}: not an AF_UNIX seqpacket socket")
        self.channel = channel
        self.channel_info = f"socket pair {channel}"
        super().__init__(channel=channel, **kwargs)

    def fileno(self) -> int:
        return self.socket.fileno()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send one frame; waits up to ``timeout`` [s] (None: as long as it takes) while the
        peer's receive buffer is full."""
        if self._is_shutdown:
            raise can.CanOperationError(f"{self.channel}: the bus is shut down")
        raw = _pack(msg)
        try:
            if timeout is not None and not select.select([], [self.socket], [], max(timeout, 0.0))[1]:
                raise can.CanOperationError(f"{self.channel}: transmit buffer full (the peer does not read)")
            self.socket.send(raw)
        except OSError as e:  # a closed peer: EPIPE / ECONNRESET
            raise can.CanOperationError(f"{self.channel}: the other end is gone ({e})") from None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        try:
            if timeout is not None and not select.select([self.socket], [], [], max(timeout, 0.0))[0]:
                return None, False
            raw = self.socket.recv(64)
        except OSError as e:
            raise can.CanOperationError(f"{self.channel}: receive failed ({e})") from None
        if not raw:
            raise can.CanOperationError(f"{self.channel}: the other end closed the link")
        return _unpack(raw, self.channel), False

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        super().shutdown()
        self.socket.close()


def socket_pair() -> tuple[socket.socket, socket.socket]:
    """A connected AF_UNIX seqpacket socket pair for a ``SocketPairBus`` at each end."""
    return socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
