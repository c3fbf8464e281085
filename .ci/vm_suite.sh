#!/usr/bin/env bash
# Inside CI's VM (.ci/vcan_vm.sh runs it): the SocketCAN part of the suite.
set -uo pipefail
python3 -m pytest -m "socketcan and not realtime_vcan" tests/hw tests/vm -q -p no:cacheprovider -rs
# The README's sequence (-m realtime_vcan) is not run here yet: at HOUND_REALTIME_FACTOR 0.05 the
# emulated machine's stalls still fault it on missing replies, and 0.02 was not yet seen to pass.
