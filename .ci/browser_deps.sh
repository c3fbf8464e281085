#!/usr/bin/env bash
# Browser-test dependencies (tests/dashboards): Debian chromium. The playwright Python package is a
# declared test dependency (pyproject.toml), so it must already be importable here. Idempotent. Never runs `playwright install` (that downloads browsers); the tests drive
# /usr/bin/chromium through playwright's executable_path.
set -euo pipefail
if [ ! -x /usr/bin/chromium ]; then
    echo "== browser deps: apt-get install chromium"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q
    apt-get install -y -q --no-install-recommends chromium fonts-dejavu-core
fi
python3 -c "import playwright" || { echo "browser deps: playwright is not installed (pip install -e '.[test]')" >&2; exit 1; }
echo "== browser deps: $(/usr/bin/chromium --version 2>/dev/null || echo 'chromium missing'), playwright $(python3 -c 'import importlib.metadata as m; print(m.version("playwright"))')"
