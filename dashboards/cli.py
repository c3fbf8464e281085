"""``hound-dashboard``: the browser dashboard, live or replaying a log."""

from __future__ import annotations

from hound_deploy.cli_util import not_built, run_not_built


def main(argv: list[str] | None = None) -> int:
    return run_not_built(not_built("hound-dashboard", "Browser dashboard for a running loop or a log", 8), argv)
