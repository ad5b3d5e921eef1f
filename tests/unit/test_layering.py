"""The floors of the house only look down: dsr < hw < sim < agents (and pydsr on dsr).

Every import of every module counts, the lazy ones inside functions too."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("dsr", "hw", "sim", "agents", "pydsr")

# package -> the project packages it must never import
FORBIDDEN = {
    "dsr": {"hw", "sim", "agents", "pydsr"},
    "hw": {"sim", "agents", "pydsr"},
    "sim": {"agents", "pydsr"},
    "pydsr": {"hw", "sim", "agents"},
    "agents": {"pydsr"},
}
# where a forbidden import is the point: the consistency benchmark writes through pydsr as
# ported CORTEX agents do (--api pydsr), since a loss can hide in that layer too
ALLOWED = {("agents/consistency/", "pydsr")}
# third-party modules only one place may import
OWNERS = {
    "zenoh": "dsr/zenoh/",
    "pybullet": "sim/bullet.py",
    "cv2": "hw/markers.py",
    "mcap": "dsr/recording.py",  # the recording container: one module writes and reads it
    # the Foxglove messages and their schemas: one module builds them
    "foxglove_schemas_protobuf": "dsr/foxglove.py",
    "mcap_protobuf": "dsr/foxglove.py",
    "nicegui": "agents/viewer/",  # the web library: the viewer's page and the agent serving it
}


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
    return out


def _modules() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def test_the_packages_are_where_the_layering_expects_them() -> None:
    assert all((ROOT / pkg / "__init__.py").is_file() for pkg in PACKAGES)
    assert len(_modules()) > 50


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_a_module_imports_nothing_above_its_floor(path: Path) -> None:
    rel = path.relative_to(ROOT).as_posix()
    pkg = rel.split("/", 1)[0]
    wrong = []
    for line, name in _imports(path):
        top = name.split(".", 1)[0]
        if top in FORBIDDEN[pkg] and not any(
            rel.startswith(where) and top == what for where, what in ALLOWED
        ):
            wrong.append(f"{rel}:{line} imports {name}")
        owner = OWNERS.get(top)
        if owner is not None and not rel.startswith(owner):
            wrong.append(f"{rel}:{line} imports {name}, which only {owner} may import")
        if rel.startswith("agents/perception/") and (
            top == "sim" or (top == "agents" and not name.startswith("agents.perception"))
        ):
            wrong.append(f"{rel}:{line}: perception is a library under the agents: {name}")
    assert not wrong, "\n".join(wrong)


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _import_graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports (``from pkg import sub`` counts as the
    submodule, ``from pkg import name`` as the package)."""
    paths = {_module_name(p): p for p in _modules()}
    graph: dict[str, set[str]] = {m: set() for m in paths}
    for mod, path in paths.items():
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                for a in node.names:
                    sub = f"{node.module}.{a.name}"
                    targets.append(sub if sub in paths else node.module)
            graph[mod] |= {t for t in targets if t in paths and t != mod}
    return graph


def test_no_module_imports_itself_through_others() -> None:
    """No import cycle between modules, lazy and type-checking imports included."""
    graph = _import_graph()
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                cycles.append([*path[path.index(n) :], n] if n in path else [m, n])
            elif n not in state:
                visit(n, [*path, n])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not cycles, "\n".join(" -> ".join(c) for c in cycles)
