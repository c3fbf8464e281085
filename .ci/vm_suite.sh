#!/usr/bin/env bash
# Inside CI's VM (.ci/vcan_vm.sh runs it): the SocketCAN part of the suite, then the README's vcan0
# sequence (tests/vm/test_readme_vcan.py, its report lines printed) in slow motion at the factor
# that emulated machine fits, exported for the whole sequence as the README's "On a slow machine"
# says. The README test runs on its own so that the factor reaches no other test.
set -uo pipefail
python3 -m pytest -m "socketcan and not realtime_vcan" tests/hw tests/vm -q -p no:cacheprovider -rs || exit $?
HOUND_REALTIME_FACTOR=${HOUND_CI_VM_FACTOR:-0.02} \
    python3 -m pytest -m realtime_vcan tests/vm -q -s -p no:cacheprovider -rs
