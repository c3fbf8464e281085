"""``hound-train``: the paper's learning framework in MuJoCo."""

from __future__ import annotations

from hound_deploy.cli_util import not_built, run_not_built


def main(argv: list[str] | None = None) -> int:
    return run_not_built(not_built("hound-train", "Train HOUND policies with barrier-style rewards", 7), argv)
