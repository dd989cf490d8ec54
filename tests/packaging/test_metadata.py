"""What an installed vsgen carries: a version, a licence, type information, the two ways to
start it, and every optional dependency declared as an extra."""
from __future__ import annotations

import subprocess
import sys
import tomllib
from importlib import metadata, resources
from pathlib import Path

import vsgen
from vsgen.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_version_is_the_installed_metadata(capsys) -> None:
    assert vsgen.__version__ == metadata.version("vsgen")
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"vsgen {vsgen.__version__}"


def test_python_m_vsgen(tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, "-m", "vsgen", "--help"], capture_output=True,
                          text=True, cwd=tmp_path, timeout=60)
    assert done.returncode == 0, done.stderr
    for cmd in ("simulate", "plot", "sweep", "report", "verify"):
        assert f"  {cmd}" in done.stdout
    bad = subprocess.run([sys.executable, "-m", "vsgen", "frobnicate"], capture_output=True,
                         text=True, cwd=tmp_path, timeout=60)
    assert bad.returncode == 2 and "unknown command" in bad.stderr


def test_py_typed_and_license() -> None:
    assert resources.files("vsgen").joinpath("py.typed").is_file()
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License")
    assert tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["license"] == {"text": "MIT"}


def test_optional_dependencies_are_extras() -> None:
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    want = {"sweep": "dask", "parquet": "pyarrow", "frames": "pandas", "robots": "roboticstoolbox"}
    for extra, pkg in want.items():
        assert any(req.startswith(pkg) for req in extras[extra]), extra
    assert "xarray" in " ".join(extras["frames"])
    assert extras["all"] == ["vsgen[sweep,parquet,frames,robots]"]
    # every optional import in the code names its extra in the message
    for path, extra in ((ROOT / "runtime/io/frames.py", "vsgen[frames]"),
                        (ROOT / "studies/sweep_exec.py", "vsgen[sweep]")):
        assert extra in path.read_text(), path
