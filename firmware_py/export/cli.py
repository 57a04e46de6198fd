"""``pss export FILE --out DIR``: a ``pss record`` file or a HIL plant capture as COMTRADE and
CSV (``NAME.cfg`` + ``NAME.dat`` + ``NAME.csv`` per unit or capture)."""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path
from typing import Any

from firmware_py.errors import PssError
from firmware_py.export.comtrade import DAT_FORMATS, Recording, write_comtrade
from firmware_py.export.csvfile import write_csv

__all__ = ["add_export_parser", "run_export", "write_recording"]


def add_export_parser(sub: Any) -> None:
    """Register ``pss export``."""
    p = sub.add_parser(
        "export",
        help="a pss record file or a HIL plant capture as COMTRADE and CSV",
        description="Write COMTRADE (IEEE C37.111-2013: NAME.cfg + NAME.dat, UTC times) and "
        "CSV (NAME.csv) files: one per unit for a pss record file (JSON lines), one for a "
        "plant capture (plant.npz or the plant.npz.part a killed plant left; needs the plant "
        "emulator). Files are mode 0644.",
    )
    p.add_argument("file", metavar="FILE", help="a pss record file or a plant capture")
    p.add_argument("--out", metavar="DIR", default=".", help="output directory (default .)")
    p.add_argument(
        "--format",
        choices=DAT_FORMATS,
        default="BINARY32",
        help="COMTRADE data file format (default BINARY32)",
    )
    p.set_defaults(run=run_export)


def write_recording(
    rec: Recording, out: str | Path, name: str, dat_format: str = "BINARY32"
) -> list[Path]:
    """Write ``rec`` as ``out/name.cfg``, ``.dat`` and ``.csv``; returns the paths."""
    cfg, dat = write_comtrade(rec, out, name, dat_format)
    return [cfg, dat, write_csv(rec, Path(out) / f"{name}.csv")]


def run_export(args: argparse.Namespace) -> int:
    """Entry of ``pss export``."""
    src = Path(args.file)
    if str(src).endswith((".npz", ".npz.part")):
        try:  # the plant emulator's, found by name: the board install may not have it
            mod = importlib.import_module("sim_hil.export")
        except ImportError as exc:
            raise PssError(f"{src}: plant captures need the plant emulator ({exc})") from exc
        recs: dict[str, Recording] = {src.name.split(".")[0]: mod.capture_recording(src)}
        bad = 0
    else:
        from firmware_py.export.records import records_from_file

        recs, bad = records_from_file(src)
    for name, rec in recs.items():
        for path in write_recording(rec, args.out, name.replace("/", "-"), args.format):
            print(f"wrote {path}")
    if bad:
        print(f"skipped {bad} unreadable lines")
    return 0
