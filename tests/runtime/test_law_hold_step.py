"""The transpose law held over a camera frame as its flow on the model
(runtime/backends/law_sampled.py: transpose_hold_step, expm) and its use in the laws' camera loop
(the transpose phase of ``hybrid``, runtime/backends/law_sampled.py).

Why: on S1_CAMERA/S2_CAMERA the held −k_TMᵀe has k_T·h·max|eig(LMᵀ)| = 37 / 50 at 30 Hz,
against the explicit-Euler limit 2: its fast modes grow every frame (the runs left the image).
The held flow u = −k_TMᵀē, ē the model's mean error over the hold, moves the model exactly as
the continuous law would, e + hL̂u = exp(−hk_TL̂Mᵀ)e, so no mode of the model grows."""
from __future__ import annotations

import numpy as np
import pytest

from vsgen.runtime import scenario as sc
from vsgen.runtime.backends.law_sampled import expm, transpose_hold_step
from vsgen.runtime.sim.simulation import Simulation


def _eig_expm(X: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eig(X)
    return ((V * np.exp(w)) @ np.linalg.inv(V)).real


def test_expm_matches_the_eigen_decomposition():
    rng = np.random.default_rng(3)
    for scale in (1e-3, 1.0, 40.0):
        X = rng.standard_normal((9, 9)) * scale / 3
        ref = _eig_expm(X)
        assert np.max(np.abs(expm(X) - ref)) < 1e-11 * np.max(np.abs(ref))
    assert np.array_equal(expm(np.zeros((3, 3))), np.eye(3))


def _start(name: str):
    s = sc.with_overrides(sc.load(name), {"controller.law": "hybrid"})
    sim = Simulation(s, "numpy")
    c, st, be = sim.controller, sim.controller.start, sim.be
    L_hat = np.asarray(be.interaction(st.R_r, st.x_r, st.J, st.p0, st.theta_hat0), float)
    M = c._matrix(st.R_r, st.x_r, st.J, st.p0, st.theta_hat0)
    return sim, M, L_hat, st.p0 - s.p_d, c.law_options().k_transpose


@pytest.mark.parametrize("name", ["S1_CAMERA", "S2_CAMERA"])
def test_the_held_flow_contracts_the_model_where_the_held_transpose_step_grows(name):
    _, M, L_hat, e, k = _start(name)
    h = 1 / 30
    A = h * k * L_hat @ M.T
    assert np.max(np.abs(np.linalg.eigvals(A))) > 20          # far past the Euler limit 2
    u = transpose_hold_step(M, L_hat, e, k, h)
    after = e + h * L_hat @ u
    assert np.allclose(after, _eig_expm(-A) @ e, rtol=0, atol=1e-9 * np.linalg.norm(e))
    assert np.linalg.norm(after) < np.linalg.norm(e)
    plain = e - A @ e                                          # the held −k_TMᵀe
    assert np.linalg.norm(plain) > 5 * np.linalg.norm(e)


def test_the_held_flow_is_the_transpose_law_to_first_order_in_the_hold():
    _, M, L_hat, e, k = _start("S1_CAMERA")
    ref = -k * M.T @ e
    d = [np.linalg.norm(transpose_hold_step(M, L_hat, e, k, h) - ref) / np.linalg.norm(ref)
         for h in (1e-5, 5e-6)]
    assert 0 < d[0] < 1e-2 and 0.45 < d[1] / d[0] < 0.55


def test_the_camera_loop_holds_the_transpose_phase_as_its_flow():
    s = sc.with_overrides(sc.load("S1_CAMERA"), {"controller.law": "hybrid",
                                                 "integrator.T": 0.2})
    sim = Simulation(s, "numpy")
    loop = sim.controller.loop()
    _, logs = loop.run(sim.controller.initial_state(loop), sim.dt, 200)
    be, k_T = sim.be, sim.controller.law_options().k_transpose
    checked = 0
    for k in loop.plan.frame_steps[1:5]:
        pm, q, th = logs["p_meas"][k], logs["q"][k], logs["theta_hat"][k]
        e = pm - s.p_d
        assert np.sqrt(e @ e / 4) > 20.0                       # the transpose phase
        R, xr = be.fkine(q, s.dh)
        J = be.jacob0(q, s.dh)
        M = np.asarray(be.Pi(R, xr, J, pm, s.p_d, th), float)
        L_hat = np.asarray(be.interaction(R, xr, J, pm, th), float)
        h = float(loop.plan.hold_s[np.searchsorted(loop.plan.frame_steps, k)])
        u = transpose_hold_step(M, L_hat, e, k_T, h)
        assert np.allclose(logs["u"][k], u * logs["scale"][k], rtol=1e-9, atol=1e-12)
        assert not np.allclose(logs["u"][k], -k_T * M.T @ e * logs["scale"][k], rtol=1e-3)
        checked += 1
    assert checked == 4
