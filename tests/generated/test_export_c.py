"""`vsgen export-c`: the CMake project builds warning-free, its example loop prints the first
applied q̇ of `vsgen simulate`, and bad input ends with one line and exit code 2."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from vsgen.runtime.io import export_c

CMAKE = shutil.which("cmake")
WARN = "-Wall -Wextra -Wpedantic -Werror -Wno-unused-parameter"


def _vsgen(*args, env=None, cwd=None):
    return subprocess.run([sys.executable, "-m", "vsgen", *args], capture_output=True, text=True,
                          env=env, cwd=cwd)


def test_dir_that_is_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "a_file"
    f.write_text("x")
    assert export_c.export_c_main([str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "a_file" in err[0] and "not a directory" in err[0]


def test_unknown_configuration_is_refused(tmp_path, capsys):
    assert export_c.export_c_main([str(tmp_path / "out"), "--configuration", "eye_to_hand"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "eye_to_hand" in err[0] and "camera_in_hand" in err[0]
    assert not (tmp_path / "out").exists()


def test_not_a_generated_tree_is_refused(tmp_path, capsys):
    assert export_c.export_c_main([str(tmp_path / "out"), "--generated", str(tmp_path)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_templates_keep_cmake_variables(tmp_path):
    text = (export_c.TEMPLATES / "CMakeLists.txt.in").read_text()
    assert "${CMAKE_CURRENT_SOURCE_DIR}" in text


@pytest.mark.integration
@pytest.mark.skipif(CMAKE is None, reason="needs cmake (pip install cmake)")
@pytest.mark.parametrize("cfg, scenario", [("camera_in_hand", "S1"), ("fixed_camera", "S2")])
def test_example_prints_the_simulators_first_u(tmp_path, monkeypatch, cfg, scenario):
    monkeypatch.setenv("VSGEN_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "export"
    proc = _vsgen("export-c", str(out), "--configuration", cfg)
    assert proc.returncode == 0, proc.stderr
    for name in ("CMakeLists.txt", "vsgen_example.c", "vsgen_start.h", f"vsgen_{cfg}_kernel.h"):
        assert (out / name).is_file(), name
    source = (out / "vsgen_example.c").read_text()
    assert "malloc" not in source and f"vsgen_{cfg}_estimator_update" in source
    build = tmp_path / "build"
    subprocess.run([CMAKE, "-S", str(out), "-B", str(build), f"-DCMAKE_C_FLAGS={WARN}"],
                   check=True, capture_output=True)
    made = subprocess.run([CMAKE, "--build", str(build)], capture_output=True, text=True)
    assert made.returncode == 0, made.stdout[-3000:] + made.stderr[-3000:]
    assert list(build.glob(f"libvsgen_{cfg}.a")), "the static library target"
    ran = subprocess.run([str(build / "vsgen_example")], capture_output=True, text=True, check=True)
    lines = ran.stdout.strip().splitlines()
    assert len(lines) == 1
    u_example = np.array(json.loads(lines[0])["u"])
    run = tmp_path / "run"
    sim = _vsgen("simulate", scenario, "--T", "0.01", "--out", str(run), "--no-figures")
    assert sim.returncode == 0, sim.stderr
    with np.load(run / "trajectory.npz") as t:
        u_sim = t["u"][0]
    assert u_example.shape == (6,)
    assert np.max(np.abs(u_example - u_sim)) <= 1e-9, (u_example, u_sim)
