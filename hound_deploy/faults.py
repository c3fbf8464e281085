"""Faults as records, from where they are found to the supervisor, the report and the log.

A ``Fault`` has a ``kind`` (one of ``KINDS``: what a program matches on), the ``motors`` it
concerns (joint names, JOINT_NAMES order) and a free ``detail``; ``reason`` is the one line a
person reads ("missing motor replies past budget: RH_knee"). Nothing parses the text back.
"""

from __future__ import annotations

from dataclasses import dataclass

KINDS = {
    "non_finite_reading": "non-finite joint reading",
    "missing_replies": "missing motor replies past budget",
    "motor_error": "motor error code",
    "bus_error": "bus error",
    "stale_imu": "stale IMU",
    "tilt": "tilt",
    "joint_limit": "joint limit approach",
    "height": "height outside",
    "estimate_lost": "state estimate invalid",
    "overrun_streak": "loop overrun streak",
    "non_finite_action": "non-finite action from the policy",
    "action_range": "action out of range",
    "estop": "e-stop",
}
"""Fault kinds and the words their reasons start with."""
TIMING_KINDS = frozenset({"missing_replies", "stale_imu", "overrun_streak"})
"""The kinds a computer too slow for the loop's deadlines causes (a bus or a robot can cause them too)."""


@dataclass(frozen=True)
class Fault:
    kind: str
    detail: str = ""
    motors: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown fault kind {self.kind!r}; known: {sorted(KINDS)}")

    @property
    def reason(self) -> str:
        """The one line a person reads: the kind's words, then the detail (after a colon; a detail
        that continues the phrase, a bound in brackets or parentheses or "beyond ...", after a space)."""
        label = KINDS[self.kind]
        if not self.detail:
            return label
        return f"{label} {self.detail}" if self.detail.startswith(("(", "[", "beyond")) else f"{label}: {self.detail}"

    def to_dict(self) -> dict:
        return {"kind": self.kind, "motors": list(self.motors), "detail": self.detail, "reason": self.reason}
