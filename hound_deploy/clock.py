"""Clocks for the control loop: robot time on the robot, a simulated clock in lockstep.

The loop asks ``sleep_until(deadline)`` with absolute deadlines (k · period from the start),
so compute time never accumulates into drift. ``WallClock`` sleeps until ``spin`` seconds
before the deadline and busy-waits the rest (sleep wake-up jitter is ~0.1 ms on Linux).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod

from hound_deploy import timebase


class Clock(ABC):
    realtime = True
    """Ticks keep wall-clock deadlines: the loop then holds the garbage collector and shortens the
    interpreter's switch interval while it runs (a simulated clock needs neither)."""

    @abstractmethod
    def now(self) -> float:
        """Seconds on this clock's monotonic time line."""

    @abstractmethod
    def sleep_until(self, deadline: float) -> None:
        """Return at (or just after) ``deadline``; immediately if it has passed."""


class WallClock(Clock):
    """Robot time (``timebase.now``: the monotonic clock, slowed for a simulated robot on a slow
    machine) with sleep-then-spin waits; ``spin`` [s of wall time]."""

    def __init__(self, spin: float = 0.0003) -> None:
        self.spin = spin

    def now(self) -> float:
        return timebase.now()

    def sleep_until(self, deadline: float) -> None:
        remaining = timebase.wall(deadline - self.now())
        if remaining > self.spin:
            time.sleep(remaining - self.spin)
        while self.now() < deadline:
            pass


class SimClock(Clock):
    """Simulated time, advanced by whoever steps the physics (``advance``); sleeping is free."""

    realtime = False

    def __init__(self, start: float = 0.0) -> None:
        self.t = start

    def now(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += dt

    def sleep_until(self, deadline: float) -> None:
        self.t = max(self.t, deadline)
