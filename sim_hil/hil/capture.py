"""The HIL plant's capture: written in chunks while the plant runs, read back after a crash.

Rows (one per controller period) are kept in memory and, once :meth:`PlantCapture.open_journal`
was called, appended to a journal ``<capture>.part`` every :data:`CHUNK_S` of scenario time
and flushed to the kernel, so a plant killed by SIGKILL loses at most the last second (the
page cache outlives the process; a power cut is not covered: no fsync in the real-time loop).
At the end :meth:`PlantCapture.save` writes the NPZ (a temporary file, then an atomic rename)
and removes the journal. :meth:`PlantCapture.load` reads the NPZ or, when there is none, the
journal up to its last whole chunk.

Journal format (``JOURNAL_FORMAT``): consecutive ``.npy`` records (``numpy.save``): first a
0-d unicode array holding the JSON header ``{"format", "columns"}`` (``t``, ``wall``, then
the plant's signals), then one float64 array of shape (rows, columns) per chunk. A record
cut short by a kill ends the reading; the rows before it are returned.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from firmware_py.errors import SimulationError

__all__ = ["CHUNK_S", "JOURNAL_FORMAT", "PlantCapture", "journal_path"]

log = logging.getLogger(__name__)

CHUNK_S = 1.0
"""Scenario time between two journal writes, s: the most a killed plant loses."""
JOURNAL_FORMAT = "pss-plant-capture-journal/1"


def journal_path(path: str | Path) -> Path:
    """The journal of the capture ``path``: ``<path>.part``."""
    p = Path(path)
    return p if p.name.endswith(".part") else p.with_name(p.name + ".part")


@dataclass
class PlantCapture:
    """Time series recorded by the plant process (one row per controller period).

    Attributes
    ----------
    t, wall:
        Scenario time and wall time (monotonic clock) of each row, s.
    columns:
        The plant's signals by name (``UNIT.signal``), one value per row.
    chunk_s:
        Scenario time between journal writes, s.
    journal_errors:
        Journal writes that failed (the journal is then closed; the capture stays in memory
        and is written by :meth:`save`).
    """

    t: list[float] = field(default_factory=list)
    wall: list[float] = field(default_factory=list)
    columns: dict[str, list[float]] = field(default_factory=dict)
    chunk_s: float = CHUNK_S
    journal_errors: int = 0
    _journal: IO[bytes] | None = field(default=None, repr=False)
    _journal_path: Path | None = field(default=None, repr=False)
    _names: list[str] | None = field(default=None, repr=False)
    _unwritten: list[tuple[float, float, dict[str, float]]] = field(
        default_factory=list, repr=False
    )
    _last_chunk_t: float = field(default=-math.inf, repr=False)

    # -- writing -----------------------------------------------------------------------------
    def open_journal(self, path: str | Path) -> Path:
        """Start the journal of the capture ``path`` (``<path>.part``); returns its path."""
        jp = journal_path(path)
        jp.parent.mkdir(parents=True, exist_ok=True)
        self._journal = jp.open("wb")
        self._journal_path = jp
        self._names = None
        return jp

    def add(self, t: float, wall: float, values: dict[str, float]) -> None:
        """Append one row; every :attr:`chunk_s` of ``t`` the journal gets the new rows."""
        self.t.append(t)
        self.wall.append(wall)
        for k, v in values.items():
            self.columns.setdefault(k, []).append(v)
        if self._journal is not None:
            self._unwritten.append((t, wall, values))
            if t - self._last_chunk_t >= self.chunk_s - 1e-9:
                self._last_chunk_t = t
                self.flush_journal()

    def flush_journal(self) -> None:
        """Write the rows not yet in the journal as one chunk; never raises (a failed write
        is counted and logged, and closes the journal)."""
        fh = self._journal
        if fh is None or not self._unwritten:
            return
        try:
            if self._names is None:
                self._names = list(self._unwritten[0][2])
                header = {"format": JOURNAL_FORMAT, "columns": ["t", "wall", *self._names]}
                np.save(fh, np.asarray(json.dumps(header)), allow_pickle=False)
            names = self._names
            rows = np.empty((len(self._unwritten), 2 + len(names)))
            for i, (t, wall, values) in enumerate(self._unwritten):
                rows[i, 0], rows[i, 1] = t, wall
                rows[i, 2:] = [values.get(n, math.nan) for n in names]
            np.save(fh, rows, allow_pickle=False)
            fh.flush()
        except (OSError, ValueError) as exc:
            self.journal_errors += 1
            log.error(
                "capture journal %s: write failed (%s); the capture is kept in memory and "
                "written at the end",
                self._journal_path,
                exc,
            )
            self._close_file()
        self._unwritten.clear()

    def close_journal(self) -> None:
        """Write what is left and close the journal; the file stays (it is the capture until
        :meth:`save` replaces it)."""
        self.flush_journal()
        self._close_file()

    def _close_file(self) -> None:
        fh, self._journal = self._journal, None
        if fh is not None:
            try:
                fh.close()
            except OSError as exc:
                self.journal_errors += 1
                log.error("capture journal %s: close failed (%s)", self._journal_path, exc)

    def save(self, path: str | Path, meta: dict[str, Any]) -> None:
        """Write the whole capture as NPZ to ``path`` (atomically), then drop the journal."""
        arrays = {k: np.asarray(v, dtype=np.float64) for k, v in self.columns.items()}
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.name + ".tmp.npz")
        arrays["t"] = np.asarray(self.t, dtype=np.float64)
        arrays["wall"] = np.asarray(self.wall, dtype=np.float64)
        arrays["meta"] = np.asarray(json.dumps(meta))
        with tmp.open("wb") as fh:
            np.savez(fh, **arrays)  # type: ignore[arg-type]  # numpy's stub types **kwds badly
        tmp.replace(p)
        self._close_file()
        self._unwritten.clear()
        jp = journal_path(p)
        if self._journal_path == jp:
            jp.unlink(missing_ok=True)

    # -- reading -----------------------------------------------------------------------------
    @staticmethod
    def load(path: str | Path) -> dict[str, np.ndarray]:
        """The capture at ``path`` as arrays by name (``t``, ``wall``, signals, ``meta``).

        Reads the NPZ; when there is none (the plant was killed), the journal
        ``<path>.part``, whose ``meta`` then says ``{"complete": false, ...}``. ``path`` may
        name the journal itself.

        Raises
        ------
        SimulationError
            Neither file exists, or the journal has no readable header.
        """
        p = Path(path)
        if p.exists() and not p.name.endswith(".part"):
            with np.load(p) as z:
                return {k: z[k] for k in z.files}
        jp = journal_path(p)
        if not jp.exists():
            raise SimulationError(f"no capture at {p} (nor its journal {jp.name})")
        return _read_journal(jp)


def _read_journal(path: Path) -> dict[str, np.ndarray]:
    chunks: list[np.ndarray] = []
    with path.open("rb") as fh:
        try:
            header = json.loads(str(np.load(fh, allow_pickle=False)))
            columns = [str(c) for c in header["columns"]]
            if header.get("format") != JOURNAL_FORMAT:
                raise ValueError(f"format {header.get('format')!r}")
        except (OSError, ValueError, KeyError, TypeError, EOFError) as exc:
            raise SimulationError(f"{path}: not a capture journal ({exc})") from None
        while True:
            try:
                arr = np.load(fh, allow_pickle=False)
            except (OSError, ValueError, EOFError):  # the end, or a chunk cut by the kill
                break
            if arr.ndim != 2 or arr.shape[1] != len(columns):
                break
            chunks.append(arr)
    rows = np.concatenate(chunks) if chunks else np.empty((0, len(columns)))
    data = {name: rows[:, j].copy() for j, name in enumerate(columns)}
    data["meta"] = np.asarray(
        json.dumps({"complete": False, "journal": str(path), "rows": int(rows.shape[0])})
    )
    return data
