"""The laws' closed loop on the three routes: the generated C (laws.c), and the numpy loop on
the CasADi and on the printed-numpy functions, held together over RK4 steps; the C command
solves the damped normal equations; the comparison catches a changed damping."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vsgen.runtime import scenario as sc
from vsgen.runtime.backends.law_loop import CLawLoop, PythonLawLoop, recorded_estimate
from vsgen.runtime.sim.simulation import Simulation

pytestmark = pytest.mark.integration   # compiles the generated C

CASES = {   # law and [controller] fields: every option of the loop is exercised
    "dls": {},
    "dls_gauge": {"matrix": "L"},
    "dls_history": {"history_gain": 5.0},   # the continuous recorded-data term
    "dls_excite": {"excitation_s": 0.3, "excitation_amplitude": 0.01},   # recording
    "hybrid": {"switch_px": 20.0, "estimator": "frozen"},
}
STEPS = 20


def _sim(law: str, backend: str) -> Simulation:
    s = sc.with_overrides(sc.load("S1"), {f"controller.{k}": v for k, v in CASES[law].items()})
    return Simulation(s, backend, controller=law)


def _run(law: str, backend: str):
    ctl = _sim(law, backend).controller
    loop = ctl.loop()
    return loop, loop.run(ctl.initial_state(loop), 1e-3, STEPS)


@pytest.mark.parametrize("law", sorted(CASES))
def test_c_casadi_and_numpy_routes_agree(law):
    c_loop, (xc, logc) = _run(law, "c")
    assert isinstance(c_loop, CLawLoop)
    for backend in ("casadi", "numpy"):
        loop, (x, logs) = _run(law, backend)
        assert isinstance(loop, PythonLawLoop)
        scale = np.maximum(np.abs(xc.x), 1.0)
        assert np.max(np.abs(x.x - xc.x) / scale) < 1e-9, (backend, law)
        for key in ("u", "p", "p_hat", "z_hat", "theta_hat"):
            assert np.allclose(logs[key], logc[key], rtol=1e-9, atol=1e-9), (backend, law, key)
    if law == "dls_gauge":   # the gauge keeps |Θ̂| up to the integrator's O(dt²) drift
        n0 = np.linalg.norm(logc["theta_hat"][0])
        assert np.linalg.norm(xc.theta_hat) == pytest.approx(n0, rel=1e-8)
        assert np.linalg.norm(logc["theta_hat"][-1] - logc["theta_hat"][0]) > 1e-6 * n0
    if law == "dls_excite":   # H = ∫W̄(p)ᵀW̄(p) recorded, Θ in its null space (W̄(p)Θ = 0)
        theta = _sim(law, "c").theta
        assert np.linalg.norm(xc.H @ theta) < 1e-9 * np.linalg.norm(xc.H) * np.linalg.norm(theta)
        assert np.linalg.norm(xc.H @ xc.theta_hat) > 1e-6 * np.linalg.norm(xc.H) * np.linalg.norm(theta)


def test_the_window_end_puts_theta_hat_on_the_recorded_ray():
    # 0.3 s of excitation (all six joints, whole periods), then the recorded-data estimate
    s = sc.with_overrides(sc.load("S1"), {"controller.excitation_s": 0.3,
                                          "controller.history_s": 0.3,
                                          "controller.excitation_amplitude": 0.01})
    sim = Simulation(s, "c", controller="dls_excite")
    loop = sim.controller.loop()
    before, _ = loop.run(sim.controller.initial_state(loop), 1e-3, 299)
    after, _ = loop.run(before, 1e-3, 2)
    theta = sim.theta

    def residual(v):
        return np.linalg.norm(v - (v @ theta) / (theta @ theta) * theta) / np.linalg.norm(theta)
    assert residual(before.theta_hat) > 0.2 and residual(after.theta_hat) < 0.02
    assert np.linalg.norm(after.theta_hat) == pytest.approx(np.linalg.norm(before.theta_hat), rel=1e-6)
    # the same estimate in numpy from the C's recorded H (inverse iteration is sensitive to
    # rounding in the ill-determined directions: agreement to 1e-2, both on the ray)
    ref = recorded_estimate(after.H, loop.opts.theta_scale, before.theta_hat, 200)
    assert np.linalg.norm(ref - after.theta_hat) < 1e-2 * np.linalg.norm(ref)


def test_the_c_command_solves_the_damped_normal_equations():
    sim = _sim("dls", "c")
    loop = sim.controller.loop()
    st = sim.controller.initial_state(loop)
    info = loop.evaluate(st)
    M = sim.be.Pi(sim.start.R_r, sim.start.x_r, sim.start.J, info["p"], sim.scenario.p_d,
                  st.theta_hat)
    o = loop.opts
    rhs = -o.k * M.T @ info["e"]
    residual = (M.T @ M + o.mu * np.eye(6)) @ (info["u"] / info["scale"]) - rhs
    assert np.max(np.abs(residual)) < 1e-9 * np.max(np.abs(rhs))
    # the undamped step differs measurably: μ matters where Π̂ is weak
    u0 = np.linalg.solve(M.T @ M, rhs)
    assert np.max(np.abs(u0 - info["u"] / info["scale"])) > 1e-4 * np.max(np.abs(u0))


def test_the_route_comparison_catches_a_changed_damping():
    _, (xc, _) = _run("dls", "c")
    loop = _sim("dls", "numpy").controller.loop()
    loop.opts = dataclasses.replace(loop.opts, mu=loop.opts.mu * 1.01)
    x, _ = loop.run(_sim("dls", "numpy").controller.initial_state(loop), 1e-3, STEPS)
    assert np.max(np.abs(x.x - xc.x) / np.maximum(np.abs(xc.x), 1.0)) > 1e-9
