"""N = 5 feature points end to end without new code: derive into a temporary tree (p = 147, not
a multiple of the kernel's 8-wide blocks), compile the kernel with the strict flags, and run the
C closed loop against the CasADi one."""
import subprocess
import sys

import numpy as np
import pytest

from vsgen.runtime import scenario as sc
from vsgen.runtime.backends.c_backend import CBackend
from vsgen.runtime.backends.casadi_backend import CasadiBackend
from vsgen.runtime.backends.manifest import load_manifest
from vsgen.runtime.model import kinematics

pytestmark = pytest.mark.integration

STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wno-unused-parameter"]


@pytest.fixture(scope="module")
def tree(derived_tree):
    return derived_tree(points=5)


def test_five_point_kernel_compiles_strict(tree, tmp_path):
    for cfg in ("camera_in_hand", "fixed_camera"):
        src = tree / cfg / f"vsgen_{cfg}_kernel.c"
        proc = subprocess.run(["cc", *STRICT, "-c", str(src), f"-I{tree / cfg}", "-o",
                               str(tmp_path / f"{cfg}.o")], capture_output=True, text=True)
        assert proc.returncode == 0 and not proc.stderr, proc.stderr


def test_five_point_closed_loop_c_matches_casadi(tree, tmp_path, monkeypatch):
    monkeypatch.setenv("VSGEN_CACHE", str(tmp_path / "cache"))
    m = load_manifest(tree)
    assert m.config("camera_in_hand")["sizes"] == {"p": 147, "r1": 26, "r2": 13, "N": 5}
    s = sc.load("S1")
    x_p = np.column_stack([s.x_p, s.x_p.mean(axis=1) + [0.0, 0.0, 0.01]])
    x_p_hat = np.column_stack([s.x_p_hat, x_p[:, 4] + 0.02])
    R, x = kinematics.fkine(s.q_d, s.dh)
    states = {}
    for B in (CBackend, CasadiBackend):
        be = B(m, "camera_in_hand")
        th = be.theta(s.A_bar, s.R_c, s.p_c, x_p)
        p_d, _ = be.pixels(s.A_bar, s.R_c, s.p_c, x_p, R, x)
        loop = be.closed_loop(s.A_bar, s.R_c, s.p_c, x_p, s.dh, p_d, 1e-4, 11.0, 0.05, 1.0, theta=th)
        st = loop.initial_state(s.q0, be.theta(s.A_bar_hat, s.R_c_hat, s.p_c_hat, x_p_hat),
                                1e-6 * np.eye(be.n_params))
        for _ in range(20):
            st, _info = loop.step(st, 1e-3)
        tt = th - st.theta_hat
        assert st.v_theta == pytest.approx(float(tt @ np.linalg.solve(st.Gamma, tt)), rel=1e-9)
        assert np.array_equal(st.Gamma, st.Gamma.T)
        states[B.__name__] = st.x
    c, ref = states["CBackend"], states["CasadiBackend"]
    for sl in (slice(0, 6), slice(6, 6 + 147), slice(6 + 147, -1)):
        assert np.max(np.abs(c[sl] - ref[sl])) <= 1e-9 * np.max(np.abs(ref[sl]))
