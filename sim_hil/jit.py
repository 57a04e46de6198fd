"""Optional compilation of the plant's right-hand side with numba: one definition, two speeds.

The model functions that a compiled kernel needs are plain Python functions marked with
:func:`jitable`. Interpreted, they are exactly what they were: the decorator returns the
function unchanged and costs nothing. When a plant asks for its compiled kernel
(:func:`njit`), this module imports numba, registers every marked function with
``numba.extending.register_jitable`` (so a compiled caller compiles them inline from the same
source) and compiles the kernel. There is no second, hand-written copy of the model to drift
from the first; ``tests/sim_hil/test_fast_plant.py`` checks the compiled states against the
interpreted ones.

numba is optional (the ``studies`` extra): without it, or with the environment variable
``FLN_APSS_JIT=0``, :func:`njit` returns ``None`` and the plants run interpreted. The board
never imports this (``sim_hil`` is not part of the controller).
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import hashlib
import inspect
import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

F = TypeVar("F", bound=Callable[..., Any])

_MARKED: list[Callable[..., Any]] = []
_LOCK = threading.Lock()
_STATE: dict[str, Any] = {"numba": None, "checked": False, "registered": 0, "why": ""}

ENV = "FLN_APSS_JIT"
"""Environment variable: ``0`` turns compilation off (numba is then never imported)."""


def jitable(fn: F) -> F:
    """Mark a model function as usable from a compiled kernel; returns ``fn`` itself."""
    _MARKED.append(fn)
    return fn


def _numba() -> Any:
    """The numba module with every marked function registered, or None (see module doc)."""
    with _LOCK:
        if not _STATE["checked"]:
            _STATE["checked"] = True
            if os.environ.get(ENV, "1").strip() == "0":
                _STATE["why"] = f"{ENV}=0"
            else:
                try:
                    import numba
                    import numba.extending
                except ImportError as exc:  # the studies extra is not installed
                    _STATE["why"] = f"numba is not installed ({exc})"
                else:
                    _STATE["numba"] = numba
        nb = _STATE["numba"]
        if nb is not None:
            # functions marked since the last call (a module imported later) too
            for fn in _MARKED[_STATE["registered"] :]:
                nb.extending.register_jitable(fn)
            _STATE["registered"] = len(_MARKED)
        return nb


def available() -> bool:
    """Whether compiled kernels are available (numba importable and not turned off)."""
    return _numba() is not None


def why_not() -> str:
    """Why compiled kernels are not available ('' when they are)."""
    _numba()
    return str(_STATE["why"])


_KERNELS: dict[Callable[..., Any], Callable[..., Any]] = {}


def sources(fn: Callable[..., Any]) -> list[str]:
    """The source files a compiled ``fn`` is made of: its own and every marked function's."""
    return sorted({inspect.getsourcefile(f) or "" for f in (*_MARKED, fn)} - {""})


def cache_dir(fn: Callable[..., Any]) -> Path | None:
    """The on-disk cache of ``fn``'s compiled code, keyed by the source of everything in it.

    numba's own cache checks only the file of the compiled function, so an edit to a marked
    function in another module (the exciter, say) would run stale code. The directory is
    therefore named by a hash of the source files of ``fn`` and of every marked function:
    ``$NUMBA_CACHE_DIR`` (or ``$XDG_CACHE_HOME``, default ``~/.cache``, ``/fln-apss/numba``)
    ``/<hash>``. None when it cannot be written (then nothing is cached).
    """
    files = sources(fn)
    h = hashlib.sha256()
    for name in files:
        h.update(name.encode())
        with contextlib.suppress(OSError):
            h.update(Path(name).read_bytes())
    base = os.environ.get("NUMBA_CACHE_DIR") or str(
        Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "fln-apss" / "numba"
    )
    path = Path(base) / h.hexdigest()[:16]
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    return path if os.access(path, os.W_OK) else None


def njit(fn: Callable[..., Any]) -> Callable[..., Any] | None:
    """``fn`` compiled in nopython mode (cached on disk, see :func:`cache_dir`), or None.

    Compilation happens at the first call with new argument types (about 5 s for the
    single-machine plant, or a fraction of a second from the cache); the plants call their
    kernel once at construction so that it never happens inside a real-time loop.
    """
    nb = _numba()
    if nb is None:
        return None
    with _LOCK:
        k = _KERNELS.get(fn)
        if k is None:
            where = cache_dir(fn)
            if where is not None:
                nb.config.CACHE_DIR = str(where)  # read when the dispatcher finds its cache
            k = _KERNELS[fn] = nb.njit(cache=where is not None)(fn)
        return k


_MIRRORS: dict[type, Any] = {}


def mirror_type(cls: type, module: str) -> Any:
    """Declare the named tuple that mirrors parameter dataclass ``cls`` (same field names).

    Call at the module level of ``cls``'s module and bind the result to the name
    ``cls.__name__ + "Mirror"`` there: the type is then importable, which is what lets
    numba's disk cache recognise it in another process (a class made on the fly is a new
    type each time, and the cache would compile again in every process).
    """
    names = [f.name for f in dataclasses.fields(cls)]
    nt = collections.namedtuple(cls.__name__ + "Mirror", names, module=module)  # type: ignore[misc]
    _MIRRORS[cls] = nt
    return nt


def mirror(params: Any) -> Any:
    """``params`` (a dataclass declared with :func:`mirror_type`) as its named tuple of floats.

    The model functions read their data as attributes (``p.TR``); interpreted they are given
    the dataclass itself, compiled this mirror of it (numba types a named tuple, not a
    dataclass). Every field must be a real number.
    """
    nt = _MIRRORS.get(type(params))
    if nt is None:
        raise TypeError(f"{type(params).__name__} has no mirror_type declaration")
    return nt(*(float(getattr(params, n)) for n in nt._fields))


def records(items: Any) -> Any:
    """Parameter dataclasses of one type as a NumPy structured array, one record per item.

    A compiled kernel reads ``p = table[k]; p.TR`` as the model functions read a dataclass,
    and numba passes an array by pointer, where each named tuple of :func:`mirror` is
    converted field by field at every call (about 1.5 µs for each of the five machines'
    twenty parameter sets). Every field must be a real number.
    """
    items = list(items)
    if not items:
        raise ValueError("records() needs at least one item")
    cls = type(items[0])
    if any(type(i) is not cls for i in items) or not dataclasses.is_dataclass(cls):
        raise TypeError("records() needs dataclass instances of one type")
    names = [f.name for f in dataclasses.fields(cls)]
    table = np.zeros(len(items), dtype=[(n, np.float64) for n in names])
    for k, item in enumerate(items):
        for n in names:
            table[k][n] = float(getattr(item, n))
    return table
