"""The identifier snapshot file: written atomically, restored at start if compatible.

File format (JSON)::

    {"format": "pss-controller-service/1", "unit": 1, "cycle": 1234,
     "controller": <Controller.snapshot()>}

A missing file means a fresh start. A file that cannot be read, parsed, belongs to another
unit or fails :meth:`firmware_py.controller.Controller.restore` (another identifier
configuration, bad shapes, non-finite data) gives one warning and a fresh start.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from firmware_py.controller import Controller
from firmware_py.errors import SnapshotError
from firmware_py.fileio import write_json

__all__ = ["SERVICE_SNAPSHOT_FORMAT", "restore_snapshot", "write_snapshot"]

SERVICE_SNAPSHOT_FORMAT = "pss-controller-service/1"

_LOG = logging.getLogger("firmware_py.service.snapshot")


def write_snapshot(path: str | Path, controller: Controller, unit: int) -> None:
    """Write the controller's identifier snapshot to ``path`` atomically (temp, fsync, rename)."""
    write_json(
        path,
        {
            "format": SERVICE_SNAPSHOT_FORMAT,
            "unit": unit,
            "cycle": controller.cycle,
            "controller": controller.snapshot(),
        },
    )


def _read(path: Path, unit: int) -> dict[str, object]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise SnapshotError(f"cannot read: {exc}") from exc
    except ValueError as exc:
        raise SnapshotError(f"not JSON: {exc}") from exc
    if not isinstance(data, dict) or data.get("format") != SERVICE_SNAPSHOT_FORMAT:
        raise SnapshotError(f"not a snapshot of format {SERVICE_SNAPSHOT_FORMAT!r}")
    if data.get("unit") != unit:
        raise SnapshotError(f"snapshot is for unit {data.get('unit')!r}, this is unit {unit}")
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
