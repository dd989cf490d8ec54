"""Data flows one way: derive -> generated -> runtime -> studies. A static (AST) check of every
import under runtime/ (including lazy imports inside functions), and one under derive/."""
from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FORBIDDEN = {
    "runtime": ("vsgen.derive", "vsgen.studies", "sympy", "symengine"),
    "derive": ("vsgen.runtime", "vsgen.studies"),
    "generated": ("vsgen.derive", "vsgen.runtime", "vsgen.studies", "sympy", "symengine"),
}
# the package each layer folder is installed as (relative imports are resolved against it)
PACKAGE = {"runtime": "vsgen.runtime", "derive": "vsgen.derive", "generated": "vsgen.generated"}


def imported_modules(path: Path, layer: str) -> list[tuple[int, str]]:
    """Every module ``path`` imports, as absolute dotted names, with its line number."""
    rel = path.relative_to(ROOT / layer).with_suffix("")
    package = ".".join([PACKAGE[layer], *rel.parts[:-1]])
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                parts = parts[: len(parts) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            found += [(node.lineno, f"{base}.{a.name}" if not node.module else base)
                      for a in node.names]
    return found


def violations(layer: str) -> list[str]:
    bad = []
    for path in sorted((ROOT / layer).rglob("*.py")):
        for line, mod in imported_modules(path, layer):
            if any(mod == f or mod.startswith(f + ".") for f in FORBIDDEN[layer]):
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {mod}")
    return bad


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_layer_imports_only_what_is_upstream(layer):
    assert violations(layer) == []


def test_the_check_sees_lazy_and_relative_imports(tmp_path, monkeypatch):
    """Mutation: a lazy import inside a function and a relative import that climbs into
    another layer are both caught."""
    fake = tmp_path / "runtime" / "sim"
    fake.mkdir(parents=True)
    (fake / "bad.py").write_text("def f():\n    import sympy\n    from ...studies import bench\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    assert violations("runtime") == ["runtime/sim/bad.py:2 imports sympy",
                                     "runtime/sim/bad.py:3 imports vsgen.studies"]
