"""Write an INPUT-form scenario dict as TOML text with comments (floats at full precision, so
that reading the text back gives the same numbers)."""
from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

__all__ = ["to_toml"]


def _value(v: Any, indent: str = "") -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"TOML scenario values must be finite, got {v!r}")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # a TOML basic string
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, (list, tuple)):
        if v and all(isinstance(x, (list, tuple)) for x in v):  # a matrix: one row a line
            inner = indent + "    "
            rows = ",\n".join(inner + _value(x, inner) for x in v)
            return "[\n" + rows + ",\n" + indent + "]"
        return "[" + ", ".join(_value(x, indent) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def _table(path: str, t: Mapping[str, Any], comments: Mapping[str, str], out: list[str]) -> None:
    subtables = {k: v for k, v in t.items() if isinstance(v, Mapping) and
                 not (path == "robot" and k in ("base", "tool"))}
    if path:
        out.append("")
        if path in comments:
            out.extend("# " + line for line in comments[path].splitlines())
        out.append(f"[{path}]")
    for k, v in t.items():
        if k in subtables:
            continue
        note = comments.get(f"{path}.{k}".strip("."))
        if note:
            out.extend("# " + line for line in note.splitlines())
        out.append(f"{k} = {_value(v)}")
    for k, v in subtables.items():
        _table(f"{path}.{k}".strip("."), v, comments, out)


def to_toml(d: Mapping[str, Any], comments: Mapping[str, str] | None = None,
            header: str = "") -> str:
    """TOML text of ``d``; ``comments`` maps a table (``"points"``) or a key (``"start.q0"``)
    to the comment written above it; ``header`` opens the file."""
    out = ["# " + line if line else "#" for line in header.splitlines()]
    _table("", d, comments or {}, out)
    return "\n".join(out).lstrip("\n") + "\n"
