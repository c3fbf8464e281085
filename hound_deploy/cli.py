"""``hound-deploy``: run a policy bundle on HOUND (or the simulated HOUND) at 100 Hz."""

from __future__ import annotations

from hound_deploy.cli_util import not_built, run_not_built


def deploy_main(argv: list[str] | None = None) -> int:
    parser = not_built("hound-deploy", "Run a policy bundle on HOUND over CAN, or on the simulated robot", 4)
    return run_not_built(parser, argv)
