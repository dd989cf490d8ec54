"""Comparing two generated trees: the file sums of the manifest and ``vsgen derive --check``'s
report of what differs (one line per changed, missing or extra file)."""
from __future__ import annotations

import filecmp
import hashlib
from pathlib import Path


def file_sums(out: Path) -> dict[str, str]:
    """The sha256 of every generated file (relative POSIX path), manifest.json excluded."""
    return {p.relative_to(out).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(out.rglob("*"))
            if p.is_file() and "__pycache__" not in p.parts and p.name != "manifest.json"}


MAX_CHECK_LINES = 50


def _first_difference(old: bytes, new: bytes) -> str:
    """Where two files first differ: a line number for multi-line text, else a byte offset."""
    offset = next((i for i, (x, y) in enumerate(zip(old, new, strict=False)) if x != y), min(len(old), len(new)))
    if old.count(b"\n") > 1 and new.count(b"\n") > 1:
        line = old[:offset].count(b"\n") + 1
        return f"first difference at line {line}"
    return f"first difference at byte {offset}"


def compare(a: Path, b: Path) -> list[str]:
    """Differences between the tree ``a`` and the fresh tree ``b``: one line per changed,
    missing or extra file (sizes, first differing line or byte), at most MAX_CHECK_LINES."""
    def files(root: Path) -> set[Path]:
        return {p.relative_to(root) for p in root.rglob("*")
                if p.is_file() and "__pycache__" not in p.parts}
    fa, fb = files(a), files(b)
    lines = [f"extra: {rel} (not written by vsgen derive)" for rel in sorted(fa - fb)]
    lines += [f"missing: {rel}" for rel in sorted(fb - fa)]
    for rel in sorted(fa & fb):
        if not filecmp.cmp(a / rel, b / rel, shallow=False):
            old, new = (a / rel).read_bytes(), (b / rel).read_bytes()
            lines.append(f"changed: {rel} ({len(old)} bytes, fresh {len(new)} bytes; "
                         f"{_first_difference(old, new)})")
    if len(lines) > MAX_CHECK_LINES - 1:
        rest = len(lines) - (MAX_CHECK_LINES - 2)
        lines = lines[:MAX_CHECK_LINES - 2] + [f"... and {rest} more"]
    return lines
