"""The package's house rules: subpackages in layers, each importing only those below it, and
no import cycle between modules, counting the imports inside functions."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

LAYERS = (
    "kernels",
    "model",
    "io",
    "analysis",
    "dynamics",
    "viz",
    "run",
    "campaign",
    "bench",
    "cli",
)
"""Subpackages of ``tiloop``, lowest first: each may import only itself and those before it."""

ROOTS = {"tiloop": REPO / "tiloop", "tiloop.kernels": REPO / "kernels", "tiloop.viz": REPO / "viz"}


def _modules() -> dict[str, Path]:
    found = {}
    for package, root in ROOTS.items():
        for path in root.rglob("*.py"):
            parts = path.relative_to(root).with_suffix("").parts
            if parts[0] in ("data", "scenes") and package == "tiloop":
                continue
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join((package, *parts))] = path
    return found


MODULES = _modules()


def _imports(name: str, path: Path) -> list[tuple[str, int, bool]]:
    """(imported tiloop module, line, inside a function) for every import in ``path``."""
    tree = ast.parse(path.read_text())
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []

    def visit(node: ast.AST, nested: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = nested or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                continue  # annotations only
            if isinstance(child, ast.Import):
                out.extend((a.name, child.lineno, nested) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    base = ".".join(package.split(".")[: len(package.split(".")) - child.level + 1])
                    base = f"{base}.{child.module}" if child.module else base
                for a in child.names:
                    full = f"{base}.{a.name}"
                    out.append((full if full in MODULES else base, child.lineno, nested))
            visit(child, inner)

    visit(tree, False)
    return [(m, line, nested) for m, line, nested in out if m.split(".")[0] == "tiloop"]


def _layer(module: str) -> int | None:
    parts = module.split(".")
    return LAYERS.index(parts[1]) if len(parts) > 1 and parts[1] in LAYERS else None


def _graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for name, path in MODULES.items():
        targets = set()
        for module, _, _ in _imports(name, path):
            while module not in MODULES and "." in module:
                module = module.rpartition(".")[0]
            if module in MODULES and module != name:
                targets.add(module)
        graph[name] = targets
    return graph


def test_each_layer_imports_only_those_below():
    wrong = []
    for name, path in MODULES.items():
        own = _layer(name)
        if own is None:
            continue
        for module, line, _ in _imports(name, path):
            other = _layer(module)
            if other is not None and other > own:
                wrong.append(f"{path.relative_to(REPO)}:{line} imports {module}")
    assert not wrong, "\n".join(wrong)


def test_no_import_cycle():
    graph = _graph()
    # a package's __init__ importing its own modules is not a cycle through them
    state: dict[str, int] = {}
    cycles = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if nxt.startswith(node + "."):
                continue
            if state.get(nxt) == 1:
                cycles.append(" -> ".join(stack[stack.index(nxt) :] + [nxt]))
            elif nxt not in state:
                visit(nxt, stack)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [])
    assert not cycles, "\n".join(cycles)


@pytest.mark.parametrize("name", sorted(n for n in MODULES if _layer(n) is not None))
def test_imports_inside_functions_say_why(name):
    """An import of tiloop's inside a function keeps a heavy or optional dependency (Taichi,
    matplotlib, rerun, Dask) out of what does not need it, and says so on its line."""
    path = MODULES[name]
    lines = path.read_text().splitlines()
    silent = [
        f"{path.relative_to(REPO)}:{line} {lines[line - 1].strip()}"
        for module, line, nested in _imports(name, path)
        if nested and "#" not in lines[line - 1]
    ]
    assert not silent, "\n".join(silent)
