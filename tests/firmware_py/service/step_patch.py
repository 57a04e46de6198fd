"""Replacing ``Controller.step`` of a running service in a test, in both builds.

A compiled (mypyc) ``Controller`` is a native class: its methods cannot be reassigned on an
instance (``AttributeError: ... attribute 'step' is read-only``). :func:`replace_step`
puts a thin proxy in the service's place instead, which delegates every other attribute to
the real controller; the returned ``undo`` puts the real one back.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from firmware_py.controller import Controller
from firmware_py.service.loop import ControllerService


class _StepProxy:
    """``controller`` with ``step`` replaced by ``step``; everything else delegated."""

    def __init__(self, controller: Controller, step: Callable[..., Any]) -> None:
        self._controller = controller
        self.step = step

    def __getattr__(self, name: str) -> Any:
        return getattr(self._controller, name)


def replace_step(service: ControllerService, step: Callable[..., Any]) -> Callable[[], None]:
    """Make ``service`` call ``step`` instead of its controller's; returns ``undo``."""
    real = service.controller
    service.controller = _StepProxy(real, step)  # type: ignore[assignment]

    def undo() -> None:
        service.controller = real

    return undo
