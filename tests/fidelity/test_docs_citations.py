"""Every ``docs/<file>.md#anchor`` cited in the repository names a file and a heading that exist."""
import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CITE = re.compile(r"docs/([\w.-]+\.md)(?:#([\w-]+))?")
SKIP = {".git", "generated", "build", "dist"}


def _anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[^\w\s-]", "", heading.strip().lower())
    return re.sub(r"\s", "-", text)


def _anchors(path: Path) -> set[str]:
    return {_anchor(m.group(1)) for m in re.finditer(r"^#+\s+(.+)$", path.read_text("utf-8"), re.M)}


def _project_files():
    """The files git tracks (a virtual environment inside the checkout is not ours), or every
    file outside hidden and build folders where git is not available."""
    try:
        out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                             check=True, timeout=60).stdout.split()
        return [ROOT / f for f in out]
    except (OSError, subprocess.SubprocessError):
        return [p for p in ROOT.rglob("*")
                if not any(part.startswith(".") or part in SKIP
                           for part in p.relative_to(ROOT).parts)]


def _sources():
    for p in _project_files():
        if p.suffix in {".py", ".md", ".toml", ".in"} and p.is_file() \
                and not SKIP & set(p.relative_to(ROOT).parts):
            yield p


def test_cited_docs_and_anchors_exist():
    cited = 0
    for src in _sources():
        for m in CITE.finditer(src.read_text("utf-8", errors="replace")):
            target = ROOT / "docs" / m.group(1)
            assert target.is_file(), f"{src.relative_to(ROOT)} cites missing docs/{m.group(1)}"
            if m.group(2):
                assert m.group(2) in _anchors(target), (
                    f"{src.relative_to(ROOT)} cites docs/{m.group(1)}#{m.group(2)}: no such heading")
            cited += 1
    assert cited >= 5


def test_anchor_rule_matches_github():
    assert _anchor("Frames and Jacobian") == "frames-and-jacobian"
    assert _anchor("Erratum 7") == "erratum-7"
