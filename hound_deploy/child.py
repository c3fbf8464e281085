"""Helper processes of the loop (the state estimator's, the simulated robot's): what they share.

- ``start_child``: start ``python -m ...`` with inherited descriptors and wait for its first
  message on a seqpacket socket (JSON: ``{"ready": true}`` or ``{"error": ...}``); or the two
  halves, ``spawn_child`` then ``await_child``, with other start-up work between them;
- ``end_child``: a bounded wait for it to end (it ends when its socket closes), then kill;
- ``SharedRecord``: a fixed-size float64 record in shared memory (a memfd the child inherits),
  one writer, readers that never block it: a sequence counter, odd while a write is in progress
  (a seqlock).
"""

from __future__ import annotations

import json
import mmap
import os
import socket
import subprocess

import numpy as np

from hound_deploy.errors import HoundInitError

START_TIMEOUT_S = 60.0
"""Default wait [s] for a helper process's ready message (``hound-deploy --start-timeout``)."""
END_TIMEOUT_S = 5.0


class ChildError(HoundInitError):
    """A helper process did not start (the message says why)."""


def start_child(cmd: list[str], pass_fds: list[int], sock: socket.socket, what: str,
                timeout: float = START_TIMEOUT_S, way_out: str = "") -> subprocess.Popen:
    """``spawn_child`` then ``await_child``: the child, ready."""
    return await_child(spawn_child(cmd, pass_fds, what), sock, what, timeout, way_out)


def spawn_child(cmd: list[str], pass_fds: list[int], what: str) -> subprocess.Popen:
    """Start ``cmd`` with ``pass_fds`` inherited; ``ChildError`` naming ``what`` if it cannot start."""
    try:
        return subprocess.Popen(cmd, pass_fds=pass_fds, stdin=subprocess.DEVNULL)
    except OSError as e:
        raise ChildError(f"{what} did not start: {e}") from None


def await_child(proc: subprocess.Popen, sock: socket.socket, what: str, timeout: float = START_TIMEOUT_S,
                way_out: str = "") -> subprocess.Popen:
    """Wait up to ``timeout`` [s] for the child's first message on ``sock``; unless it is ready,
    end it and raise ``ChildError`` naming ``what`` and the child's reason (a timeout's message
    ends with ``way_out``: what the user can do)."""
    sock.settimeout(timeout)
    try:
        raw = sock.recv(65536)
        answer = json.loads(raw) if raw else {"error": f"its process exited with status {proc.wait()}"}
    except socket.timeout:
        answer = {"error": f"no answer within {timeout:g} s" + (f" ({way_out})" if way_out else "")}
    except (OSError, ValueError) as e:
        answer = {"error": f"no answer ({e})"}
    finally:
        sock.settimeout(None)
    if not answer.get("ready"):
        end_child(proc)
        raise ChildError(f"{what} did not start: {answer.get('error', 'no answer')}")
    return proc


def end_child(proc: subprocess.Popen, timeout: float = END_TIMEOUT_S) -> None:
    """Wait up to ``timeout`` [s] for the child to end (close its socket first), then kill it."""
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


class SharedRecord:
    """``size`` float64 values in shared memory under a sequence counter (see the module)."""

    def __init__(self, fd: int, size: int) -> None:
        self._map = mmap.mmap(fd, (size + 1) * 8)
        self.a = np.frombuffer(self._map, dtype=np.float64)

    @staticmethod
    def create(size: int) -> int:
        """A new zero-filled record of ``size`` values; returns its descriptor (inheritable)."""
        fd = os.memfd_create("hound-record", 0)
        os.ftruncate(fd, (size + 1) * 8)
        return fd

    @property
    def sequence(self) -> float:
        """Twice the number of writes completed (0: never written; odd: a write in progress)."""
        return float(self.a[0])

    def write(self, values: np.ndarray) -> None:
        a = self.a
        a[0] += 1.0
        a[1:] = values
        a[0] += 1.0

    def read(self) -> tuple[float, np.ndarray] | None:
        """(sequence, a copy of the values) of the last whole write; None before the first, or
        while a write never completes (its writer died in it)."""
        a = self.a
        for _ in range(1000):
            seq = a[0]
            values = a[1:].copy()
            if seq == a[0] and not seq % 2:
                return (seq, values) if seq else None
        return None

    def close(self) -> None:
        del self.a
        self._map.close()
