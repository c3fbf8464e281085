"""Matplotlib for the evaluations' figures: pyplot on the Agg backend (PNG files, no display),
one figure drawn at a time in a process.

pyplot's state is global and not thread-safe, and the scorecard runs its scenarios on threads
(``scorecard.run``): every figure function here is ``@drawn_alone`` and takes ``pyplot()``.
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable
from typing import Any

_LOCK = threading.RLock()


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend (imported on first use: seconds a process)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def drawn_alone(fn: Callable) -> Callable:
    """``fn`` (a figure function) holding the process's pyplot lock."""

    @functools.wraps(fn)
    def locked(*args, **kwargs):
        with _LOCK:
            return fn(*args, **kwargs)

    return locked
