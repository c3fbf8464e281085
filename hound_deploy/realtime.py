"""Optional real-time settings for the loop thread: SCHED_FIFO, mlockall, CPU affinity.

Each is tried on request and, when the system refuses, reported as a clear warning (the loop
still runs, with more jitter)."""

from __future__ import annotations

import ctypes
import ctypes.util
import os

MCL_CURRENT, MCL_FUTURE = 1, 2


def configure(fifo_priority: int | None = None, lock_memory: bool = False, cpu: int | None = None) -> list[str]:
    """Apply what was asked to the calling thread/process; return warnings for what failed."""
    warnings = []
    if fifo_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo_priority))
        except (PermissionError, OSError, AttributeError) as e:
            warnings.append(f"SCHED_FIFO {fifo_priority} not permitted ({e}); running with the default scheduler")
    if lock_memory:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            warnings.append(f"mlockall failed ({os.strerror(ctypes.get_errno())}); pages may be swapped out")
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
        except (OSError, ValueError) as e:
            warnings.append(f"CPU affinity {cpu} not set ({e})")
    return warnings


def normal_priority() -> None:
    """Put the calling thread back on the default scheduler (threads inherit SCHED_FIFO from the
    thread that started them); silently nothing where that is not possible."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass
