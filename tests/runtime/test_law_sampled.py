"""The camera-rate loop of the laws beyond the paper's (runtime/backends/law_sampled.py), on
the numpy route: the oracle against the ideal loop with the Euler method, latency, the
recorded data under latency, the excitation at frame rate, bad input, and the command line.

Why the oracle holds: with the camera at the integrator rate (one frame a step, h = dt), no
latency, noise or quantization, the sampled loop holds u over one step, so q⁺ = q + dt·u is the
Euler step of q̇ = u; Θ̂⁺ = Θ̂ + h·Θ̂̇ is the Euler step of the same rate (theta_rate) and
H⁺ = H + hW̄ᵀW̄ the Euler step of Ḣ. The one difference is Γ: exact, (Γ⁻¹ + 2hW̄ᵀW̄)⁻¹, where the
Euler loop takes Γ − 2hΓW̄ᵀW̄Γ; they differ by 4h²ΓW̄ᵀ(W̄ΓW̄ᵀ)W̄Γ + O(h³) per step, so over a
fixed time the two loops differ by O(h) (both are first-order schemes of the same ODE). (The
transpose phase of ``hybrid`` is held as its flow over the hold in the camera loop; the oracle
holds it as −k_TMᵀe, the Euler step, and tests/runtime/test_law_hold_step.py tests the flow.) Hence:
with Θ̂ frozen they agree to round-off; with an estimator the difference halves when dt does
(measured ratios 0.50–0.51 for a Γ(0) that does not depend on dt). A wrong term in the sampled
loop (a sign) makes them solve different equations: the difference no longer shrinks with dt.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from vsgen.runtime import scenario as sc
from vsgen.runtime.backends import law_loop, law_sampled
from vsgen.runtime.backends.law_loop import LawState, recorded_estimate, theta_rate
from vsgen.runtime.backends.law_sampled import PythonLawSampledLoop, excitation_command
from vsgen.runtime.backends.sampled import SAMPLED_ROW_KEYS
from vsgen.runtime.scenario import ScenarioError
from vsgen.runtime.sim.simulation import Simulation

EXACT = {"camera.rate_hz": 1000.0}        # one frame per step of dt = 1 ms, nothing else


def _pair(over: dict, dt: float = 1e-3, T: float = 0.04) -> tuple:
    """The ideal loop (Euler) and the sampled loop at the integrator rate, both run over T."""
    base = sc.with_overrides(sc.load("S1"), {"integrator.T": T, "integrator.dt": dt, **over})
    cam = sc.with_overrides(base, {"camera.rate_hz": 1.0 / dt})
    ideal, sampled = Simulation(base, "numpy").controller, Simulation(cam, "numpy").controller
    li, ls = ideal.loop(), sampled.loop()
    assert isinstance(ls, PythonLawSampledLoop)
    n = round(T / dt)
    a, la = li.run(ideal.initial_state(li), dt, n, "euler")
    b, lb = ls.run(sampled.initial_state(ls), dt, n)
    return a, la, b, lb


def _differences(over: dict, dt: float) -> dict[str, float]:
    """Relative differences of the two loops' motion (q − q0, Θ̂ − Θ̂0), Γ and H at T."""
    a, la, b, _ = _pair(over, dt)
    q0, th0 = la["q"][0], la["theta_hat"][0]

    def rel(x: np.ndarray, y: np.ndarray) -> float:
        scale = float(np.max(np.abs(x)))
        return float(np.max(np.abs(x - y))) / scale if scale > 0 else float(np.max(np.abs(y)))
    return {"q": rel(a.q - q0, b.q - q0), "theta_hat": rel(a.theta_hat - th0, b.theta_hat - th0),
            "Gamma": rel(a.Gamma, b.Gamma), "H": rel(a.H, b.H)}


# a Γ(0) independent of dt ("group" scales it with the sample period), moving Θ̂ by ~6 % in 40 ms
ESTIMATORS = {
    "paper": {"controller.law": "dls"},
    "prediction_gauge": {"controller.law": "dls_gauge"},
    "history_recorded": {"controller.law": "dls_history", "controller.history_s": "all",
                         "controller.history_gain": 1e3, "controller.matrix": "L"},
    "hybrid_switch": {"controller.law": "hybrid", "controller.switch_px": 60.0},
}


def _first_order(over: dict) -> tuple[dict[str, float], dict[str, float]]:
    full = {**over, "controller.gamma0": 1e-6}
    return _differences(full, 1e-3), _differences(full, 5e-4)


@pytest.fixture
def held_transpose(monkeypatch):
    """The transpose law held as −k_TMᵀe (what the Euler ideal loop steps), not as its flow
    over the hold: the oracle checks the rest of the loop; the held flow has its own tests
    (tests/runtime/test_law_hold_step.py)."""
    monkeypatch.setattr(law_sampled, "transpose_hold_step",
                        lambda M, L_hat, e, k, hold: -k * M.T @ e)


@pytest.mark.parametrize("law", ["dls_frozen", "hybrid"])
def test_frozen_estimate_sampled_at_the_integrator_rate_is_the_euler_loop(law, held_transpose):
    _, la, _, lb = _pair({"controller.law": law, "controller.estimator": "frozen"}, T=0.05)
    assert set(SAMPLED_ROW_KEYS) <= set(lb)
    for key in ("q", "u", "p", "p_hat", "z_hat", "theta_hat"):
        assert np.max(np.abs(la[key] - lb[key])) <= 1e-12 * max(1.0, np.max(np.abs(la[key])))
    assert np.array_equal(lb["p_meas"], lb["p"]) and np.isnan(lb["v_theta"]).all()
    assert np.max(np.abs(lb["q"][-1] - lb["q"][0])) > 1e-2        # the arm did move


@pytest.mark.parametrize("case", list(ESTIMATORS))
def test_each_estimator_sampled_at_the_integrator_rate_converges_to_the_euler_loop(case,
                                                                                 held_transpose):
    d1, d2 = _first_order(ESTIMATORS[case])
    keys = ("q", "theta_hat", "Gamma") + (("H",) if case == "history_recorded" else ())
    for key in keys:
        assert 0 < d1[key] < 1e-3, (key, d1)
        assert 0.4 < d2[key] / d1[key] < 0.6, (key, d1[key], d2[key])    # O(dt): halves


def test_the_oracle_detects_a_wrong_sign_of_the_history_term(monkeypatch, held_transpose):
    def flipped(o, W3, Wb, e, pt, th, G, H, Zd, zh):   # −γ_hΓHΘ̂ → +γ_hΓHΘ̂, sampled loop only
        return theta_rate(o, W3, Wb, e, pt, th, G, -H, Zd, zh)
    monkeypatch.setattr(law_sampled, "theta_rate", flipped)
    d1, d2 = _first_order(ESTIMATORS["history_recorded"])
    assert d1["theta_hat"] > 0.1 and d2["theta_hat"] / d1["theta_hat"] > 0.9


def test_the_window_end_jumps_at_the_same_step_with_the_same_data_as_the_ideal_loop(monkeypatch):
    """Both loops hand the recorded-data estimate the same H and Θ̂ at the step crossing t_s.
    (Its outputs are not compared: the null vector of S H S is numerically ill-posed, a 1e-14
    relative change of H moves it by ~15 %; docs/laws.md.)"""
    calls: dict[str, list] = {"ideal": [], "sampled": []}

    def spy(name):
        def estimate(H, S, theta_hat, iterations):
            calls[name].append((H.copy(), theta_hat.copy()))
            return recorded_estimate(H, S, theta_hat, iterations)
        return estimate
    monkeypatch.setattr(law_loop, "recorded_estimate", spy("ideal"))
    monkeypatch.setattr(law_sampled, "recorded_estimate", spy("sampled"))
    over = {"controller.law": "dls_history", "controller.history_s": 0.02, "integrator.T": 0.1,
            "controller.gauge": "none"}
    ctl = Simulation(sc.with_overrides(sc.load("S1"), {**over, **EXACT}), "numpy").controller
    ls = ctl.loop()
    st, _ = ls.run(ctl.initial_state(ls), 1e-3, 19)
    assert st.t < 0.02 < st.t + 1.5e-3 and not calls["sampled"]
    ideal = Simulation(sc.with_overrides(sc.load("S1"), over), "numpy").controller.loop()
    a, _ = ideal.step(LawState(st.x.copy(), 6, st.n_params), 1e-3, "euler")
    b, _ = ls.step(st, 1e-3)
    assert len(calls["ideal"]) == len(calls["sampled"]) == 1
    (Hi, ti), (Hs, ts) = calls["ideal"][0], calls["sampled"][0]
    assert np.max(np.abs(Hi - Hs)) < 1e-12 * np.max(np.abs(Hi)) and np.max(np.abs(Hi)) > 0
    assert np.max(np.abs(ti - ts)) < 1e-12 * np.max(np.abs(ti))
    assert np.array_equal(b.H, Hs) and not np.allclose(b.theta_hat, ts)    # it did jump
    c, _ = ls.step(b, 1e-3)                               # the window is closed: H stays
    assert np.array_equal(c.H, b.H) and len(calls["sampled"]) == 1


