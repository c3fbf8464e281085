"""``hound-eval`` (sim-to-sim evaluations) and ``hound-sim-robot`` (a simulated HOUND on a CAN bus)."""

from __future__ import annotations

from hound_deploy.cli_util import not_built, run_not_built


def main(argv: list[str] | None = None) -> int:
    return run_not_built(not_built("hound-eval", "Sim-to-sim evaluations: treadmill, push, steps, scorecard", 6), argv)


def sim_robot_main(argv: list[str] | None = None) -> int:
    return run_not_built(not_built("hound-sim-robot", "A simulated HOUND answering on a CAN bus", 3), argv)
