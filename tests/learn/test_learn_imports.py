"""``learn`` imports flow one way: no module imports one that imports it back (at any depth, function-level
imports included), and nothing in ``forceopt`` imports ``learn``."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _imports(path: Path, package: str) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            if node.module == package:  # from learn import train
                found |= {f"{package}.{a.name}" for a in node.names}
            elif node.module.startswith(package + "."):
                found.add(node.module)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith(package + ".")}
    return found


def _graph(package: str) -> dict[str, set[str]]:
    modules = {}
    for p in (ROOT / package).rglob("*.py"):
        parts = p.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        modules[name] = p
    return {m: {i for i in _imports(p, package) if i in modules and i != m} for m, p in modules.items()}


def test_learn_has_no_import_cycle():
    graph = _graph("learn")
    state: dict[str, int] = {}

    def visit(m, stack):
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(n):] + [n]))
            if n not in state:
                visit(n, stack + [n])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])


def test_forceopt_never_imports_learn():
    offenders = [str(p.relative_to(ROOT)) for p in (ROOT / "forceopt").rglob("*.py")
                 if any(i == "learn" or i.startswith("learn.") for i in _imports(p, "learn"))]
    assert not offenders
