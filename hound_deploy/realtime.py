"""Real-time settings for the loop: SCHED_FIFO, mlockall, CPU affinity, and a CPU wake-up
latency hold.

Each is tried on request; what the system refuses comes back as a warning string for the caller
to print or record (the loop still runs, with more jitter)."""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import struct
import threading

from hound_deploy.errors import HoundInputError

MCL_CURRENT, MCL_FUTURE = 1, 2
LOOP_PRIORITY = 80
"""SCHED_FIFO priority of ``hound-deploy``'s loop; its helpers and a simulated robot run below it."""
CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"


def configure(fifo_priority: int | None = None, lock_memory: bool = False) -> list[str]:
    """Apply what was asked to the calling thread/process; return warnings for what failed. CPU
    pinning is ``LoopCpu``'s (it also moves the process's other threads off the loop's CPU)."""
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
    return warnings


def parse_cpu(text: str) -> int | str | None:
    """``--cpu`` text: a CPU number, ``auto`` or ``off`` (None); ValueError otherwise."""
    if text in ("auto", "off"):
        return None if text == "off" else text
    if not text.isdigit():
        raise HoundInputError(f"--cpu must be a CPU number, 'auto' or 'off', got {text!r}")
    return int(text)


class LoopCpu:
    """A CPU of the loop's own while held: the calling thread (the loop) is pinned to ``cpu`` and
    every other thread of the process (log writer, dashboard bridge, the simulated robot, library
    threads) moved to the remaining CPUs, the usual set-up of a control core (with ``isolcpus``
    the kernel keeps other processes off it too). On the 2-core CI VM with ``--hw sim`` the gain
    is within the noise (compute p99 1.59 vs 1.62 ms, means of 6 paired 15–20 s runs,
    2026-12-13): the host evicts the caches between ticks whatever runs in the guest
    (``benchmarks/bench_coldcache.py``).

    ``"auto"``: the last allowed CPU when there are at least two and the loop runs SCHED_FIFO (a
    normal-priority loop pinned to one CPU would wait behind whatever else runs there), else none;
    None: none. Hold it once the process's threads have started (threads the loop starts later
    share its CPU); ``release()`` gives every thread its CPUs back. ``cpu`` is the loop's CPU
    (None: not pinned), ``warning`` why not, if one was asked for."""

    def __init__(self, cpu: int | str | None = "auto", processes: tuple[int, ...] = ()) -> None:
        """``processes``: ids of other processes (e.g. the simulated robot's) whose threads also
        keep off the loop's CPU."""
        self.cpu: int | None = None
        self.warning: str | None = None
        self._saved: dict[int, set[int]] = {}  # thread id -> its CPUs before
        if cpu is None:
            return
        allowed = os.sched_getaffinity(0)
        if cpu == "auto":
            if len(allowed) < 2 or not _is_fifo():
                return
            cpu = max(allowed)
        if cpu not in allowed:
            self.warning = f"CPU {cpu} is not one this process may use ({sorted(allowed)}); the loop is not pinned"
            return
        me = threading.get_native_id()
        tids = [int(t) for t in os.listdir("/proc/self/task")]
        for pid in processes:
            try:
                tids += [int(t) for t in os.listdir(f"/proc/{pid}/task")]
            except OSError:  # that process has ended
                pass
        for tid in tids:
            target = {cpu} if tid == me else (allowed - {cpu} or allowed)
            try:
                before = os.sched_getaffinity(tid)
                os.sched_setaffinity(tid, target)
            except OSError as e:  # another thread has just ended; the loop's own failure is reported
                if tid == me:
                    self.release()
                    self.warning = f"CPU affinity {cpu} not set ({e})"
                    return
                continue
            self._saved[tid] = before
        self.cpu = cpu

    def release(self) -> None:
        for tid, cpus in self._saved.items():
            try:
                os.sched_setaffinity(tid, cpus)
            except OSError:  # that thread has ended
                pass
        self._saved = {}
        self.cpu = None

    def __enter__(self) -> "LoopCpu":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def cpu_model() -> str:
    """The host's CPU model (``/proc/cpuinfo``'s model name, as ``lscpu`` prints it): timing
    figures move with it, so every benchmark and report names it."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


def scheduler_name() -> str:
    """The calling thread's scheduling policy, e.g. ``SCHED_FIFO 80`` or ``SCHED_OTHER``."""
    try:
        policy = os.sched_getscheduler(0)
    except (OSError, AttributeError):
        return "unknown scheduler"
    if policy in (os.SCHED_FIFO, os.SCHED_RR):
        return f"{'SCHED_FIFO' if policy == os.SCHED_FIFO else 'SCHED_RR'} {os.sched_getparam(0).sched_priority}"
    return {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_BATCH: "SCHED_BATCH", os.SCHED_IDLE: "SCHED_IDLE"}.get(
        policy, f"policy {policy}")


