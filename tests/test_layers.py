"""The layering of docs/architecture.md holds: every import of a module of the project goes to
its own layer or one below, and no modules import each other in a circle (function-level
imports included: a lazy import is still a dependency)."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

LAYERS = {  # package or module -> layer, from the ground up (docs/architecture.md, "The layers")
    "engine.errors": 1, "engine.progress": 1, "indexes": 1,
    "engine.limits": 2, "engine.threads": 2,
    "engine.settings": 3,
    "engine.body": 4, "engine.codebook": 4,
    "engine.motion": 5, "engine.formats": 5, "engine.store": 5,
    "engine.features": 6, "engine.segments": 6, "engine.synthetic": 6,
    "engine.ingest": 7, "engine.render": 7,
    "engine.database": 8,
    "engine.serve": 9,
    "engine.cli": 10,
    "bench": 11,
    "engine": 10,  # the package's face: it hands on the public API of the layers below
}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def project_modules() -> dict[str, Path]:
    found = {}
    for package in ("engine", "indexes", "bench"):
        for path in sorted((ROOT / package).rglob("*.py")):
            found[module_name(path)] = path
    return found


MODULES = project_modules()


def imported(name: str, path: Path) -> set[str]:
    """The project modules ``name`` imports, at any depth of its code."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base for alias in node.names]
        else:
            continue
        for target in targets:
            while target and target not in MODULES:
                target = target.rpartition(".")[0]
            if target and target != name:
                out.add(target)
    return out


GRAPH = {name: imported(name, path) for name, path in MODULES.items()}


def layer_of(name: str) -> int:
    owner = max((p for p in LAYERS if name == p or name.startswith(p + ".")), key=len, default=None)
    assert owner is not None, f"{name} is in no layer of docs/architecture.md"
    return LAYERS[owner]


def is_face(name: str, target: str) -> bool:
    """Whether ``target`` is a package face above ``name`` (an ``__init__`` a submodule runs through)."""
    return name.startswith(target + ".")


@pytest.mark.parametrize("name", sorted(MODULES))
def test_imports_go_down_the_layers(name):
    upward = [t for t in sorted(GRAPH[name]) if not is_face(name, t) and layer_of(t) > layer_of(name)]
    assert not upward, f"{name} (layer {layer_of(name)}) imports from higher layers: {upward}"


def test_no_modules_import_each_other_in_a_circle():
    edges = {n: {t for t in ts if not is_face(n, t) and not is_face(t, n)} for n, ts in GRAPH.items()}
    state: dict[str, int] = {}
    circles = []

    def visit(node, trail):
        state[node] = 1
        for nxt in sorted(edges[node]):
            if state.get(nxt) == 1:
                circles.append(trail[trail.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, trail + [nxt])
        state[node] = 2

    for start in sorted(edges):
        if start not in state:
            visit(start, [start])
    assert not circles, "import circles: " + "; ".join(" -> ".join(c) for c in circles)
