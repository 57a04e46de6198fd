"""The optional compiled build (mypyc, ``setup.py``): which modules, and which build is loaded.

``.ci/run``'s ``compiled`` stage runs the whole suite on the compiled build with
``PSS_EXPECT_COMPILED=1`` (``scripts/test-compiled.sh``); every other run is on the pure
sources. These tests make sure each run tests the build it claims to: a compiled stage that
silently imported the sources (or a checkout with a stray extension shadowing a source file,
which would make edits to that file do nothing) fails here.
"""

from __future__ import annotations

import importlib
import importlib.machinery
import os
import tomllib
from pathlib import Path

import pytest

from firmware_py.config import ControllerConfig
from firmware_py.controller import Controller, ControllerState, Status

ROOT = Path(__file__).resolve().parents[2]
EXPECT_COMPILED = os.environ.get("PSS_EXPECT_COMPILED", "") == "1"


def _listed() -> list[str]:
    with (ROOT / "pyproject.toml").open("rb") as f:
        return list(tomllib.load(f)["tool"]["fln-apss"]["mypyc"]["modules"])


def test_every_listed_module_exists_and_is_a_firmware_module() -> None:
    mods = _listed()
    assert mods and len(set(mods)) == len(mods)
    for rel in mods:
        assert rel.startswith("firmware_py/") and rel.endswith(".py"), rel
        assert (ROOT / rel).is_file(), f"{rel} is listed for mypyc but does not exist"


@pytest.mark.parametrize("rel", _listed())
def test_the_loaded_build_is_the_one_this_run_claims(rel: str) -> None:
    name = rel.removesuffix(".py").replace("/", ".")
    module = importlib.import_module(name)
    origin = str(module.__file__)
    compiled = origin.endswith(tuple(importlib.machinery.EXTENSION_SUFFIXES))
    if EXPECT_COMPILED:
        assert compiled, f"{name} was loaded from {origin}, not from its compiled extension"
    else:
        assert not compiled, (
            f"{name} was loaded from the extension {origin}: it shadows the source, whose "
            "edits would do nothing (remove it; compiled builds live in build/compiled)"
        )


@pytest.mark.parametrize("junk", [None, "0.1", b"\x00", object(), [1.0], True, 1 + 2j])
def test_step_takes_any_object_in_either_build(junk: object) -> None:
    """The compiled build enforces annotations at the call: ``step`` takes ``object``, so a
    non-number is a flagged sample there too, never a TypeError."""
    ctl = Controller(ControllerConfig())
    for _ in range(5):
        ctl.step(0.01)
    r = ctl.step(junk)
    assert r.flags & Status.INVALID_INPUT and r.flags & Status.HELD_SAMPLE
    r = ctl.step(0.01, valid=junk)  # any truth value
    assert r.state in ControllerState
    r = ctl.step(0.01, y_ref=junk)
    assert r.flags & Status.BAD_REFERENCE and r.u == r.u
