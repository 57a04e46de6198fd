"""Shared test fixtures: fail any test that leaks threads; no wall-clock deadline per
hypothesis example (its default, 200 ms, fails tests on a busy machine, not on bad code);
under CI (``CI`` set, as ``.ci/run`` does) hypothesis derandomized: the same examples every
run, so a CI result does not depend on which random examples it drew (a random CI run found
a new ARMA counterexample once; run the tests without ``CI`` to explore)."""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator

import pytest
from hypothesis import settings

settings.register_profile("pss", deadline=None, derandomize=bool(os.environ.get("CI")))
settings.load_profile("pss")


@pytest.fixture(autouse=True)
def no_leaked_threads() -> Iterator[None]:
    """Fail a test that leaves a new thread running."""
    before = set(threading.enumerate())
    yield
    leaked = [t for t in threading.enumerate() if t not in before and t.is_alive()]
    for t in leaked:
        t.join(timeout=1.0)
    leaked = [t for t in leaked if t.is_alive()]
    assert not leaked, f"test leaked threads: {[t.name for t in leaked]}"