def _camera_run(law: str, T: float = 0.3, **over: object) -> tuple:
    s = sc.with_overrides(sc.load("S1"), {"controller.law": law, "integrator.T": T,
                                          "camera.rate_hz": 30.0, **over})
    sim = Simulation(s, "numpy")
    loop = sim.controller.loop()
    n = round(T / sim.dt)
    end, logs = loop.run(sim.controller.initial_state(loop), sim.dt, n)
    return sim, loop, end, logs


def test_latency_delays_the_pixels_the_command_uses():
    sim, loop, _, logs = _camera_run("dls", **{"camera.latency_s": 0.033})
    L, frames = loop.plan.latency_steps, loop.plan.frame_steps
    assert L == 33
    be, s = sim.be, sim.scenario
    for k in frames[(frames >= L) & (frames < len(logs["q"]))][1:5]:
        delayed = logs["p"][k - L]
        assert np.array_equal(logs["p_meas"][k], delayed)
        assert np.max(np.abs(logs["p"][k] - delayed)) > 1.0     # older than the current pixels
        R, xr = be.fkine(logs["q"][k], s.dh)
        M = be.Pi(R, xr, be.jacob0(logs["q"][k], s.dh), delayed, s.p_d, logs["theta_hat"][k])
        u = np.linalg.solve(M.T @ M + np.eye(6), -2.0 * M.T @ (delayed - s.p_d))
        assert np.allclose(logs["u"][k], u * logs["scale"][k], rtol=1e-9, atol=1e-12)
        assert np.array_equal(logs["u"][k + 1], logs["u"][k])   # held between frames


def test_recorded_data_pair_each_image_with_the_pose_it_was_taken_at():
    sim, loop, end, logs = _camera_run("dls_history", **{"camera.latency_s": 0.033,
                                                         "controller.history_s": "all"})
    theta, H = sim.start.theta, end.H
    exact = theta @ H @ theta / (np.trace(H) * theta @ theta)
    assert exact < 1e-12               # W̄(p)Θ = 0 for pixels and pose of one instant
    # the same pixels with the pose at processing time (33 ms later) would not be exact
    be, s, L = sim.be, sim.scenario, loop.plan.latency_steps
    k = int(loop.plan.frame_steps[3])
    R, xr = be.fkine(logs["q"][k], s.dh)
    J = be.jacob0(logs["q"][k], s.dh)
    W = be.regressors(R, xr, J, logs["u"][k], logs["p_meas"][k], s.p_d, logs["p_meas"][k])[1]
    Rc, xc = be.fkine(logs["q"][k - L], s.dh)
    Wc = be.regressors(Rc, xc, J, logs["u"][k], logs["p_meas"][k], s.p_d, logs["p_meas"][k])[1]
    assert np.linalg.norm(W @ theta) > 1e6 * np.linalg.norm(Wc @ theta)


