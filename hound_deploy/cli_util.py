"""Small helpers shared by the console scripts."""

from __future__ import annotations

import argparse
import sys


def not_built(prog: str, what: str, issue: int) -> argparse.ArgumentParser:
    """Parser for a console script whose job a later issue builds: --help says so honestly."""
    return argparse.ArgumentParser(prog=prog, description=f"{what} (not built yet: issue #{issue}).")


def run_not_built(parser: argparse.ArgumentParser, argv: list[str] | None) -> int:
    parser.parse_args(argv)
    print(f"{parser.prog}: {parser.description}", file=sys.stderr)
    return 2
