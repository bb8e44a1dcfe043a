"""The report package's modules import on their own, and each only from those before it:
document (nothing from nadare) <- run_data <- run_report, comparison."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import nadare.analysis.report.document as document

PACKAGE = "nadare.analysis.report"
# module -> the package's modules it may import
LAYERS = {
    "document": set(),
    "run_data": {"document"},
    "run_report": {"document", "run_data"},
    "comparison": {"document", "run_data"},
}


def _python(code: str) -> str:
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def _nadare_imports(path: Path) -> set[str]:
    """Every nadare module named by an import statement in ``path`` (nested ones too)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return {n for n in names if n.split(".")[0] == "nadare"}


def test_each_module_imports_alone_and_document_needs_nothing_from_nadare():
    for name in LAYERS:
        _python(f"import {PACKAGE}.{name}")
    # the document module on its own (loaded from its file, so the package's __init__,
    # which imports every module, does not run) brings in no nadare module at all
    loaded = _python(
        "import importlib.util, sys\n"
        f"spec = importlib.util.spec_from_file_location('document_alone', {document.__file__!r})\n"
        "module = importlib.util.module_from_spec(spec)\n"
        "sys.modules['document_alone'] = module\n"
        "spec.loader.exec_module(module)\n"
        "module.Doc('t').markdown()\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'nadare'))\n"
    )
    assert loaded.strip() == "[]"
    # no cycles: each module imports only the modules before it in LAYERS
    here = Path(document.__file__).parent
    for name, allowed in LAYERS.items():
        inside = {m for m in _nadare_imports(here / f"{name}.py") if m.startswith(PACKAGE)}
        assert inside <= {f"{PACKAGE}.{a}" for a in allowed}, (name, inside)
    assert _nadare_imports(here / "document.py") == set()
