"""Module and function size: no module under derive/, runtime/, studies/ or vsgen/ (generated/
excepted) over 400 lines, no function over 60 lines (decorators excluded, docstring included).

ALLOWED lists what is being split on other branches right now, each with its reason; an entry
that no longer exceeds its limit fails too, so the list only shrinks."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LAYERS = ("derive", "runtime", "studies", "vsgen")
MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 60

# (module path, function name or None for the module itself): why it is allowed for now
ALLOWED: dict[tuple[str, str | None], str] = {
}


def oversized(source: str, path: str) -> list[tuple[str, str | None, int]]:
    """(path, function or None, lines) for the module and every function over its limit."""
    found: list[tuple[str, str | None, int]] = []
    lines = len(source.splitlines())
    if lines > MAX_MODULE_LINES:
        found.append((path, None, lines))
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            length = (node.end_lineno or node.lineno) - node.lineno + 1
            if length > MAX_FUNCTION_LINES:
                found.append((path, node.name, length))
    return found


def _modules() -> list[Path]:
    return sorted(p for layer in LAYERS for p in (ROOT / layer).rglob("*.py")
                  if "generated" not in p.relative_to(ROOT).parts)


def test_the_layers_have_modules():
    assert len(_modules()) > 50


def test_no_module_or_function_is_too_long():
    found = [hit for p in _modules()
             for hit in oversized(p.read_text("utf-8"), p.relative_to(ROOT).as_posix())]
    too_long = [f"{path}{'' if fn is None else ':' + fn} has {n} lines"
                for path, fn, n in found if (path, fn) not in ALLOWED]
    assert not too_long, "split these (modules <= 400 lines, functions <= 60):\n" + "\n".join(too_long)
    stale = sorted(set(ALLOWED) - {(path, fn) for path, fn, _ in found}, key=str)
    assert not stale, f"within the limits now, remove from ALLOWED: {stale}"


@pytest.mark.parametrize("body_lines, flagged", [(MAX_FUNCTION_LINES - 1, False),
                                                  (MAX_FUNCTION_LINES, True)])
def test_a_long_function_is_found(body_lines, flagged):
    """The check can fail: a function of 61 lines (def + 60) is reported, one of 60 is not."""
    source = "def f():\n" + "    x = 1\n" * body_lines
    assert bool(oversized(source, "m.py")) is flagged


def test_a_long_module_is_found():
    assert oversized("x = 1\n" * (MAX_MODULE_LINES + 1), "m.py") == [("m.py", None, MAX_MODULE_LINES + 1)]
    assert oversized("x = 1\n" * MAX_MODULE_LINES, "m.py") == []
