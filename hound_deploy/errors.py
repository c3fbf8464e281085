"""The project's one exception root and its kinds (python-can's ``CanError`` → init / operation /
timeout is the model). Every package's errors derive from one of these, so a command-line tool
catches ``HoundError`` and prints its one line; the kinds say what kind of failure it was.

    HoundError
    ├── HoundInputError      bad input: a file, config, argument or bundle (also a ValueError)
    ├── HoundInitError       a part could not start: bus, child process, dashboard, runtime
    └── HoundOperationError  a running part failed (also a RuntimeError)
        └── HoundTimeoutError  ... by not answering in time
"""

from __future__ import annotations


class HoundError(Exception):
    """Root of every error this toolkit raises on purpose; its message is one line for the user."""


class HoundInputError(HoundError, ValueError):
    """Bad input: a file, config, argument or bundle. Nothing was started because of it."""


class HoundInitError(HoundError, RuntimeError):
    """A part could not start: a bus, a child process, the dashboard, a policy runtime."""


class HoundOperationError(HoundError, RuntimeError):
    """A running part failed (a bus went down, a child process died)."""


class HoundTimeoutError(HoundOperationError, TimeoutError):
    """A running part did not answer in time."""
