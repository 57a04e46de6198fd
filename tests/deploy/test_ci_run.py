"""`.ci/run` runs every stage even when one fails, says which failed and exits non-zero.

The stages run against stand-ins (a copy of `.ci/run` in a temporary tree whose `.venv`
tools are scripts that pass or fail on demand and note that they ran).
"""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _script(path: Path, body: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("#!/bin/sh\n" + body + "\n")
    path.chmod(path.stat().st_mode | stat.S_IXUSR)


def _tree(tmp_path: Path, failing: set[str]) -> Path:
    tree = tmp_path / "repo"
    (tree / ".ci").mkdir(parents=True)
    shutil.copy(ROOT / ".ci" / "run", tree / ".ci" / "run")
    ran = tmp_path / "ran"

    def tool(name: str) -> str:
        return f'echo {name} >> "{ran}"; exit {1 if name in failing else 0}'

    _script(tree / "scripts" / "setup.sh", "exit 0")
    _script(tree / "scripts" / "vcan-vm.sh", tool("vcan"))
    _script(tree / "scripts" / "test-compiled.sh", tool("compiled"))
    _script(tree / ".venv" / "bin" / "ruff", tool("ruff"))
    _script(tree / ".venv" / "bin" / "mypy", tool("mypy"))
    # python: `-c ...` is the vcan0 probe (no vcan0 here), `-m pytest` the suite
    _script(
        tree / ".venv" / "bin" / "python",
        f'case "$1" in -c) exit 1 ;; esac\n{tool("pytest")}',
    )
    _script(tmp_path / "bin" / "systemd-analyze", "exit 0")
    return tree


@pytest.mark.parametrize(
    "failing", [set(), {"ruff"}, {"mypy", "pytest"}, {"compiled"}, {"vcan"}]
)
def test_every_stage_runs_and_failures_are_reported(tmp_path: Path, failing: set[str]) -> None:
    tree = _tree(tmp_path, failing)
    env = {**os.environ, "PATH": f"{tmp_path / 'bin'}:{os.environ['PATH']}"}
    res = subprocess.run(
        ["bash", str(tree / ".ci" / "run")], capture_output=True, text=True, env=env, timeout=60
    )
    ran = (tmp_path / "ran").read_text().split()
    assert ran == ["ruff", "mypy", "pytest", "compiled", "vcan"], res.stdout + res.stderr
    if failing:
        assert res.returncode != 0
        (line,) = [x for x in res.stdout.splitlines() if x.startswith("== FAILED:")]
        assert set(line.split(":", 1)[1].split()) == failing
    else:
        assert res.returncode == 0 and "== all stages passed" in res.stdout
    for name in ("ruff", "mypy", "pytest", "compiled", "vcan"):
        verdict = "FAIL" if name in failing else "pass"
        assert any(x.startswith(f"{verdict}  {name}") for x in res.stdout.splitlines()), res.stdout
