"""The built wheel is complete and works on its own: built with pip, installed with its
dependencies (and the ``frames`` extra) into a fresh venv without system site-packages, and run
from a folder outside the checkout."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LAYERS = ("vsgen", "derive", "generated", "runtime", "studies")
pytestmark = pytest.mark.e2e


def _tracked_package_files() -> set[str]:
    """Every file the package ships, named as in the wheel (``derive/x`` -> ``vsgen/derive/x``)."""
    try:
        out = subprocess.run(["git", "ls-files", *LAYERS], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        out = [str(p.relative_to(ROOT)) for layer in LAYERS for p in (ROOT / layer).rglob("*")
               if p.is_file() and "__pycache__" not in p.parts]
    return {f if f.startswith("vsgen/") else f"vsgen/{f}" for f in out}


def _run(cmd: list[str], cwd: Path, env: dict[str, str], timeout: float = 900) -> str:
    done = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, \
        f"{cmd}: exit {done.returncode}\n{done.stdout[-2000:]}\n{done.stderr[-4000:]}"
    return done.stdout


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    dist = tmp_path_factory.mktemp("dist")
    env = dict(os.environ)
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(ROOT)],
         dist, env)
    (whl,) = dist.glob("vsgen-*.whl")
    return whl


def test_wheel_holds_every_package_file(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = sorted(_tracked_package_files() - names)
    assert not missing, f"not in the wheel: {missing[:20]}"
    for must in ("vsgen/runtime/backends/c_backend.py", "vsgen/derive/templates/kernel.c.in",
                 "vsgen/runtime/scenario/builtin/S1.toml", "vsgen/generated/manifest.json",
                 "vsgen/py.typed"):
        assert must in names
    assert any(n.endswith("licenses/LICENSE") or n.endswith("/LICENSE") for n in names)


def test_installed_wheel_runs_outside_the_checkout(wheel: Path, tmp_path: Path) -> None:
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True, clear=True)       # no system site-packages
    bin_ = env_dir / "bin"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env.update(PATH=f"{bin_}{os.pathsep}{env.get('PATH', '')}", VSGEN_CACHE=str(tmp_path / "cache"))
    work = tmp_path / "elsewhere"
    work.mkdir()
    _run([str(bin_ / "python"), "-m", "pip", "install", "-q", f"{wheel}[frames]"], work, env, 1500)
    where = _run([str(bin_ / "python"), "-c", "import vsgen, os; print(os.path.dirname(vsgen.__file__))"],
                 work, env)
    assert Path(where.strip()).is_relative_to(env_dir), where   # the wheel, not the checkout
    assert _run([str(bin_ / "vsgen"), "--version"], work, env).startswith("vsgen ")
    assert "simulate" in _run([str(bin_ / "python"), "-m", "vsgen", "--help"], work, env)
    _run([str(bin_ / "vsgen"), "simulate", "S1", "--out", str(work / "run"), "--quiet"], work, env)
    summary = json.loads((work / "run" / "summary.json").read_text())
    assert summary["status"] == "converged", summary["status"]
    assert (work / "run" / "camera_path_3d.png").is_file()
    out = _run([str(bin_ / "vsgen"), "verify"], work, env, 1500)
    assert " 0 failed" in out
    shape = _run([str(bin_ / "python"), "-c", "import vsgen; r = vsgen.simulate('S1'); "
                  "print(r.to_dataframe().shape)"], work, env)
    assert shape.strip() == f"({summary['samples']}, 169)"
