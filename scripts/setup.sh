#!/usr/bin/env bash
# Create .venv (if missing) and install the project with its studies, test and lint extras
# (a board installs the core only: pip install ., see docs/install.md).
# Idempotent; needs only python3 (3.11+) with venv and pip.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
fi
# constraints.txt: the versions .ci/run last passed with (its header says how to move on)
.venv/bin/python -m pip install --quiet -c constraints.txt --upgrade pip
.venv/bin/python -m pip install --quiet -c constraints.txt -e '.[studies,test,lint]'
