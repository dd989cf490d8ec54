"""Every tracked file outside generated/ stands on its own: no "NOTES" (a file the repository
does not have), no issue numbers or references to an issue, no machine-local paths."""
from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TEXT = {".py", ".md", ".toml", ".in", ".c", ".h", ".txt", ".cfg", ".json", ".yml", ".yaml", ""}
RULES = {
    "cites NOTES": re.compile(r"\bNOTES\b"),
    "cites an issue": re.compile(r"\b(?:[Ii]ssues?|ISSUES?)\b"),
    "has a machine-local path": re.compile(r"(?<![\w.])/(?:work|home|Users|root|mnt|tmp)/\w"),
}
# .gitignore may name local folders (ignoring them is its purpose); this file spells the rules
EXEMPT = {".gitignore", "tests/fidelity/test_hygiene.py"}


def problems(text: str) -> list[str]:
    """The rules ``text`` breaks, with the offending line."""
    return [f"{rule}: {line.strip()[:100]}" for line in text.splitlines()
            for rule, pattern in RULES.items() if pattern.search(line)]


def _tracked() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                             check=True, timeout=60).stdout.split()
    except (OSError, subprocess.SubprocessError):
        pytest.skip("git is not available: the tracked files are not known")
    return [ROOT / f for f in out
            if not f.startswith("generated/") and f not in EXEMPT and Path(f).suffix in TEXT]


def test_no_dangling_notes_issue_or_local_path():
    files = [p for p in _tracked() if p.is_file()]
    assert len(files) > 100
    bad = {p.relative_to(ROOT).as_posix(): found for p in files
           if (found := problems(p.read_text("utf-8", errors="replace")))}
    assert not bad, bad


@pytest.mark.parametrize("line", ["see " + "NOTES" + ".md", "as in " + "issue" + " 7",
                                  "fixed in " + "Issues" + " #12", "the " + "issue" + "'s command",
                                  "open('" + "/work" + "/shared/x')", "'" + "/home" + "/me/y'"])
def test_each_rule_can_fail(line):
    assert problems(line)


@pytest.mark.parametrize("line", ["docs/conventions.md#frames-and-jacobian", "notes = []", "a/tmp/b",
                                  "a tissue", "color '#1f77b4'", "tmp_path / 'work' / 'x'"])
def test_ordinary_text_passes(line):
    assert not problems(line)
