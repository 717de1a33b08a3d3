"""The package's layers: what may import what, no import cycles, no class too large to read.

Layers, bottom up: the core (errors, types, config, geometry, descriptors, camera, filters),
then the frontend and the backend side by side, then mapping (which calls the backend's
optimizers), then everything that wires them (odometry, api, the command line...). A module
imports only from its own layer and those below; the frontend and mapping never import each
other, and both take their geometry from ``pyvslam.geometry``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "pyvslam"
CORE = {"errors", "types", "config", "configs", "geometry", "descriptors", "camera", "filters", "io"}
ALLOWED = {  # area -> the areas it may import besides its own
    "core": CORE,
    "frontend": CORE,
    "backend": CORE,
    "mapping": CORE | {"backend"},
}
MAX_CLASS_LINES = 250


def _area(module: str) -> str:
    """'pyvslam.frontend.tracker' -> 'frontend'; 'pyvslam.geometry' -> 'geometry'."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULE_NAMES = {_module_name(p) for p in PACKAGE.rglob("*.py")}


def _imports(path: Path, at_import: bool = False) -> set[str]:
    """Modules of pyvslam that ``path`` imports (anywhere but under ``if TYPE_CHECKING``; with
    ``at_import``, only what runs when the module is imported, not inside functions)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    tree = ast.parse(path.read_text())
    skip = {
        id(n)
        for node in ast.walk(tree)
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)
        for n in ast.walk(node)
    }
    if at_import:
        skip |= {
            id(n)
            for node in ast.walk(tree)
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
            for n in ast.walk(node)
        }
    out = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("pyvslam"))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("pyvslam"):
                continue
            for alias in node.names:  # "from . import config" imports the module pyvslam.config
                sub = f"{target}.{alias.name}"
                out.add(sub if sub in MODULE_NAMES else target)
    return out


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


@pytest.mark.parametrize("module", sorted(MODULES))
def test_a_module_imports_only_its_layer_and_below(module):
    area = _area(module)
    layer = "core" if area in CORE else area
    if layer not in ALLOWED:
        return  # the wiring layers on top may import anything below them
    for target in _imports(MODULES[module]):
        other = _area(target)
        assert other == area or other in ALLOWED[layer], f"{module} imports {target}"


def test_no_import_cycle_between_modules():
    """Counting what a module imports when it is imported (a function's own import, made when
    it is called, is how a package reaches back to its top without a cycle)."""
    graph = {
        m: {t for t in _imports(p, at_import=True) if t in MODULES and t != m}
        for m, p in MODULES.items()
    }
    state: dict[str, int] = {}

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                chain = path[path.index(t) :] + [m, t] if t in path else [m, t]
                raise AssertionError("import cycle: " + " -> ".join(chain))
            if t not in state:
                visit(t, path + [m])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [])


def test_no_class_is_longer_than_a_reader_can_hold():
    long = []
    for module, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if (
                isinstance(node, ast.ClassDef)
                and node.end_lineno - node.lineno + 1 > MAX_CLASS_LINES
            ):
                long.append(f"{module}.{node.name}: {node.end_lineno - node.lineno + 1} lines")
    assert not long


def test_points_are_projected_in_one_place():
    """Pinhole arithmetic (``fx * x / z + cx``) is written once, in pyvslam.geometry."""
    pattern = "K[0, 0] *"
    found = [m for m, p in MODULES.items() if pattern in p.read_text() and m != "pyvslam.geometry"]
    assert found == []
