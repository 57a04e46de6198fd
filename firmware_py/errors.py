"""One exception tree for the whole project.

Every error the project raises on purpose derives from :class:`PssError`, which is
defined, with :class:`ConfigError` and :class:`ProtocolError`, in :mod:`protocol.errors` (the
bottom layer, which imports nothing of the project) and re-exported here. Where a built-in
exception has the same meaning the class inherits it too (python-can's habit:
``CanTimeoutError`` is a ``TimeoutError``), so callers may catch either. Library code never
calls ``sys.exit``; only the command-line ``main()`` maps these to exit codes.
"""

from __future__ import annotations

# The root, the configuration error and the protocol error are defined in the bottom layer
# (protocol imports nothing of the project); these are the same classes.
from protocol.errors import BusError as BusError
from protocol.errors import ConfigError as ConfigError
from protocol.errors import ProtocolError as ProtocolError
from protocol.errors import PssError as PssError

__all__ = [
    "BusError",
    "ConfigError",
    "ProtocolError",
    "PssError",
    "ScenarioError",
    "SimulationError",
    "SnapshotError",
]


class SnapshotError(PssError, ValueError):
    """An identifier snapshot cannot be restored (wrong format, shape or non-finite data)."""


class ScenarioError(PssError, ValueError):
    """A scenario (name, file or event list) is invalid."""


class SimulationError(PssError, RuntimeError):
    """A simulation diverged or could not be initialised."""