def test_the_excitation_follows_the_designed_motion_at_every_frame():
    T_e, a = 0.2, 0.02
    sim, loop, _, logs = _camera_run("dls_excite", **{"controller.excitation_s": T_e,
                                                      "controller.excitation_amplitude": a})
    q0, w = logs["q"][0], 2 * np.pi * np.arange(1, 7) / T_e
    steps = loop.plan.frame_steps
    for k in steps[steps * sim.dt <= T_e]:
        assert np.allclose(logs["q"][k], q0 + a * np.sin(w * k * sim.dt), atol=1e-12)
    back = int(steps[np.flatnonzero(steps * sim.dt >= T_e)[0]])
    assert np.allclose(logs["q"][back], q0, atol=1e-12)       # whole periods: back at q(0)
    assert not np.allclose(logs["q"][back + 40], q0)          # then the law moves the arm
    o = sim.controller.law_options()
    u = excitation_command(o, 0.19, 0.1, 6)                   # a hold past T_e ends at q_e(T_e)
    assert np.allclose(0.1 * u, a * (np.sin(w * T_e) - np.sin(w * 0.19)))


@pytest.mark.parametrize(("field", "value"), [("estimator", "kalman"), ("gauge", "sphere"),
                                              ("history_s", -1.0), ("matrix", "J")])
def test_a_bad_option_with_a_camera_is_a_field_error_when_read(field, value):
    camera = sc.load("S1_CAMERA")
    with pytest.raises(ScenarioError) as err:
        sc.with_overrides(camera, {"controller.law": "dls_history", f"controller.{field}": value})
    assert err.value.field == f"controller.{field}"


def test_every_dls_law_builds_the_camera_loop_with_a_frame_stability_number():
    camera = sc.load("S1_CAMERA")
    for law in ("dls", "dls_frozen", "dls_gauge", "dls_history", "dls_excite", "hybrid"):
        sim = Simulation(sc.with_overrides(camera, {"controller.law": law}), "numpy")
        assert isinstance(sim.controller.loop(), PythonLawSampledLoop)
        number, what = sim.controller.stability()
        assert what.endswith("h (frame)") and math.isfinite(number)


@pytest.mark.integration
def test_simulate_s1_camera_with_dls_history_reaches_a_verdict(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "vsgen.cli", "simulate", "S1_CAMERA", "--controller",
                        "dls_history", "--out", str(out)], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode in (0, 1), r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["controller"] == "dls_history" and summary["sensing"]["camera"]["rate_hz"] == 30
    assert summary["status"] in r.stdout and summary["law_options"]["estimator"] == "history"
    bad = subprocess.run([sys.executable, "-m", "vsgen.cli", "simulate", "S1_CAMERA", "--controller",
                          "dls_history", "--set", "controller.gauge=sphere", "--out",
                          str(tmp_path / "bad")], capture_output=True, text=True, timeout=600)
    assert bad.returncode == 2 and "controller.gauge" in bad.stderr
    assert not (tmp_path / "bad").exists()


@pytest.mark.integration
def test_the_camera_loop_agrees_on_every_route():
    s = sc.with_overrides(sc.load("S1_CAMERA"), {"controller.law": "dls_excite",
                                                 "controller.excitation_s": 0.1,
                                                 "controller.history_s": 0.2, "integrator.T": 0.3})
    logs = {}
    for be in ("c", "casadi", "numpy"):
        sim = Simulation(s, be)
        loop = sim.controller.loop()
        logs[be] = loop.run(sim.controller.initial_state(loop), sim.dt, 300)[1]
    # until the jump (at the frame of step 167, whose hold contains 0.2 s; then the frame of
    # step 200 uses it): after it the routes part, the recorded estimate is numerically
    # ill-posed (docs/laws.md)
    for be in ("casadi", "numpy"):
        for key in ("q", "u", "p_meas"):
            assert np.allclose(logs[be][key][:200], logs["c"][key][:200], rtol=1e-9, atol=1e-9), \
                (be, key)
        assert np.allclose(logs[be]["theta_hat"][:168], logs["c"]["theta_hat"][:168], rtol=1e-8,
                           atol=1e-10 * np.max(np.abs(logs["c"]["theta_hat"])))
