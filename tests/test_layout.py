"""The package's shape (docs/architecture.md): no import circles, the core never imports
an edge, the library never imports the CLI, and no source file a reader cannot hold.

Imports are read from the source with ``ast``: module-level, inside functions and
under ``TYPE_CHECKING`` alike, since a circle through a lazy import is still a circle
for a reader.
"""

from __future__ import annotations

import ast
import functools
from collections.abc import Iterator
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "apprentice"

#: The pure core: no server, CLI, backend or job runner.
CORE = ("scene", "knowledge", "primitives", "sequencing")
EDGES = ("cli", "server", "jobs", "ros2", "bim", "reproduce")
#: Longest a source file may be (static assets and vendored files are not Python).
MAX_LINES = 800


def _modules() -> dict[str, Path]:
    modules = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    return modules


def _resolve(name: str, modules: dict[str, Path]) -> str | None:
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def _imported(module: str, path: Path, modules: dict[str, Path]) -> Iterator[str]:
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parts, base] if base else parts)
            names = [base, *(f"{base}.{alias.name}" for alias in node.names)]
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Name)
            and node.func.id in ("__import__", "import_module")
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            names = [node.args[0].value]
        for name in names:
            if name.startswith("apprentice"):
                target = _resolve(name, modules)
                if target is not None and target != module:
                    yield target


@functools.cache
def import_graph() -> dict[str, set[str]]:
    modules = _modules()
    return {m: set(_imported(m, p, modules)) for m, p in modules.items()}


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_checker_finds_a_circle() -> None:
    # A test that cannot fail proves nothing: the same search on a made-up graph.
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert circles(graph) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_inside_apprentice() -> None:
    graph = import_graph()
    assert len(graph) > 100  # the package was found and read
    assert circles(graph) == []


def _room(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


#: ``make_twin`` names every twin backend and imports it on first use (dm_control's
#: backends by argument): the one import that runs against the rooms' order.
BACKEND_REGISTRY = "apprentice.twin"


def test_the_rooms_import_one_way() -> None:
    rooms: dict[str, set[str]] = {}
    for module, targets in import_graph().items():
        if module == BACKEND_REGISTRY or not _room(module):
            continue
        rooms.setdefault(_room(module), set()).update(
            _room(t) for t in targets if _room(t) and _room(t) != _room(module)
        )
    assert circles(rooms) == []


@pytest.mark.parametrize("room", CORE)
def test_the_core_imports_no_edge(room: str) -> None:
    graph = import_graph()
    wrong = sorted(
        f"{module} -> {target}"
        for module, targets in graph.items()
        if _room(module) == room
        for target in targets
        if _room(target) in EDGES
    )
    assert wrong == []


def test_the_library_never_imports_the_cli() -> None:
    graph = import_graph()
    wrong = sorted(
        f"{module} -> {target}"
        for module, targets in graph.items()
        if _room(module) != "cli"
        for target in targets
        if _room(target) == "cli"
    )
    assert wrong == []


def test_no_module_at_the_package_root_but_its_init() -> None:
    loose = sorted(p.name for p in PACKAGE.glob("*.py") if p.name != "__init__.py")
    assert loose == []


def test_no_source_file_over_the_limit() -> None:
    roots = [PACKAGE, PACKAGE.parents[1] / "tests", PACKAGE.parents[1] / "benchmarks"]
    long = sorted(
        f"{path.relative_to(PACKAGE.parents[1])}: {n} lines"
        for root in roots
        for path in root.rglob("*.py")
        if (n := len(path.read_text(encoding="utf-8").splitlines())) > MAX_LINES
    )
    assert long == []
