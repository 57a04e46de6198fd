"""The layers point down only (DESIGN.md, "Rules that keep it one system").

Read from the source with :mod:`ast`, so that a lazy import inside a function counts too:

- ``protocol`` imports nothing of the project (it is the bottom layer);
- ``firmware_py`` never imports ``sim_hil`` when one of its modules is imported (the ``pss``
  command finds the study and HIL commands at run time, when they are installed);
- no import circle among the modules of ``sim_hil.studies`` (function-level imports count).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("protocol", "firmware_py", "sim_hil")


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, *, top_level_only: bool) -> set[str]:
    """Project modules imported by the file at ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    nodes: list[ast.AST]
    if top_level_only:  # module body, including `if`/`try` blocks, not functions or classes
        nodes, stack = [], list(tree.body)
        while stack:
            node = stack.pop()
            nodes.append(node)
            if isinstance(node, ast.If | ast.Try):
                if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.dump(node.test):
                    continue  # typing only: never executed
                stack.extend(node.body + node.orelse)
                if isinstance(node, ast.Try):
                    stack.extend(s for h in node.handlers for s in h.body)
                    stack.extend(node.finalbody)
    else:
        nodes = [n for n in ast.walk(tree) if not _in_type_checking(n, tree)]
    out: set[str] = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
    return {m for m in out if m.split(".")[0] in PACKAGES}


def _in_type_checking(node: ast.AST, tree: ast.Module) -> bool:
    return any(
        isinstance(stmt, ast.If)
        and "TYPE_CHECKING" in ast.dump(stmt.test)
        and any(node is n for n in ast.walk(stmt))
        for stmt in tree.body
    )


def _files(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def test_protocol_imports_nothing_of_the_project() -> None:
    bad = {
        _module_name(f): sorted(
            m for m in _imports(f, top_level_only=False) if m.split(".")[0] != "protocol"
        )
        for f in _files("protocol")
    }
    assert {k: v for k, v in bad.items() if v} == {}


def test_the_pss_command_never_imports_sim_hil() -> None:
    """cli.py finds the plant's commands by name (entry points), never by an import."""
    assert (
        sorted(
            m
            for m in _imports(ROOT / "firmware_py/cli.py", top_level_only=False)
            if m.startswith("sim_hil")
        )
        == []
    )


def test_firmware_py_does_not_import_sim_hil_at_import_time() -> None:
    bad = {
        _module_name(f): sorted(
            m for m in _imports(f, top_level_only=True) if m.startswith("sim_hil")
        )
        for f in _files("firmware_py")
    }
    assert {k: v for k, v in bad.items() if v} == {}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle in ``graph`` (module → modules it imports), or None."""
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]
            if state.get(nxt) is None and (found := visit(nxt)) is not None:
                return found
        state[node] = 2
        path.pop()
        return None

    for node in sorted(graph):
        if state.get(node) is None and (found := visit(node)) is not None:
            return found
    return None


def test_cycle_finder_finds_a_circle() -> None:
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_circle_in_the_studies() -> None:
    files = {_module_name(f): f for f in _files("sim_hil/studies")}
    graph = {
        name: {m for m in _imports(f, top_level_only=False) if m in files and m != name}
        for name, f in files.items()
    }
    assert _cycle(graph) is None


def test_every_option_of_pss_has_help_text() -> None:
    import argparse

    from firmware_py.cli import build_parser

    missing: list[str] = []

    def walk(p: argparse.ArgumentParser, path: str) -> None:
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                for name, sp in a.choices.items():
                    walk(sp, f"{path} {name}")
            elif not a.help and a.dest != "help":
                missing.append(f"{path} {'/'.join(a.option_strings) or a.dest}")

    walk(build_parser(), "pss")
    assert missing == []


def test_help_names_every_scenario() -> None:
    from sim_hil.commands import scenario_help
    from sim_hil.scenarios import NAMED

    text = scenario_help()
    assert all(name in text for name in NAMED) and len(NAMED) >= 9
