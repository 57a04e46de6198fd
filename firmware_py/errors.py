"""One exception tree for the whole project.

Every error the project raises on purpose derives from :class:`PssError`. Where a built-in
exception has the same meaning the class inherits it too (python-can's habit:
``CanTimeoutError`` is a ``TimeoutError``), so callers may catch either. Library code never
calls ``sys.exit``; only the command-line ``main()`` maps these to exit codes.
"""

from __future__ import annotations


class PssError(Exception):
    """Base class of every error raised on purpose by this project."""


class ConfigError(PssError, ValueError):
    """A configuration value is missing, has the wrong type or is out of range.

    Parameters
    ----------
    field:
        Dotted path of the offending field, e.g. ``"identifier.lambda_min"``.
    message:
        What is wrong with it, in words a person can act on.
    """

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}")


class SnapshotError(PssError, ValueError):
    """An identifier snapshot cannot be restored (wrong format, shape or non-finite data)."""


class ScenarioError(PssError, ValueError):
    """A scenario (name, file or event list) is invalid."""


class SimulationError(PssError, RuntimeError):
    """A simulation diverged or could not be initialised."""


class ProtocolError(PssError, ValueError):
    """A CAN frame could not be encoded or decoded under the contract in ``pss.dbc``."""
