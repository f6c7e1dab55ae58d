#!/usr/bin/env bash
# Create or update the project's virtual environment in .venv/ from the pinned lock files.
# Idempotent: does nothing when .venv already matches the locks and pyproject.toml.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3}
stamp=.venv/.logicflight-stamp
want=$(cat requirements/runtime.lock requirements/test.lock pyproject.toml | sha256sum | cut -d' ' -f1)

if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && [ -x .venv/bin/python ]; then
  exit 0
fi
if ! "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 10))' 2>/dev/null; then
  echo "bootstrap: need Python >= 3.10 as '$PYTHON' (set PYTHON=/path/to/python3)" >&2
  exit 2
fi
echo "bootstrap: setting up .venv (one-off, about a minute)..." >&2
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
.venv/bin/python -m pip install -q --disable-pip-version-check --upgrade pip >&2
.venv/bin/python -m pip install -q --disable-pip-version-check \
  -r requirements/runtime.lock -r requirements/test.lock >&2
.venv/bin/python -m pip install -q --disable-pip-version-check --no-deps -e . >&2
echo "$want" > "$stamp"
