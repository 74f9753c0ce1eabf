"""The package's layout: imports flow downwards through the layers, no module imports in a circle.

Every import counts, also those inside functions (call-time imports), so a cycle cannot hide in
one. The layers, lowest first, are those of ``docs/data-flow.md``. Folders stay small (at most
12 modules, ``io/`` under 3,650 lines), functions too (at most 80 lines), and ``tests/`` mirrors
the package.
"""

import ast
import re
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "eetrack"
TESTS = Path(__file__).resolve().parent

DATA_FLOW = PACKAGE.parents[1] / "docs" / "data-flow.md"


def _documented_layers() -> tuple[str, ...]:
    """The layers, lowest first, as the one table of ``docs/data-flow.md`` lists them."""
    rows = re.findall(r"^\| `([a-z_]+)(?:/|\.py)` \|", DATA_FLOW.read_text(), flags=re.M)
    return tuple(rows)


#: lowest first: a module may import its own layer and those before it, never those after
LAYERS = _documented_layers()
MAX_LINES = 600
MAX_FOLDER_MODULES = 12
MAX_IO_LINES = 3650
MAX_FUNCTION_LINES = 80
#: the cross-cutting tests at ``tests/``'s root: whole runs through several layers, the layout
END_TO_END = {"test_golden", "test_reproducibility", "test_bad_input", "test_user_data",
              "test_layout", "test_compare_pose2sim"}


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


def _long_functions(source: str) -> dict[str, int]:
    """The functions and methods (at any depth) of ``source`` over ``MAX_FUNCTION_LINES`` lines,
    from ``def`` to their last line, with their lengths."""
    return {node.name: node.end_lineno - node.lineno + 1 for node in ast.walk(ast.parse(source))
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
            and node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES}


def test_no_function_over_80_lines():
    long = {f"{p.relative_to(PACKAGE).as_posix()}:{name}": n for p in PACKAGE.rglob("*.py")
            for name, n in _long_functions(p.read_text()).items()}
    assert long == {}


def test_the_function_rule_sees_a_long_function():
    body = "".join(f"    x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES - 1))
    assert _long_functions(f"def short():\n{body}") == {}
    nested = f"class A:\n    def long(self):\n    {body}        y = 0\n"
    assert _long_functions(nested.replace("\n    x", "\n        x")) == {
        "long": MAX_FUNCTION_LINES + 1}


def _packages() -> list[Path]:
    return [p.parent for p in PACKAGE.rglob("__init__.py")]


def test_no_folder_has_more_than_12_modules():
    counts = {p.relative_to(PACKAGE.parent).as_posix(): len(
        [m for m in p.glob("*.py") if m.name != "__init__.py"]) for p in _packages()}
    assert {k: v for k, v in counts.items() if v > MAX_FOLDER_MODULES} == {}


def test_io_holds_under_3650_lines():
    lines = sum(len(p.read_text().splitlines()) for p in (PACKAGE / "io").rglob("*.py"))
    assert lines < MAX_IO_LINES, lines


def _tested_name_exists(folder: Path, stem: str) -> bool:
    """``test_<name>`` or ``test_<name>_<aspect>``, where ``<name>`` is a module or package of
    ``folder``."""
    name = stem.removeprefix("test_")
    names = {p.stem for p in folder.glob("*.py") if p.name != "__init__.py"}
    names |= {p.name for p in folder.iterdir() if (p / "__init__.py").exists()}
    return any(name == n or name.startswith(f"{n}_") for n in names)


def test_the_tests_mirror_the_package():
    misplaced = []
    for path in TESTS.rglob("test_*.py"):
        where = path.parent.relative_to(TESTS)
        folder = PACKAGE / where
        if where == Path(".") and path.stem in END_TO_END:
            continue
        if not (folder / "__init__.py").exists() or not _tested_name_exists(folder, path.stem):
            misplaced.append(path.relative_to(TESTS).as_posix())
    assert misplaced == []
    assert {p.stem for p in TESTS.glob("test_*.py")} >= END_TO_END


def test_test_folders_are_packages():
    """Same-named test files in two folders stay two modules (``tests.motion.test_prior``...)."""
    folders = {p.parent for p in TESTS.rglob("test_*.py")}
    assert sorted(str(f) for f in folders if not (f / "__init__.py").exists()) == []


def test_the_mirror_rule_sees_a_misplaced_test(tmp_path):
    (tmp_path / "a.py").write_text("")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "__init__.py").write_text("")
    assert _tested_name_exists(tmp_path, "test_a") and _tested_name_exists(tmp_path, "test_a_fast")
    assert _tested_name_exists(tmp_path, "test_sub")
    assert not _tested_name_exists(tmp_path, "test_b")
    assert not _tested_name_exists(tmp_path, "test_ab")
