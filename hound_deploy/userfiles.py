"""A user's files: a TOML file read (every way it can be unreadable as one line naming the file),
an output written whole or not at all."""

from __future__ import annotations

import math
import os
import tempfile
import tomllib
from pathlib import Path
from typing import Any

from hound_deploy.errors import HoundInputError


def read_toml(path: str | Path, error: type[HoundInputError] = HoundInputError, what: str = "TOML file") -> dict[str, Any]:
    """The parsed document of ``path``; ``error`` (a ``HoundInputError``) with ``what`` when it is
    missing, unreadable, not UTF-8 or not valid TOML."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise error(f"{path}: no such {what}") from None
    except IsADirectoryError:
        raise error(f"{path}: a folder, not a {what}") from None
    except UnicodeDecodeError:
        raise error(f"{path}: not a text (UTF-8) {what}") from None
    except OSError as e:
        raise error(f"{path}: cannot read the {what} ({e.strerror})") from None
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path}: not valid TOML ({e})") from None


def finite_number(value: Any, name: str, error: type[HoundInputError] = HoundInputError) -> float:
    """``value`` as a float when it is a finite int or float (not a bool), else ``error`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise error(f"{name} must be a finite number, got {value!r}")
    return float(value)


def write_atomically(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` whole or not at all (a temporary file renamed over it)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
