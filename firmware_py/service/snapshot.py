"""The identifier snapshot file: written atomically, restored at start if compatible.

File format (JSON)::

    {"format": "pss-controller-service/1", "unit": 1, "cycle": 1234,
     "controller": <Controller.snapshot()>}

A missing file means a fresh start. A snapshot of this unit that fails
:meth:`firmware_py.controller.Controller.restore` (another identifier configuration, bad
shapes, non-finite data) gives one warning and a fresh start; the next write replaces it.

The path never replaces a file that is not this unit's snapshot: :func:`check_snapshot_path`
(run by ``pss controller --check`` and at every start) refuses a directory, a device, a
file that is not JSON of this format, or another unit's snapshot, with a
:class:`~firmware_py.errors.ConfigError` naming ``snapshot.path``; and each write first checks
that the file there is still the one this process last wrote (or absent).
:func:`clean_stale_temps` removes the temporary files an interrupted write leaves behind.
"""

from __future__ import annotations

import json
import logging
import os
import stat
from pathlib import Path

from firmware_py.controller import Controller
from firmware_py.errors import ConfigError, SnapshotError
from firmware_py.fileio import write_json

__all__ = [
    "MAX_SNAPSHOT_BYTES",
    "SERVICE_SNAPSHOT_FORMAT",
    "check_snapshot_path",
    "clean_stale_temps",
    "restore_snapshot",
    "write_snapshot",
]

SERVICE_SNAPSHOT_FORMAT = "pss-controller-service/1"
MAX_SNAPSHOT_BYTES = 16 << 20
"""A larger file is not a snapshot (one is a few kB)."""

_LOG = logging.getLogger("firmware_py.service.snapshot")


class _NotOursError(Exception):
    """The file at the snapshot path is not a snapshot of this unit."""


def write_snapshot(
    path: str | Path, controller: Controller, unit: int, expect: os.stat_result | None = None
) -> os.stat_result:
    """Write the controller's identifier snapshot to ``path`` atomically (temp, fsync, rename).

    ``expect`` is the file as this process last wrote (or found) it, ``None`` if there was
    none: when the file there now is another one, it is replaced only if it is this unit's
    snapshot. Returns the new file's status (the next call's ``expect``).

    Raises
    ------
    SnapshotError
        The file at ``path`` is not this unit's snapshot (it is left alone).
    OSError
        The write failed.
    """
    p = Path(path)
    try:
        now: os.stat_result | None = p.lstat()
    except FileNotFoundError:
        now = None
    if now is not None and (
        expect is None
        or (now.st_ino, now.st_dev, now.st_mtime_ns)
        != (expect.st_ino, expect.st_dev, expect.st_mtime_ns)
    ):
        try:
            _classify(p, unit)
        except _NotOursError as exc:
            raise SnapshotError(f"{p} {exc}; not replaced") from None
    write_json(
        p,
        {
            "format": SERVICE_SNAPSHOT_FORMAT,
            "unit": unit,
            "cycle": controller.cycle,
            "controller": controller.snapshot(),
        },
    )
    return p.lstat()


def _classify(path: Path, unit: int) -> dict[str, object] | None:
    """This unit's snapshot data at ``path`` (None when absent).

    Raises ``_NotOursError`` for anything that a snapshot write must not replace.
    """
    try:
        st = path.lstat()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise _NotOursError(f"cannot be examined: {exc.strerror or exc}") from None
    if stat.S_ISLNK(st.st_mode):
        raise _NotOursError("is a symbolic link")
    if not stat.S_ISREG(st.st_mode):
        raise _NotOursError("is not a regular file")
    if st.st_size > MAX_SNAPSHOT_BYTES:
        raise _NotOursError(f"is larger than {MAX_SNAPSHOT_BYTES} bytes")
    try:
        with path.open("rb") as fh:
            data = json.loads(fh.read(MAX_SNAPSHOT_BYTES + 1).decode("utf-8"))
    except OSError as exc:
        raise _NotOursError(f"cannot be read: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, ValueError):
        raise _NotOursError("is not JSON") from None
    if not isinstance(data, dict) or data.get("format") != SERVICE_SNAPSHOT_FORMAT:
        raise _NotOursError(f"is not a snapshot of format {SERVICE_SNAPSHOT_FORMAT!r}")
    if data.get("unit") != unit:
        raise _NotOursError(f"is the snapshot of unit {data.get('unit')!r}, this is unit {unit}")
    return data


def check_snapshot_path(path: str | Path, unit: int) -> None:
    """Refuse a snapshot path whose file must not be replaced, or whose directory cannot take
    it.

    Raises
    ------
    ConfigError
        Field ``snapshot.path``: the file there is not this unit's snapshot (a directory, a
        link, a device, not JSON of this format, another unit's), or the directory that would
        hold it exists and is not writable.
    """
    p = Path(path)
    try:
        _classify(p, unit)
    except _NotOursError as exc:
        raise ConfigError("snapshot.path", f"{p} {exc}; it would be replaced") from None
    parent = p.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent  # the write creates the missing directories
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError("snapshot.path", f"directory {parent} is not writable")


def clean_stale_temps(path: str | Path, logger: logging.Logger | None = None) -> int:
    """Remove the temporary files of interrupted writes of ``path`` (``.NAME.*.tmp`` beside
    it, as :func:`firmware_py.fileio.atomic_write_text` names them); returns how many."""
    p = Path(path)
    n = 0
    try:
        candidates = list(p.parent.glob(f".{p.name}.*.tmp"))
    except OSError:
        return 0
    for tmp in candidates:
        try:
            if stat.S_ISREG(tmp.lstat().st_mode):
                tmp.unlink()
                n += 1
        except OSError:
            continue
    if n:
        (logger or _LOG).info("removed %d stale temporary file(s) of %s", n, p)
    return n


def _read(path: Path, unit: int) -> dict[str, object]:
    try:
        data = _classify(path, unit)
    except _NotOursError as exc:
        raise SnapshotError(str(exc)) from None
    if data is None:
        raise SnapshotError("no such file")
    inner = data.get("controller")
    if not isinstance(inner, dict):
        raise SnapshotError("snapshot has no controller section")
    return inner


def restore_snapshot(
    path: str | Path, controller: Controller, unit: int, logger: logging.Logger | None = None
) -> bool:
    """Restore ``path`` into ``controller``; True when restored, False for a fresh start.

    Never raises: an unusable file is reported with one warning and left in place (the next
    write replaces it).
    """
    log = logger if logger is not None else _LOG
    p = Path(path)
    if not p.exists():
        log.info("no identifier snapshot at %s; starting fresh", p)
        return False
    try:
        controller.restore(_read(p, unit))
    except SnapshotError as exc:
        log.warning("identifier snapshot %s not used (%s); starting fresh", p, exc)
        return False
    except Exception as exc:  # a malformed inner section the restore did not anticipate
        log.warning(
            "identifier snapshot %s not used (%s: %s); starting fresh", p, type(exc).__name__, exc
        )
        return False
    log.info("identifier snapshot restored from %s", p)
    return True
