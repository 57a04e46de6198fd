"""The operator's mode, kept across restarts: a safe first boot and commissioning.

With ``operating_mode.path`` set (the board configuration), a controller starts in the mode
last set by an operator (``pss mode``), read from that file; a unit that has no file yet (a
fresh install) starts in ``operating_mode.initial``, OFF or CPSS, and stays there until an
operator enables APSS. APSS is never an initial mode: an unreviewed configuration must not
put the adaptive stabiliser on a machine. The file records who set the mode, when (UTC) and
why::

    {"format": "pss-mode/1", "unit": 1, "mode": "apss", "by": "operator",
     "utc": "2026-05-04T10:11:12.345Z", "reason": "commissioned, see log 42"}

It is written atomically (temporary file, fsync, rename) by the command replier thread after
the loop applied the mode, never by the loop. A file that cannot be read, or that belongs to
another unit, is an error at start (``pss controller --check`` says so too): the service
does not guess an operator's decision.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from firmware_py.commands import COMMAND_MODES, utc_now
from firmware_py.config import OutputMode
from firmware_py.errors import ConfigError
from firmware_py.fileio import atomic_write_text

__all__ = [
    "INITIAL_MODES",
    "MODE_FILE_FORMAT",
    "ModeRecord",
    "ModeStore",
    "OperatingModeConfig",
]

MODE_FILE_FORMAT = "pss-mode/1"
INITIAL_MODES = ("off", "cpss")
"""Modes a unit may start in before any operator decision."""


@dataclass(frozen=True)
class OperatingModeConfig:
    """The ``operating_mode:`` section.

    Parameters
    ----------
    path:
        The mode file; ``None`` (default): no persistence, the controller starts in
        ``controller.mode`` (studies, HIL, tests).
    initial:
        Mode of a unit without a mode file: ``off`` (default) or ``cpss``.
    """

    path: str | None = None
    initial: str = "off"

    def __post_init__(self) -> None:
        if self.path is not None and (not isinstance(self.path, str) or not self.path):
            raise ConfigError("operating_mode.path", f"must be a file path, got {self.path!r}")
        if self.initial not in INITIAL_MODES:
            raise ConfigError(
                "operating_mode.initial",
                f"must be one of {list(INITIAL_MODES)} (APSS only by an operator's "
                f"pss mode), got {self.initial!r}",
            )

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> OperatingModeConfig:
        """Build from the ``operating_mode:`` section."""
        for key in data:
            if key not in ("path", "initial"):
                raise ConfigError(f"operating_mode.{key}", "unknown setting (known: initial, path)")
        kwargs = dict(data)
        if kwargs.get("initial") is False:  # YAML 1.1 reads a bare `off` as false
            kwargs["initial"] = "off"
        return cls(**kwargs)


@dataclass(frozen=True)
class ModeRecord:
    """Who selected which mode, when and why (``by`` ``initial`` for a first boot)."""

    mode: str
    by: str
    utc: str
    reason: str = ""
    source: str = "file"
    """``file`` (an operator's), ``initial`` (first boot) or ``config`` (no persistence)."""

    @property
    def output_mode(self) -> OutputMode:
        return OutputMode(self.mode)

    def as_dict(self) -> dict[str, str]:
        return {
            "mode": self.mode,
            "by": self.by,
            "utc": self.utc,
            "reason": self.reason,
            "source": self.source,
        }


class ModeStore:
    """The mode file of one unit (see the module docstring)."""

    def __init__(self, config: OperatingModeConfig, unit: int) -> None:
        if config.path is None:
            raise ConfigError("operating_mode.path", "is not set")
        self.path = Path(config.path)
        self.initial = config.initial
        self.unit = unit

    def load(self) -> ModeRecord:
        """The persisted mode, or the initial one when there is no file yet.

        Raises
        ------
        ConfigError
            The file exists but is unreadable, malformed, or another unit's.
        """
        try:
            text = self.path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return ModeRecord(self.initial, "initial", utc_now(), "first boot", "initial")
        except OSError as exc:
            raise ConfigError("operating_mode.path", f"{self.path}: {exc.strerror}") from exc
        try:
            data = json.loads(text)
            if data.get("format") != MODE_FILE_FORMAT:
                raise ValueError(f"format {data.get('format')!r}, expected {MODE_FILE_FORMAT}")
            if data.get("unit") != self.unit:
                raise ValueError(f"belongs to unit {data.get('unit')!r}, not {self.unit}")
            if data.get("mode") not in COMMAND_MODES:
                raise ValueError(f"mode {data.get('mode')!r}")
            return ModeRecord(
                str(data["mode"]),
                str(data.get("by", "")),
                str(data.get("utc", "")),
                str(data.get("reason", "")),
            )
        except (ValueError, AttributeError, TypeError) as exc:
            raise ConfigError(
                "operating_mode.path",
                f"{self.path}: not this unit's mode file ({exc}); fix or delete it, and the "
                f"unit starts in {self.initial}",
            ) from None

    def save(self, result: Mapping[str, Any]) -> None:
        """Persist an applied command (the ``ok`` answer of the command path)."""
        record = {
            "format": MODE_FILE_FORMAT,
            "unit": self.unit,
            "mode": result["mode"],
            "by": result.get("caller", ""),
            "utc": result.get("utc", utc_now()),
            "reason": result.get("reason", ""),
        }
        atomic_write_text(self.path, json.dumps(record, indent=2) + "\n")
