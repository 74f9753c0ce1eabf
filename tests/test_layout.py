"""The package's layout: imports flow downwards through the layers, no module imports in a circle.

Every import counts, also those inside functions (call-time imports), so a cycle cannot hide in
one. The layers, lowest first, are those of ``docs/data-flow.md``.
"""

import ast
import re
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "eetrack"

DATA_FLOW = PACKAGE.parents[1] / "docs" / "data-flow.md"


def _documented_layers() -> tuple[str, ...]:
    """The layers, lowest first, as the one table of ``docs/data-flow.md`` lists them."""
    rows = re.findall(r"^\| `([a-z_]+)(?:/|\.py)` \|", DATA_FLOW.read_text(), flags=re.M)
    return tuple(rows)


#: lowest first: a module may import its own layer and those before it, never those after
LAYERS = _documented_layers()
MAX_LINES = 600


def _modules() -> dict[str, Path]:
    return {".".join(("eetrack", *p.relative_to(PACKAGE).with_suffix("").parts))
            .removesuffix(".__init__"): p for p in PACKAGE.rglob("*.py")}


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The eetrack modules ``name`` imports (every import statement, at any depth)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parts, base] if base else parts)
            targets = [base] + [f"{base}.{alias.name}" for alias in node.names]
        else:
            continue
        found.update(t for t in targets if t in known)
    found.discard(name)
    return found


def _layer(name: str) -> int:
    return LAYERS.index(name.split(".")[1])


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, set(modules)) for name, path in modules.items()
            if name != "eetrack"}


def test_the_documented_layers_are_the_package_folders():
    folders = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}
    modules = {p.stem for p in PACKAGE.glob("*.py") if p.name != "__init__.py"}
    assert len(LAYERS) == len(set(LAYERS)) >= 10
    assert set(LAYERS) == folders | modules, sorted(set(LAYERS) ^ (folders | modules))


def test_every_module_belongs_to_a_layer(graph):
    assert all(name.split(".")[1] in LAYERS for name in graph), sorted(graph)


def test_imports_flow_downwards(graph):
    upward = [f"{a} -> {b}" for a, targets in graph.items() for b in targets
              if b != "eetrack" and _layer(b) > _layer(a)]
    assert upward == []


def test_no_import_cycle(graph):
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    cycles = []

    def visit(node, path):
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                cycles.append(" -> ".join([*path[path.index(nxt):], nxt]))
            elif nxt not in state:
                visit(nxt, [*path, nxt])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert cycles == []


def test_the_layout_detector_sees_a_cycle_and_an_upward_import(tmp_path):
    pkg = tmp_path / "eetrack"
    (pkg / "geometry").mkdir(parents=True)
    (pkg / "geometry" / "a.py").write_text("def f():\n    from eetrack.inference import b\n")
    (pkg / "inference").mkdir()
    (pkg / "inference" / "b.py").write_text("from ..geometry import a\n")
    known = {"eetrack.geometry.a", "eetrack.inference.b", "eetrack.inference", "eetrack.geometry"}
    a = _imports("eetrack.geometry.a", pkg / "geometry" / "a.py", known)
    b = _imports("eetrack.inference.b", pkg / "inference" / "b.py", known)
    assert "eetrack.inference.b" in a and "eetrack.geometry.a" in b
    assert _layer("eetrack.inference.b") > _layer("eetrack.geometry.a")


def test_small_modules_and_a_thin_top_level():
    sizes = {p.relative_to(PACKAGE).as_posix(): len(p.read_text().splitlines())
             for p in PACKAGE.rglob("*.py")}
    assert {k: v for k, v in sizes.items() if v > MAX_LINES} == {}
    top = sorted(p.name for p in PACKAGE.glob("*.py") if p.name != "__init__.py")
    assert len(top) <= 4, top
    subpackages = [p for p in PACKAGE.iterdir() if (p / "__init__.py").exists()]
    assert len(subpackages) >= 5
