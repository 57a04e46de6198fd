"""COMTRADE writer (IEEE Std C37.111-2013, "Common format for transient data exchange").

A recording is a pair of files: ``NAME.cfg`` (ASCII: station, channels with their units and
scaling, sampling, the UTC time of the first sample and of the trigger, the data format) and
``NAME.dat`` (the samples). Written here:

- revision year 2013; analog channels only with their own ``a``/``b`` scaling (the stored
  integer x stands for ``a·x + b`` in the channel's unit), status (digital) channels as 0/1;
- data file ``BINARY32`` by default (4-byte signed integers: 31 bits of resolution over each
  channel's range), or ``BINARY`` (2-byte, every revision's readers take it) or ``ASCII``;
- non-finite samples are stored as the format's "missing" value (``-2³¹``, ``-2¹⁵``, ``99999``
  in ASCII, whose values therefore span ±99998);
- timestamps in µs (``timemult`` > 1 only when the record is longer than the 32-bit µs range,
  about 71 minutes); one sampling rate when the samples are evenly spaced (to 1 µs), else
  ``nrates 0`` and the timestamps are the time base (a telemetry record's samples arrive with
  jitter);
- ``time_code`` 0 and ``local_code`` 0: every time in the file is UTC; ``tmq_code`` is the
  caller's statement about the clock (``F``: not reliable, e.g. the export time of a
  simulated run; ``0``: the host's clock, assumed synchronised).

Why a writer of our own: the format is a few dozen lines of ASCII and one fixed binary record
layout; the PyPI readers (``comtrade``) do not write, and the writers there are unmaintained
or pull in pandas. Files are read back in the tests with the ``comtrade`` package.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import numpy.typing as npt

from firmware_py.errors import PssError

__all__ = [
    "DAT_FORMATS",
    "AnalogChannel",
    "ExportError",
    "Recording",
    "StatusChannel",
    "atomic_write",
    "comtrade_time",
    "write_comtrade",
]

FloatArray = npt.NDArray[np.float64]
DAT_FORMATS = ("BINARY32", "BINARY", "ASCII")
_LIMIT = {"BINARY32": 2**31 - 1, "BINARY": 2**15 - 1, "ASCII": 99_998}
_MISSING = {"BINARY32": -(2**31), "BINARY": -(2**15)}
_U32 = 2**32 - 1


class ExportError(PssError, ValueError):
    """A recording cannot be written: no samples, mismatched lengths, a bad name."""


@dataclass(frozen=True)
class AnalogChannel:
    """One analog channel.

    Parameters
    ----------
    name:
        Channel identifier (``ch_id``), e.g. ``G1.domega``; no commas.
    unit:
        Unit (``uu``), e.g. ``pu``, ``rad``, ``rad/s``.
    values:
        One sample per time instant of the recording, in ``unit``.
    component:
        Circuit component being monitored (``ccbm``), e.g. the machine.
    """

    name: str
    unit: str
    values: FloatArray
    component: str = ""


@dataclass(frozen=True)
class StatusChannel:
    """One status (digital) channel: nonzero samples are 1."""

    name: str
    values: FloatArray
    component: str = ""


@dataclass(frozen=True)
class Recording:
    """Channels sampled at the instants ``t`` (s from the first sample, increasing).

    Parameters
    ----------
    station, device:
        ``station_name`` and ``rec_dev_id`` of the ``.cfg``.
    t:
        Sample times, s; ``t[0]`` is the instant ``start_utc``.
    start_utc:
        UTC time of the first sample (timezone-aware).
    trigger_s:
        The trigger (the first event), s on the ``t`` axis.
    line_frequency_hz:
        Nominal line frequency (``lf``).
    time_quality:
        ``tmq_code``, one hex digit (see the module docstring).
    """

    station: str
    device: str
    t: FloatArray
    start_utc: datetime
    analog: list[AnalogChannel]
    status: list[StatusChannel] = field(default_factory=list)
    trigger_s: float = 0.0
    line_frequency_hz: float = 60.0
    time_quality: str = "F"

    def __post_init__(self) -> None:
        n = len(self.t)
        if n == 0:
            raise ExportError("a recording needs at least one sample")
        if n > 1 and not np.all(np.diff(self.t) > 0):
            raise ExportError("sample times must increase")
        for text in (self.station, self.device):
            if "," in text or "\n" in text:
                raise ExportError(f"station and device names take no commas: {text!r}")
        if self.start_utc.tzinfo is None:
            raise ExportError("start_utc must carry a time zone (UTC)")
        channels: list[AnalogChannel | StatusChannel] = [*self.analog, *self.status]
        for ch in channels:
            if len(ch.values) != n:
                raise ExportError(f"channel {ch.name}: {len(ch.values)} samples, expected {n}")
            for text in (ch.name, ch.component, getattr(ch, "unit", "")):
                if "," in text or "\n" in text:
                    raise ExportError(f"channel {ch.name!r}: no commas or newlines in names")
        if len(self.time_quality) != 1 or self.time_quality not in "0123456789ABCDEF":
            raise ExportError(f"time_quality must be one hex digit, got {self.time_quality!r}")


def comtrade_time(when: datetime) -> str:
    """``dd/mm/yyyy,hh:mm:ss.ssssss`` of ``when`` in UTC (C37.111-2013 §7.4.8)."""
    u = when.astimezone(UTC)
    return u.strftime("%d/%m/%Y,%H:%M:%S.") + f"{u.microsecond:06d}"


def _scaling(v: FloatArray, limit: int) -> tuple[float, float]:
    """(a, b) so that v ≈ a·x + b with |x| ≤ limit over the finite samples."""
    fin = v[np.isfinite(v)]
    if fin.size == 0:
        return 1.0, 0.0
    lo, hi = float(fin.min()), float(fin.max())
    b = 0.5 * (lo + hi)
    a = 0.5 * (hi - lo) / limit
    if a <= 0.0 or not math.isfinite(a):
        a = max(abs(b), 1.0) / limit  # a constant channel: any nonzero step will do
    return a, b


def _timing(t: FloatArray) -> tuple[npt.NDArray[np.int64], float, list[tuple[float, int]]]:
    """(timemult-scaled µs stamps as int64, timemult, sample rates)."""
    us = (t - t[0]) * 1e6
    timemult = 1.0
    if us[-1] > _U32:
        timemult = math.ceil(us[-1] / _U32)
    stamps = np.rint(us / timemult).astype(np.int64)
    rates: list[tuple[float, int]] = []
    n = len(t)
    if n > 1:
        h = (t[-1] - t[0]) / (n - 1)
        if h > 0 and np.max(np.abs((t - t[0]) - h * np.arange(n))) < 1e-6:
            rates = [(1.0 / h, n)]
    return stamps, timemult, rates


def _fmt(x: float) -> str:
    return format(x, ".10g")


def write_comtrade(
    rec: Recording, directory: str | Path, name: str, dat_format: str = "BINARY32"
) -> tuple[Path, Path]:
    """Write ``rec`` as ``directory/name.cfg`` and ``directory/name.dat``; returns the paths.

    Files get mode 0644 (umask permitting); each is written to a temporary file and renamed,
    so a reader never sees half a file.

    Raises
    ------
    ExportError
        For an unknown ``dat_format`` or a bad ``name``.
    """
    if dat_format not in DAT_FORMATS:
        raise ExportError(f"dat_format must be one of {list(DAT_FORMATS)}, got {dat_format!r}")
    if not name or "/" in name or name.startswith("."):
        raise ExportError(f"not a file name: {name!r}")
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    limit = _LIMIT[dat_format]
    n = len(rec.t)
    na, ns = len(rec.analog), len(rec.status)
    stamps, timemult, rates = _timing(np.asarray(rec.t, dtype=np.float64))
    lines = [
        f"{rec.station},{rec.device},2013",
        f"{na + ns},{na}A,{ns}D",
    ]
    raw = np.zeros((n, na), dtype=np.int64)
    missing = np.zeros((n, na), dtype=bool)
    for i, ch in enumerate(rec.analog, start=1):
        v = np.asarray(ch.values, dtype=np.float64)
        a, b = _scaling(v, limit)
        fin = np.isfinite(v)
        x = np.zeros(n)
        x[fin] = np.clip(np.rint((v[fin] - b) / a), -limit, limit)
        raw[:, i - 1] = x.astype(np.int64)
        missing[:, i - 1] = ~fin
        lines.append(
            f"{i},{ch.name},,{ch.component},{ch.unit},{_fmt(a)},{_fmt(b)},0,{-limit},{limit},1,1,P"
        )
    for j, sc in enumerate(rec.status, start=1):
        lines.append(f"{j},{sc.name},,{sc.component},0")
    lines.append(_fmt(rec.line_frequency_hz))
    lines.append(str(len(rates)))
    # nrates 0: "0,<last sample>", and the timestamps in the .dat are the time base
    lines += [f"{_fmt(r)},{e}" for r, e in rates] or [f"0,{n}"]
    trigger = rec.start_utc + timedelta(seconds=rec.trigger_s - float(rec.t[0]))
    lines += [
        comtrade_time(rec.start_utc),
        comtrade_time(trigger),
        dat_format,
        _fmt(timemult),
        "0,0",
        f"{rec.time_quality},0",
    ]
    status = np.zeros((n, ns), dtype=np.int64)
    for j, sc in enumerate(rec.status):
        v = np.asarray(sc.values, dtype=np.float64)
        status[:, j] = (np.nan_to_num(v) != 0).astype(np.int64)
    cfg_path, dat_path = out / f"{name}.cfg", out / f"{name}.dat"
    atomic_write(cfg_path, ("\r\n".join(lines) + "\r\n").encode("ascii", "replace"))
    atomic_write(dat_path, _dat_bytes(dat_format, stamps, raw, missing, status))
    return cfg_path, dat_path


def _dat_bytes(
    fmt: str,
    stamps: npt.NDArray[np.int64],
    raw: npt.NDArray[np.int64],
    missing: npt.NDArray[np.bool_],
    status: npt.NDArray[np.int64],
) -> bytes:
    n, na = raw.shape
    ns = status.shape[1]
    if fmt == "ASCII":
        rows = []
        for k in range(n):
            fields = [str(k + 1), str(int(stamps[k]))]
            fields += ["99999" if missing[k, i] else str(int(raw[k, i])) for i in range(na)]
            fields += [str(int(s)) for s in status[k]]
            rows.append(",".join(fields))
        return ("\r\n".join(rows) + "\r\n").encode("ascii")
    words = (ns + 15) // 16
    width = "<i4" if fmt == "BINARY32" else "<i2"
    dtype = np.dtype(
        [("n", "<u4"), ("t", "<u4")]
        + [(f"a{i}", width) for i in range(na)]
        + [(f"s{w}", "<u2") for w in range(words)]
    )
    rec = np.zeros(n, dtype=dtype)
    rec["n"] = np.arange(1, n + 1, dtype=np.uint32)
    rec["t"] = stamps.astype(np.uint32)
    for i in range(na):
        col = raw[:, i].copy()
        col[missing[:, i]] = _MISSING[fmt]
        rec[f"a{i}"] = col
    for w in range(words):
        word = np.zeros(n, dtype=np.int64)
        for bit in range(16):
            j = 16 * w + bit
            if j < ns:
                word |= status[:, j] << bit
        rec[f"s{w}"] = word.astype(np.uint16)
    return rec.tobytes()


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, mode 0644 less the umask, then
    rename it over ``path``."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
    os.chmod(tmp, 0o644 & ~_umask())
    os.replace(tmp, path)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
