"""Robot time: the one time line of the loop, its bus and the simulated robot.

On a robot, robot time is the host's monotonic clock. A simulated robot on a machine too slow
for the loop's 10 ms deadlines (an emulated VM, a loaded laptop) runs in slow motion instead:
robot time advances ``factor`` robot seconds per wall second (0 < factor ≤ 1), every period,
deadline and timeout is counted in robot time, and each wait lasts 1/factor as long on the
wall. The physics, the drivers' watchdog, the loop and the policy then see the timing of a
fast machine. The factor belongs to the process: set once at start-up, before any clock is read
(``set_factor``, from ``--realtime-factor`` or ``HOUND_REALTIME_FACTOR``); helper processes
inherit it through the environment. A real adapter is only ever driven at 1 (``hw.backend``).
"""

from __future__ import annotations

import math
import os
import time

from hound_deploy.errors import HoundInputError

ENV_VAR = "HOUND_REALTIME_FACTOR"
HEADROOM = 0.6
"""The share of a (stretched) control period the loop's compute may take in a suggested factor."""
_factor = 1.0


def factor() -> float:
    """Robot seconds per wall second (1 unless a simulated robot runs in slow motion)."""
    return _factor


def parse_factor(value: object, what: str = "--realtime-factor") -> float:
    """``value`` as a factor in (0, 1]; ``HoundInputError`` naming ``what`` otherwise."""
    try:
        f = float(value)
    except (TypeError, ValueError):
        f = math.nan
    if not 0 < f <= 1:
        raise HoundInputError(f"{what} must be a number in (0, 1] (robot seconds per wall second), got {value!r}")
    return f


def from_environment() -> float:
    """The factor ``HOUND_REALTIME_FACTOR`` asks for (1 when unset)."""
    raw = os.environ.get(ENV_VAR, "").strip()
    return parse_factor(raw, ENV_VAR) if raw else 1.0


def requested(value: object | None) -> float:
    """The factor a command line asks for: ``--realtime-factor``'s ``value``, else the environment's."""
    return from_environment() if value is None else parse_factor(value)


def set_factor(f: float) -> None:
    """Run this process (and the helpers it starts from now on) at ``f`` robot seconds per wall second."""
    global _factor
    _factor = parse_factor(f)
    if _factor == 1.0:
        os.environ.pop(ENV_VAR, None)
    else:
        os.environ[ENV_VAR] = repr(_factor)


def now() -> float:
    """Robot time [s] (the monotonic clock times the factor)."""
    return time.monotonic() * _factor


def wall(dt: float) -> float:
    """Wall seconds that ``dt`` robot seconds last."""
    return dt / _factor


def from_epoch(t: float) -> float:
    """Robot time of a ``time.time()`` stamp (python-can's frame timestamps)."""
    return (t + time.monotonic() - time.time()) * _factor


def sleep(dt: float) -> None:
    """Sleep ``dt`` robot seconds."""
    if dt > 0:
        time.sleep(dt / _factor)


def factor_for(compute_s: float, period: float) -> float:
    """The factor (rounded down to 0.01, at most 1) at which a tick of ``compute_s`` wall seconds
    takes ``HEADROOM`` of the ``period`` [robot s] stretched to ``period / factor`` on the wall."""
    return max(0.01, min(1.0, math.floor(100 * HEADROOM * period / compute_s) / 100))
