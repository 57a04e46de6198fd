"""The ``pss`` command: one console script with subcommands.

The board's commands live here and need only the core install (controller, protocol,
telemetry): ``controller``, the operator tools (``status``, ``mode``, ``monitor``,
``record``, ``command``) and the file tools (``plot``, ``export``). The plant emulator's
commands (``study``, ``plant``, ``hil``) are found at run time: every entry point of the
group ``pss.commands`` (``pyproject.toml``; the ``sim_hil`` package declares one) is a
function that adds its subparsers. This module never imports ``sim_hil``; a board install
without the plant shows what is missing in ``pss --help`` instead of failing.

Each subparser sets ``run`` (its entry function) as a default. Library code raises
:class:`~firmware_py.errors.PssError`; only :func:`main` turns errors into messages and exit
codes (0 ok, 1 a check failed or a command was refused, 2 bad input or configuration).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence
from importlib import metadata
from typing import Any

from firmware_py import package_version
from firmware_py.errors import PssError

EXIT_OK = 0
EXIT_CHECK_FAILED = 1
EXIT_BAD_INPUT = 2

EXTENSION_GROUP = "pss.commands"
"""Entry-point group of the command providers (``register(subparsers)`` functions)."""
FALLBACK_EXTENSIONS = ("sim_hil.commands:register",)
"""Tried when no installed distribution declares the group (a source tree on ``sys.path``)."""
STUDIES_HINT = "pip install 'fln-apss[studies]'"


def version() -> str:
    """The installed distribution's version (the package's own when not installed)."""
    return package_version()


Register = Callable[[Any], None]


def _extensions() -> list[tuple[str, Callable[[], Register]]]:
    """(name, loader) of every command provider, installed ones first."""
    eps = list(metadata.entry_points(group=EXTENSION_GROUP))
    if eps:
        return [(ep.value, ep.load) for ep in eps]

    def loader(spec: str) -> Callable[[], Register]:
        def load() -> Register:
            mod, _, attr = spec.partition(":")
            fn: Register = getattr(importlib.import_module(mod), attr)
            return fn

        return load

    return [(spec, loader(spec)) for spec in FALLBACK_EXTENSIONS]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``pss``, with every installed command provider's commands."""
    parser = argparse.ArgumentParser(
        prog="pss",
        description="FLN adaptive power system stabilizer: controller service, operator "
        "tools, and (with the plant emulator) studies and hardware-in-the-loop runs.",
    )
    parser.add_argument(
        "--version", action="version", version=f"%(prog)s {version()}", help="print the version"
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    from firmware_py.export.cli import add_export_parser
    from firmware_py.operator_tools import add_operator_parsers
    from firmware_py.service.runner import add_controller_parser

    add_controller_parser(sub)
    add_operator_parsers(sub)
    add_export_parser(sub)
    missing = []
    for name, load in _extensions():
        try:
            load()(sub)
        except ImportError as exc:  # the provider or what it needs is not installed
            missing.append(f"{name} ({exc})")
    if missing:
        parser.epilog = (
            "not available here: the study, plant and hil commands of "
            + "; ".join(missing)
            + f". Install the plant emulator with {STUDIES_HINT}."
        )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pss`` console script."""
    parser = build_parser()
    args = parser.parse_args(_join_negative_values(sys.argv[1:] if argv is None else argv))
    run: Callable[[argparse.Namespace], int] | None = getattr(args, "run", None)
    if run is None:  # pragma: no cover - every subparser sets it
        parser.error(f"unknown command {args.command!r}")
    try:
        return run(args)
    except PssError as exc:
        print(f"pss: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ModuleNotFoundError as exc:
        print(
            f"pss {args.command}: needs {exc.name!r}, which is not installed "
            f"(the studies and plotting extra: {STUDIES_HINT})",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"pss: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("pss: interrupted", file=sys.stderr)
        return 130


NEGATIVE_VALUE_OPTIONS = ("--a", "--b")
"""Options whose value often starts with '-' (``pss study arma --a -1.5,...``); argparse would
read such a value as an option, so ``--a V`` is passed on as ``--a=V``."""


def _join_negative_values(argv: Sequence[str]) -> list[str]:
    out: list[str] = []
    it = iter(argv)
    for tok in it:
        if tok in NEGATIVE_VALUE_OPTIONS:
            nxt = next(it, None)
            out.append(tok if nxt is None else f"{tok}={nxt}")
        else:
            out.append(tok)
    return out


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