def _is_fifo() -> bool:
    try:
        return os.sched_getscheduler(0) == os.SCHED_FIFO
    except (OSError, AttributeError):
        return False


def below_creator(levels: int) -> None:
    """For a thread that inherited SCHED_FIFO priority P from the thread that started it: run at
    FIFO P − ``levels`` (at least 1), so it is never delayed by normal-priority work (on kernels
    that preempt normal tasks only at the scheduler tick, a wake-up behind one waits up to a tick)
    yet never delays its creator. A thread that inherited the default scheduler keeps it."""
    try:
        if _is_fifo():
            _fifo_below(os.sched_getparam(0).sched_priority, levels)
    except (OSError, AttributeError):
        pass


def _fifo_below(priority: int, levels: int) -> None:
    """The calling thread to SCHED_FIFO ``priority`` − ``levels`` (at least 1); silently nothing
    where that is refused."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(max(1, priority - levels)))
    except OSError:
        pass


def start_in_background(levels: int):
    """For a helper process that inherited SCHED_FIFO P from the loop that started it: run its
    start-up (imports, set-up) at normal priority, so that it delays nobody else's start-up (a
    dashboard, a simulated robot), and return a function that puts it at FIFO P − ``levels`` (at
    least 1, ``below_creator``'s place) once it is ready. A process that inherited the default
    scheduler keeps it, and the function does nothing."""
    inherited = os.sched_getparam(0).sched_priority if _is_fifo() else None
    if inherited is not None:
        normal_priority()

    def ready() -> None:
        if inherited is not None:
            _fifo_below(inherited, levels)

    return ready


def normal_priority() -> None:
    """Put the calling thread back on the default scheduler (threads inherit SCHED_FIFO from the
    thread that started them); silently nothing where that is not possible."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass


class CpuLatencyHold:
    """Hold the kernel's PM QoS CPU latency limit (``/dev/cpu_dma_latency``) at ``limit_us`` µs
    while open, as cyclictest and real-time robot computers do.

    With 0, idle CPUs poll instead of entering sleep states, so a sleeping loop is woken without
    the idle-exit delay; under a hypervisor that is the delay of rescheduling a halted vCPU
    (measured on the 2-core CI VM: wake-up lateness max 5.5–27 ms without, 0.4–2.4 ms with; see
    ``benchmarks/bench_wakeup.py --qos``). The cost is idle CPUs kept busy. The kernel drops the
    request when the file is closed (``close()``, or the process ending): nothing outlives the
    run. ``warning`` says why it is not held (e.g. not permitted), else None."""

    def __init__(self, limit_us: int = 0, path: str = CPU_LATENCY_DEVICE) -> None:
        if limit_us < 0:
            raise HoundInputError(f"CPU latency limit must be >= 0 µs, got {limit_us}")
        self.limit_us = limit_us
        self.warning: str | None = None
        self._fd: int | None = None
        fd = None
        try:
            fd = os.open(path, os.O_WRONLY)
            os.write(fd, struct.pack("i", limit_us))
        except OSError as e:
            if fd is not None:
                os.close(fd)
            self.warning = f"CPU latency not held at {limit_us} µs ({path}: {e.strerror}); wake-ups may come late"
            return
        self._fd = fd

    @property
    def held(self) -> bool:
        return self._fd is not None

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "CpuLatencyHold":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def cpu_latency_limit_us(path: str = CPU_LATENCY_DEVICE) -> int | None:
    """The kernel's current CPU latency limit [µs] (the strictest request held), or None."""
    try:
        with open(path, "rb") as f:
            return struct.unpack("i", f.read(4))[0]
    except (OSError, struct.error):
        return None
