#!/usr/bin/env bash
# CI's `compiled` stage: build the compiled controller (scripts/build-compiled.sh), check that
# pip picks it over the pure wheel from a wheelhouse holding both (what deploy/install.sh
# --wheelhouse does on a board), and run the whole test suite against it. Arguments go to
# pytest (default: the whole suite, -q).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build-compiled.sh
PY=$PWD/.venv/bin/python
wh=$(mktemp -d)
trap 'rm -rf "$wh"' EXIT
"$PY" -m pip wheel --quiet --no-deps -w "$wh" . 2>&1 | grep -v '^WARNING: Location' || true
cp build/compiled-wheel/*.whl "$wh"/
"$PY" -m pip install --quiet --no-index --no-deps --find-links "$wh" --target "$wh/site" \
    "fln-apss==$("$PY" -c 'import tomllib; print(tomllib.load(open("pyproject.toml", "rb"))["project"]["version"])')" \
    2>&1 | grep -v '^WARNING: Location' || true
if ls "$wh"/site/firmware_py/controller.*.so >/dev/null 2>&1; then
    echo "wheelhouse with both wheels: pip installs the compiled one"
else
    echo "test-compiled.sh: pip chose the pure wheel from a wheelhouse holding both" >&2
    exit 1
fi
cd build/compiled
PSS_EXPECT_COMPILED=1 PYTHONPATH=$PWD "$PY" -m pytest -p no:cacheprovider "${@:--q}"
