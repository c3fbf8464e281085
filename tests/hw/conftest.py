"""One bus suite, parametrised by interface (python-can's own pattern): ``virtual`` always,
``socketcan`` when ``HOUND_VCAN`` names an existing interface (the CI VM sets it to vcan0)."""

import os
import uuid
from pathlib import Path

import pytest

VCAN = os.environ.get("HOUND_VCAN", "")
HAS_VCAN = bool(VCAN) and Path(f"/sys/class/net/{VCAN}").exists()
needs_vcan = pytest.mark.skipif(not HAS_VCAN, reason="no SocketCAN interface (set HOUND_VCAN=vcan0; CI runs this in a VM)")


@pytest.fixture(params=["virtual", pytest.param("socketcan", marks=[needs_vcan, pytest.mark.socketcan])])
def can_channel(request):
    """(interface, channel) for one test: a fresh virtual channel, or the real vcan."""
    if request.param == "virtual":
        return "virtual", f"test-{uuid.uuid4().hex[:8]}"
    return "socketcan", VCAN
