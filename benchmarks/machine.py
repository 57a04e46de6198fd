"""What the benchmarks print about the machine they ran on (imported by the scripts beside
it: ``python benchmarks/NAME.py`` puts this directory first on ``sys.path``)."""

from __future__ import annotations

import platform
import subprocess


def cpu_model() -> str:
    """The CPU model from ``lscpu`` (or the platform's name)."""
    try:
        out = subprocess.run(
            ["lscpu"], capture_output=True, text=True, check=True, timeout=10
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return platform.processor() or "unknown"
    for line in out.splitlines():
        if line.startswith("Model name"):
            return line.split(":", 1)[1].strip()
    return "unknown"
