"""``MissBudget``: when a motor whose replies go missing counts as stale.

One rule for the CAN bus (``hw.bus.MotorBus``) and for the simulators that play its faults
(``sim2sim.models.ReplyFaults``): a motor is stale after ``budget`` missed replies in a row, or
when more than ``share`` of the replies of the last ``window`` exchanges are missing, in a row
or not (``hw.config.HardwareConfig.miss_budget`` / ``miss_window`` / ``miss_share``).
"""

from __future__ import annotations

import numpy as np


class MissBudget:
    """Per-motor miss counters over exchanges; ``update`` once per exchange."""

    def __init__(self, n: int, budget: int, window: int, share: float) -> None:
        self.budget, self.share = budget, share
        self.consecutive = np.zeros(n, dtype=np.int64)  # misses in a row
        self._ring = np.zeros((window, n), dtype=np.int64)  # 1: asked, no reply
        self.in_window = np.zeros(n, dtype=np.int64)  # misses over the window
        self._i = 0

    @property
    def window(self) -> int:
        return len(self._ring)

    def update(self, missed: np.ndarray, answered: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Count one exchange: ``missed`` (n,) bool asked and not answered in time, ``answered``
        (n,) bool a fresh reply. Returns (in_row, lossy) (n,) bool; stale is their union."""
        self.consecutive += missed
        self.consecutive[answered] = 0
        ring, k = self._ring, self._i % len(self._ring)
        self.in_window += missed
        self.in_window -= ring[k]
        ring[k] = missed
        self._i += 1
        return self.consecutive >= self.budget, self.in_window > self.share * len(ring)

    def reset(self) -> None:
        """Forget every miss (e.g. once every motor answered at start-up)."""
        self.consecutive[:] = 0
        self._ring[:] = 0
        self.in_window[:] = 0
