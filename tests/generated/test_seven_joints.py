"""A 7-joint arm end to end: derive with --joints 7 into a temporary tree, verify the identities
there, compile the kernel with the strict flags, and run the C closed loop against the CasADi
one on a Franka Panda (modified DH, tool) with a camera on its flange."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from vsgen.runtime.backends.c_backend import CBackend
from vsgen.runtime.backends.casadi_backend import CasadiBackend
from vsgen.runtime.backends.manifest import load_manifest
from vsgen.runtime.backends.numpy_backend import NumpyBackend
from vsgen.runtime.model import kinematics
from vsgen.runtime.model.robots import ARMS

pytestmark = pytest.mark.integration
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wno-unused-parameter"]
PANDA = ARMS["panda"]
Q_D = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])


@pytest.fixture(scope="module")
def tree(derived_tree):
    return derived_tree(joints=7)


def test_manifest_records_seven_joints(tree):
    m = load_manifest(tree)
    assert m.n_joints == 7 and m.n_points == 4
    Pi = m.config("camera_in_hand")["functions"]["Pi"]
    assert {i["name"]: i["shape"] for i in Pi["inputs"]}["J_r"] == [6, 7]
    assert Pi["outputs"][0]["shape"] == [8, 7]


def test_verify_passes_with_seven_joints():
    proc = subprocess.run([sys.executable, "-m", "vsgen", "verify", "--joints", "7", "--json"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "random 7-joint chain" in proc.stdout


def test_seven_joint_kernel_compiles_strict(tree, tmp_path):
    for cfg in ("camera_in_hand", "fixed_camera"):
        for src in (f"vsgen_{cfg}_kernel.c", f"vsgen_{cfg}_functions.c"):
            proc = subprocess.run(["cc", *STRICT, "-c", str(tree / cfg / src), f"-I{tree / cfg}",
                                   "-o", str(tmp_path / f"{src}.o")], capture_output=True, text=True)
            assert proc.returncode == 0 and not proc.stderr, proc.stderr


def _camera_on_flange():
    """A camera looking along the flange's z, four points 0.5 m ahead of it at q_d."""
    A_bar = np.array([[800.0, 0.0, 320.0], [0.0, 800.0, 240.0]])
    R_c, p_c = np.eye(3), np.array([0.0, 0.0, 0.05])
    R, x = kinematics.fkine(Q_D, PANDA)
    s = np.array([[0.05, 0.05, 0.5], [-0.05, 0.05, 0.5], [-0.05, -0.05, 0.5], [0.05, -0.05, 0.5]]).T
    x_p = x[:, None] + R @ s
    c, s_ = np.cos(0.05), np.sin(0.05)
    R_c_hat = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    hats = (A_bar * 1.1, R_c_hat, p_c + 0.01, x_p + 0.01)
    return (A_bar, R_c, p_c, x_p), hats


def test_panda_closed_loop_c_matches_casadi(tree, tmp_path, monkeypatch):
    monkeypatch.setenv("VSGEN_CACHE", str(tmp_path / "cache"))
    m = load_manifest(tree)
    truth, hats = _camera_on_flange()
    q0 = Q_D + np.array([0.05, -0.04, 0.03, 0.05, -0.05, 0.04, -0.03])
    states = {}
    for B in (CBackend, CasadiBackend, NumpyBackend):
        be = B(m, "camera_in_hand")
        assert be.jacob0(q0, PANDA).shape == (6, 7)
        assert np.max(np.abs(be.jacob0(q0, PANDA) - kinematics.jacob0(q0, PANDA))) <= 1e-12
        th = be.theta(*truth)
        R, x = be.fkine(Q_D, PANDA)
        p_d, z_d = be.pixels(*truth, R, x)
        assert np.all(z_d > 0.4)
        if B is NumpyBackend:
            continue
        loop = be.closed_loop(*truth, PANDA, p_d, 1e-4, 2.0, 0.05, 1.0, theta=th)
        st = loop.initial_state(q0, be.theta(*hats), 1e-6 * np.eye(be.n_params))
        for _ in range(20):
            st, info = loop.step(st, 1e-3)
        assert info["u"].shape == (7,) and st.q.shape == (7,)
        states[B.__name__] = st
    c, ref = states["CBackend"], states["CasadiBackend"]
    assert np.max(np.abs(c.q - q0)) > 1e-7                       # the arm moved
    for part in ("q", "theta_hat", "Gamma"):
        a, b = getattr(c, part), getattr(ref, part)
        assert np.max(np.abs(a - b)) <= 1e-9 * np.max(np.abs(b)), part
    assert c.v_theta == pytest.approx(ref.v_theta, rel=1e-9)
