#!/usr/bin/env bash
# Build the compiled (mypyc) controller: the board's platform wheel and a tree to test it in.
#
#   bash scripts/build-compiled.sh
#
# Needs .venv (scripts/setup.sh: mypy comes with the lint extra) and a C compiler with the
# Python headers. Writes, below build/ (ignored by git):
#   build/compiled-wheel/fln_apss-VERSION-cp311-cp311-linux_x86_64.whl
#       every module of [tool.fln-apss.mypyc] in pyproject.toml compiled, the rest as source;
#       put it in the board's wheelhouse beside the pure wheel (docs/install.md)
#   build/compiled/
#       a copy of this checkout's files (tracked and untracked, not ignored) with the
#       wheel's extensions unpacked over it: `cd build/compiled && PYTHONPATH=$PWD ...`
#       runs everything, tests and subprocesses included, on the compiled build
# Takes about 1-2 minutes (mypyc and gcc). The checkout itself stays pure Python: an
# extension beside a source file would shadow it for every import.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
[ -x "$PY" ] || { echo "build-compiled.sh: no .venv; run scripts/setup.sh first" >&2; exit 2; }
# a C compiler and the Python headers: installed with apt-get when missing (a fresh machine
# has Python, pip and apt only)
hdr=$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')/Python.h
need=()
command -v cc >/dev/null 2>&1 || need+=(gcc libc6-dev)
[ -f "$hdr" ] || need+=(python3-dev)
if [ "${#need[@]}" -gt 0 ]; then
    command -v apt-get >/dev/null 2>&1 ||
        { echo "build-compiled.sh: missing ${need[*]} and no apt-get to install them" >&2; exit 2; }
    echo "installing ${need[*]} (apt-get) ..."
    apt-get update -qq </dev/null && apt-get install -y -qq --no-install-recommends "${need[@]}" </dev/null >/dev/null ||
        { echo "build-compiled.sh: apt-get install ${need[*]} failed" >&2; exit 2; }
fi
# the build's own requirements (build-system.requires), in the venv: --no-build-isolation
# is what lets the build use the venv's mypy
"$PY" -m pip install --quiet -c constraints.txt 'setuptools>=77' wheel
rm -rf build/compiled-wheel build/compiled
echo "building the compiled wheel (mypyc + gcc) ..."
FLN_APSS_MYPYC=1 "$PY" -m pip wheel --quiet --no-build-isolation --no-deps \
    -w build/compiled-wheel . 2>&1 | grep -v '^WARNING: Location' || true
wheel=$(ls build/compiled-wheel/fln_apss-*-cp*-*.whl)
"$PY" - "$wheel" <<'PYEOF'
"""Copy the checkout to build/compiled and unpack the wheel's extensions over it."""
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

wheel, tree = Path(sys.argv[1]), Path("build/compiled")
files = subprocess.run(
    ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
    check=True, capture_output=True,
).stdout.decode().split("\0")
copied = []
for name in filter(None, files):
    src = Path(name)
    if src.is_file():  # a tracked file deleted in the work tree is skipped
        dst = tree / src
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dst)
        copied.append(name)
# the tree is not a git checkout (it sits in the ignored build/): what a test would ask git
# for (`git ls-files`, tests/deploy/test_install.py) is this list
(tree / ".source-files").write_text("\n".join(copied) + "\n")
with zipfile.ZipFile(wheel) as zf:
    ext = [n for n in zf.namelist() if n.endswith(".so")]
    for n in ext:
        zf.extract(n, tree)
print(f"{wheel}: {len(ext)} extension(s); test tree {tree}")
PYEOF
