#!/usr/bin/env bash
# Browser-test dependencies (tests/dashboards): Debian chromium + the playwright Python package.
# Idempotent. Never runs `playwright install` (that downloads browsers); the tests drive
# /usr/bin/chromium through playwright's executable_path.
set -euo pipefail
if [ ! -x /usr/bin/chromium ]; then
    echo "== browser deps: apt-get install chromium"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q
    apt-get install -y -q --no-install-recommends chromium fonts-dejavu-core
fi
if ! python3 -c "import playwright" 2>/dev/null; then
    echo "== browser deps: pip install playwright"
    python3 -m pip install -q playwright
fi
echo "== browser deps: $(/usr/bin/chromium --version 2>/dev/null || echo 'chromium missing'), playwright $(python3 -c 'import importlib.metadata as m; print(m.version("playwright"))')"
