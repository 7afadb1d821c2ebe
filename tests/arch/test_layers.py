"""The package's layers (docs/architecture.md): imports point down only, and no module imports itself
back through others. Read from the source with `ast`, so a lazy import inside a function counts too."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "pvi_cosim"

#: top to bottom; a module may import its own layer and the layers below it
LAYERS = ["app", "io", "engines", "cosim", "design", "analysis", "scenario", "signals", "fmi", "toolchain", "core"]
#: layers of the same height, which must not import each other
SIDEWAYS = {("fmi", "toolchain"), ("toolchain", "fmi")}


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in PACKAGE.rglob("*.py")}


def _imports(path: Path) -> set[str]:
    """pvi_cosim modules imported by `path` (absolute imports only: the package uses no relative ones).
    `from a import b` counts as importing `a.b` when that is a module, else `a`."""
    modules = _modules()
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom) and node.level:
            raise AssertionError(f"{path}: relative import; the package imports absolutely")
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("pvi_cosim"):
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                found.add(sub if sub in modules else node.module)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("pvi_cosim"))
    return found


def _graph() -> dict[str, set[str]]:
    files = _modules()
    return {m: {i for i in _imports(p) if i in files and i != m} for m, p in files.items()}


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in LAYERS else None


def test_imports_point_down_the_layers():
    wrong = []
    for module, imported in _graph().items():
        src = _layer(module)
        for target in imported:
            dst = _layer(target)
            if src is None or dst is None or src == dst:
                continue
            if (src, dst) in SIDEWAYS or LAYERS.index(dst) < LAYERS.index(src):
                wrong.append(f"{module} -> {target}")
    assert not wrong, "imports against the layers: " + "; ".join(sorted(wrong))


def test_no_import_circles():
    graph = _graph()
    # the facade re-exports lazily (PEP 562) and is imported by nobody inside the package
    assert not [m for m, imported in graph.items() if "pvi_cosim" in imported and m != "pvi_cosim.__main__"]
    graph.pop("pvi_cosim", None)
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph.get(m, ())):
            if n.startswith("pvi_cosim.") and not n.rsplit(".", 1)[0] == m and n in graph:
                if state.get(n) == 1:
                    cycle = stack[stack.index(n):] + [n]
                    pytest.fail("import circle: " + " -> ".join(cycle))
                if n not in state:
                    visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_the_checker_sees_a_wrong_way_import(tmp_path):
    """The rules catch what they guard: a core module importing the app layer is reported."""
    assert _layer("pvi_cosim.core.errors") == "core"
    assert LAYERS.index("app") < LAYERS.index("core")
    probe = tmp_path / "probe.py"
    probe.write_text("from pvi_cosim.app.runner import run_scenario\n")
    assert "pvi_cosim.app.runner" in _imports(probe)
