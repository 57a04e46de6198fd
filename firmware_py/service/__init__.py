"""The real-time controller service: ``pss controller --config FILE``.

The fixed-rate loop (:mod:`~firmware_py.service.loop`) around the pure
:class:`~firmware_py.controller.Controller`, with its configuration
(:mod:`~firmware_py.service.config`), clock (:mod:`~firmware_py.service.clock`), receive path
(:mod:`~firmware_py.service.receive`), the guards on loop delay, a second sender and stalls
(:mod:`~firmware_py.service.guards`, :mod:`~firmware_py.service.loopdelay`), deadline
statistics (:mod:`~firmware_py.service.stats`),
real-time setup (:mod:`~firmware_py.service.rtsetup`), systemd notifications
(:mod:`~firmware_py.service.sdnotify`), identifier snapshot
(:mod:`~firmware_py.service.snapshot`) and the command (:mod:`~firmware_py.service.runner`).

The names below are imported on first use, so that ``pss --help`` and the other subcommands
do not pay for python-can and cantools.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from firmware_py.service.clock import Clock, FakeClock, MonotonicClock
    from firmware_py.service.config import (
        RealtimeConfig,
        ServiceConfig,
        SnapshotConfig,
        load_service_config,
        service_config_from_mapping,
    )
    from firmware_py.service.counters import ServiceCounters
    from firmware_py.service.loop import ControllerService, CycleInfo
    from firmware_py.service.stats import DeadlineStats

_WHERE = {
    "Clock": "clock",
    "FakeClock": "clock",
    "MonotonicClock": "clock",
    "RealtimeConfig": "config",
    "ServiceConfig": "config",
    "SnapshotConfig": "config",
    "load_service_config": "config",
    "service_config_from_mapping": "config",
    "ServiceCounters": "counters",
    "ControllerService": "loop",
    "CycleInfo": "loop",
    "DeadlineStats": "stats",
}

__all__ = [
    "Clock",
    "ControllerService",
    "CycleInfo",
    "DeadlineStats",
    "FakeClock",
    "MonotonicClock",
    "RealtimeConfig",
    "ServiceConfig",
    "ServiceCounters",
    "SnapshotConfig",
    "load_service_config",
    "service_config_from_mapping",
]


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)
