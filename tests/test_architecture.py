"""The package graph has no cycle, and no function is longer than a screen and a half
(issue 16: one place for each thing). The layers, lowest first, are those of
docs/architecture.md; a module may import from its own layer and below."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "nadare"

#: docs/architecture.md, lowest first. A package may import the packages of lower layers.
LAYERS = [
    {"state"},
    {"operators"},
    {"physics"},
    {"step"},
    {"geometry"},
    {"simulation", "interrupt"},
    {"io"},
    {"analysis"},
    {"scenario", "console"},
    {"runner", "resume", "variants", "api", "nest", "nest_avaframe", "ensemble"},
    {"cli", "__main__"},
]
LAYER = {name: k for k, names in enumerate(LAYERS) for name in names}
MAX_FUNCTION_LINES = 80


def unit(path: Path) -> str:
    """The package (or top-level module) a file belongs to: nadare.<unit>."""
    rel = path.relative_to(SRC)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def imports(path: Path) -> set[str]:
    """The nadare units a file imports, at any depth (also inside functions)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for name in names:
            parts = name.split(".")
            if parts[0] == "nadare" and len(parts) > 1:
                out.add(parts[1])
    return out


def graph() -> dict[str, set[str]]:
    g: dict[str, set[str]] = {}
    for path in SRC.rglob("*.py"):
        u = unit(path)
        if u == "__init__":
            continue
        g.setdefault(u, set()).update(i for i in imports(path) if i != u)
    return g


def test_every_unit_has_a_layer():
    assert set(graph()) <= set(LAYER), set(graph()) - set(LAYER)


def test_imports_only_go_down_the_layers():
    """A unit imports only units of its own layer or lower (test_no_cycle: and within a
    layer, without a cycle)."""
    bad = [
        f"{u} -> {d}"
        for u, deps in sorted(graph().items())
        for d in sorted(deps)
        if LAYER.get(d, len(LAYERS)) > LAYER[u]
    ]
    assert not bad, "imports against the layers: " + ", ".join(bad)


def test_no_cycle():
    g = graph()
    seen, stack = set(), []

    def visit(u: str) -> None:
        if u in stack:
            raise AssertionError("import cycle: " + " -> ".join([*stack[stack.index(u) :], u]))
        if u in seen:
            return
        stack.append(u)
        for d in g.get(u, ()):
            visit(d)
        stack.pop()
        seen.add(u)

    for u in g:
        visit(u)


def test_no_function_is_longer_than_80_lines():
    long = []
    for path in sorted(SRC.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(SRC)}:{node.lineno} {node.name} ({n})")
    assert not long, "functions over 80 lines: " + ", ".join(long)


def test_runner_fits_on_a_few_screens():
    assert len((SRC / "runner.py").read_text().splitlines()) < 150
