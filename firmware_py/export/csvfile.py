"""CSV writer for a :class:`~firmware_py.export.comtrade.Recording`.

One header line, then one line per sample: ``t_s`` (s from the first sample), ``utc`` (ISO
8601 with µs and ``Z``), then each analog channel as ``name [unit]`` and each status channel
as ``name``. Non-finite values are empty fields. Written to a temporary file and renamed;
mode 0644 (umask permitting).
"""

from __future__ import annotations

import csv
import io
import math
from datetime import UTC, timedelta
from pathlib import Path

from firmware_py.export.comtrade import Recording, atomic_write

__all__ = ["write_csv"]


def write_csv(rec: Recording, path: str | Path) -> Path:
    """Write ``rec`` to ``path`` (parent directories created); returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        ["t_s", "utc"] + [f"{c.name} [{c.unit}]" for c in rec.analog] + [c.name for c in rec.status]
    )
    t0 = float(rec.t[0])
    start = rec.start_utc.astimezone(UTC)
    cols = [c.values for c in rec.analog]
    scols = [c.values for c in rec.status]
    for k, tk in enumerate(rec.t):
        when = start + timedelta(seconds=float(tk) - t0)
        row = [format(float(tk) - t0, ".6f"), when.isoformat(timespec="microseconds")[:-6] + "Z"]
        row += [format(float(v[k]), ".9g") if math.isfinite(v[k]) else "" for v in cols]
        row += [str(int(v[k] != 0)) if math.isfinite(v[k]) else "" for v in scols]
        w.writerow(row)
    atomic_write(p, buf.getvalue().encode("utf-8"))
    return p
