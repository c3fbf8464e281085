"""ONNX twins of TorchScript bundles, cached on disk, for the evaluations' processes.

Evaluations run policies on ONNX Runtime (``episode.EVAL_RUNTIME``). A ``.pt`` bundle gets there
by importing torch, loading the TorchScript module and exporting it (~1.5 s a process here); a
pool's every worker paid that. The first process to load a bundle writes its export, checked
against the module (``bundle.save_onnx``: actions equal within ``policy_runtime.TOLERANCE``), as
``<cache>/onnx/<sha256 of the .pt file>.onnx``; later processes load that file (~0.04 s, no
torch). The key is the file's content, so an edited bundle never meets a stale twin. The cache
is ``$HOUND_CACHE_DIR``, else ``$XDG_CACHE_HOME/hound``, else ``~/.cache/hound``, holding the
``KEEP`` newest twins; where it cannot be written, nothing is cached (an optimisation, never a failure).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from hound_deploy import bundle as bundle_mod
from hound_deploy.bundle import Bundle
from hound_deploy.errors import HoundError

TWIN_FORMAT = 1
"""Part of each twin's name: bump it when what a twin holds changes."""
KEEP = 32
"""Twins kept (each ~1 MB): storing one more removes the least recently written."""
_UNUSABLE = (OSError, HoundError, RuntimeError, KeyError)
"""What a cache that cannot be used raises (RuntimeError, KeyError: no home directory to find)."""


def cache_dir() -> Path:
    root = os.environ.get("HOUND_CACHE_DIR") or Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "hound"
    return Path(root) / "onnx"


def twin_path(policy: str | Path) -> Path:
    """Where the ONNX twin of the ``.pt`` bundle ``policy`` is (or would be) cached."""
    with open(policy, "rb") as f:
        digest = hashlib.file_digest(f, "sha256").hexdigest()  # in chunks: a user's file is not read whole
    return cache_dir() / f"{digest}-v{TWIN_FORMAT}.onnx"


def load_twin(policy: str | Path) -> Bundle | None:
    """The cached twin of ``policy`` on ONNX Runtime, or None (not cached, or unreadable)."""
    try:
        twin = twin_path(policy)
        return bundle_mod.load(twin, runtime="onnx") if twin.exists() else None
    except _UNUSABLE:
        return None


def store_twin(bundle: Bundle, policy: str | Path) -> None:
    """Cache ``bundle``'s ONNX export as ``policy``'s twin (written under a name of this process's
    own, then renamed into place: processes that load the same bundle at once do not collide)."""
    try:
        final = twin_path(policy)
        mine = bundle_mod.save_onnx(bundle, final.with_name(f"{final.stem}.{os.getpid()}.onnx"))
        os.replace(mine, final)
        twins = sorted(final.parent.glob(f"*-v{TWIN_FORMAT}.onnx"), key=lambda p: p.stat().st_mtime_ns)
        for old in twins[:-KEEP]:
            old.unlink(missing_ok=True)
    except _UNUSABLE:
        return
