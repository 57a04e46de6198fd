"""Optional compiled build of the controller's hot modules (mypyc); metadata is pyproject.toml.

``FLN_APSS_MYPYC=1 pip wheel --no-build-isolation --no-deps .`` (what
``scripts/build-compiled.sh`` runs, from a venv with mypy) compiles the modules listed in
``[tool.fln-apss.mypyc] modules`` of pyproject.toml into C extensions beside their sources:
a platform wheel (``cp311-cp311-linux_x86_64``) in which each listed module is an extension
and everything else, and the ``.py`` sources, stay as they are. Without the variable this is
the plain pure-Python build (a ``py3-none-any`` wheel, the editable install, the board's
``pip install .``). The Python source is the only source either way; a compiled module
behaves as its source (the same tests run against both builds, ``.ci/run``'s ``compiled``
stage). pip prefers the platform wheel when both are in a wheelhouse, so
``deploy/install.sh --wheelhouse`` installs the compiled build when it matches the board.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any

from setuptools import setup


def compiled_modules() -> list[str]:
    """The source files mypyc compiles (``[tool.fln-apss.mypyc] modules``)."""
    with (Path(__file__).parent / "pyproject.toml").open("rb") as f:
        return list(tomllib.load(f)["tool"]["fln-apss"]["mypyc"]["modules"])


def ext_modules() -> list[Any]:
    """mypyc's extensions when ``FLN_APSS_MYPYC=1``, else none (the pure build)."""
    if os.environ.get("FLN_APSS_MYPYC", "") != "1":
        return []
    from mypyc.build import mypycify  # mypy's compiler: in the lint extra, not at run time

    return list(mypycify(compiled_modules(), opt_level="3", debug_level="0"))


if __name__ == "__main__":
    setup(ext_modules=ext_modules())
