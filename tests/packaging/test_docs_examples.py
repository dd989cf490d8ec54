"""The README's "Python API" example and the example script run as written."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HEADING = "## Python API"


def python_api_blocks() -> tuple[Path, list[str]]:
    """The ```python blocks of the README's "Python API" section (docs/python-api.md if the
    README has no such section)."""
    for path in (ROOT / "README.md", ROOT / "docs" / "python-api.md"):
        text = path.read_text(encoding="utf-8") if path.is_file() else ""
        start = text.find(HEADING + "\n")
        if start < 0:
            continue
        nxt = re.search(r"^## ", text[start + len(HEADING):], flags=re.M)
        section = text[start: start + len(HEADING) + (nxt.start() if nxt else len(text))]
        blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
        if blocks:
            return path, blocks
    raise AssertionError(f"no {HEADING!r} section with a python block in README.md or docs/")


def test_the_section_has_an_example() -> None:
    path, blocks = python_api_blocks()
    assert any("vsgen.simulate(" in b for b in blocks), path


@pytest.mark.integration
def test_python_api_example_runs(tmp_path: Path) -> None:
    pytest.importorskip("pandas")
    pytest.importorskip("xarray")
    _, blocks = python_api_blocks()
    env = dict(os.environ, MPLBACKEND="Agg")
    done = subprocess.run([sys.executable, "-c", "\n".join(blocks)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "theta_hat[m12*x3_2]" in done.stdout and "px" in done.stdout
    assert (tmp_path / "feature_errors.png").stat().st_size > 5000


@pytest.mark.integration
def test_example_walkthrough_runs(tmp_path: Path) -> None:
    pytest.importorskip("pandas")
    env = dict(os.environ, MPLBACKEND="Agg")
    done = subprocess.run([sys.executable, str(ROOT / "examples" / "s1_walkthrough.py"),
                           str(tmp_path / "out")], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "status converged" in done.stdout
    names = {p.name for p in (tmp_path / "out").glob("*.png")}
    assert {"image_plane.png", "feature_errors.png", "camera_velocity.png",
            "camera_path_3d.png", "conditioning.png"} <= names
    assert (tmp_path / "out" / "rms.csv").read_text().startswith("t,rms,pred_rms")
