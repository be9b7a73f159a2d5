"""The import graph of the four packages: DESIGN.md's direction and no cycle.

Every import counts, including those inside functions (a cycle hidden by a function-level
import is still a cycle). ``from package import name`` is an edge to the submodule when
``name`` is one, else to the package itself.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("calib", "drivers", "fakes", "rig")
# What each top-level package may import of the others (DESIGN.md, "The house").
ALLOWED = {
    "calib": set(),
    "drivers": set(),
    "fakes": {"drivers", "calib"},
    "rig": {"calib", "drivers", "fakes"},
}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def all_modules() -> dict[str, Path]:
    return {module_name(p): p for package in PACKAGES for p in (ROOT / package).rglob("*.py")}


def imports_of(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            for alias in node.names:
                submodule = f"{base}.{alias.name}"
                found.add(submodule if submodule in modules else base)
    return {m for m in found if m.split(".")[0] in PACKAGES and m != name}


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    modules = all_modules()
    return {name: imports_of(name, path, modules) for name, path in modules.items()}


def test_every_import_points_the_way_the_design_allows(graph):
    wrong = sorted(
        f"{source} imports {target}"
        for source, targets in graph.items()
        for target in targets
        if target.split(".")[0] != source.split(".")[0] and target.split(".")[0] not in ALLOWED[source.split(".")[0]]
    )
    assert not wrong, "\n".join(wrong)


def test_the_import_graph_has_no_cycle(graph):
    state: dict[str, str] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(node: str) -> None:
        state[node] = "open"
        stack.append(node)
        for target in sorted(graph.get(node, ())):
            if state.get(target) == "open":
                cycles.append([*stack[stack.index(target) :], target])
            elif target not in state:
                visit(target)
        stack.pop()
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node)
    assert not cycles, "\n".join(" -> ".join(c) for c in cycles)


def test_the_checker_sees_a_function_level_import(tmp_path):
    # A checker that missed imports inside functions would pass the tree vacuously.
    source = tmp_path / "calib" / "late.py"
    source.parent.mkdir()
    source.write_text("def f():\n    from rig.cli import app\n    return app\n")
    modules = {"calib.late": source, "rig.cli": source}
    assert imports_of("calib.late", source, modules) == {"rig.cli"}
