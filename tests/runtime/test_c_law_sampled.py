"""The laws' camera-rate loop in the generated C entry point (``<prefix>_law_sensing_run``,
runtime/backends/c_law_sampled.py) against the Python reference ``PythonLawSampledLoop`` on the
same backend's functions, for every law of runtime/laws/dls.py (compiles: integration).

The run (1.2 s of S1_CAMERA: 30 Hz frames, one frame of latency, 0.5 px noise, 1 px
quantization, lens distortion, joint noise, a joint limit, joint-rate limits, and an image
edge (EDGE) a feature crosses with on_fov_exit = "continue") crosses 36 frames, the end of the
excitation (0.3 s) and the end of the recording window (0.58 s, inside the hold of the frame
at 0.567 s: h_r < h). The C and Python loops agree to 1e-9 relative on every row (u and its
scale to 1e-8, LOOSER) but one: at the frame whose hold contains t_s the recorded-data
estimate (the null vector of S H S) is numerically ill-posed (docs/laws.md: a 1e-14 relative
change of H moves it by up to ~15 %), so the two loops, handed the same H and Θ̂, return
estimates about 1e-4 apart. The comparison is therefore taken in three pieces: from the start
up to that frame's step; that one step from the same state (q, Γ, H to 1e-9, Θ̂ to 1e-2); and
from the C's state after it to the end (1e-9 again).

Mutations seen to fail (2026-12-21, not committed): the expm's Taylor term divided by j + 1
(hybrid, q 7e-2 apart) and h_r = h at the window's end (dls_history, dls_excite: H 3e-2).
"""
from __future__ import annotations

import numpy as np
import pytest

from vsgen.runtime import scenario as sc
from vsgen.runtime.backends import law_sampled
from vsgen.runtime.backends.c_law_sampled import CLawSampledLoop
from vsgen.runtime.backends.law_sampled import PythonLawSampledLoop
from vsgen.runtime.backends.manifest import load_manifest
from vsgen.runtime.backends.sampled import SAMPLED_ROW_KEYS
from vsgen.runtime.backends.sampling import SensingLayout
from vsgen.runtime.laws.base import LoopFailure
from vsgen.runtime.sim.simulation import Simulation

pytestmark = pytest.mark.integration

LAWS = ("dls", "dls_frozen", "dls_gauge", "dls_history", "dls_excite", "hybrid")
CAMERA = {"integrator.T": 1.2, "monitors.on_fov_exit": "continue",
          "camera.distortion": [0.05, -0.01], "robot.joint_noise_rad": 1e-3,
          "robot.qd_max": 0.8, "robot.q_min": [-3, -3, -3, -3, -3, 0.75],
          "robot.q_max": [3.0] * 6, "controller.excitation_s": 0.3,
          "controller.history_s": 0.58}
# an image edge each law's transient crosses (the start and the goal inside): the DLS laws
# moving faster (|u| up to 3 rad/s, 2 rad/s a joint), dls_history on the image Jacobian L(Θ̂)
# (a wider transient, and the C's other matrix)
FAST = {"controller.u_max": 3.0, "robot.qd_max": 2.0, "camera.height": 335}
EDGE = {"dls": FAST, "dls_frozen": FAST, "dls_gauge": FAST,
        "dls_history": {"camera.height": 350, "controller.matrix": "L",   # and q6 rises:
                        "robot.q_min": [-3.0] * 6, "robot.q_max": [3, 3, 3, 3, 3, 0.85]},
        "dls_excite": {"camera.width": 620}, "hybrid": {"camera.height": 400}}
EXACT_KEYS = ("p_meas", "n_visible", "limit_hits", "proj_active")
TOL = 1e-9
# u (and its scale) solve the damped normal equations: their rounding is the inputs' times the
# condition number of MᵀM + μI, 1.04e-9 measured on dls_history after the jump (L(Θ̂) at the
# wrong estimate); the state they move (q) stays within TOL
LOOSER = {"u": 1e-8, "scale": 1e-8}


def _loops(law: str, over: dict | None = None):
    s = sc.with_overrides(sc.load("S1_CAMERA"), {**CAMERA, "controller.law": law, **EDGE[law],
                                                 **(over or {})})
    ctl = Simulation(s, backend="c").controller
    c = ctl.loop()
    assert isinstance(c, CLawSampledLoop)
    return ctl, c, PythonLawSampledLoop(ctl.be, s, c.plan, c.opts)


def _jump_step(ctl, loop) -> int | None:
    """The step of the frame whose hold contains t_s (None: no recorded-data estimate)."""
    o, plan = loop.opts, loop.plan
    if o.estimator != "history" or o.history_s <= 0:
        return None
    t = plan.frame_steps * ctl.dt
    n = int(np.flatnonzero((t < o.history_s) & (o.history_s <= t + plan.hold_s))[0])
    return int(plan.frame_steps[n])


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = max(float(np.max(np.abs(b))), 1e-300)
    return float(np.max(np.abs(a - b))) / scale


def _agree(lc: dict, lp: dict, what: str) -> None:
    assert set(SAMPLED_ROW_KEYS) <= set(lc)
    for key in SAMPLED_ROW_KEYS:
        if key == "v_theta":
            assert np.isnan(lc[key]).all() and np.isnan(lp[key]).all()
        elif key in EXACT_KEYS:
            assert np.array_equal(lc[key], lp[key]), (what, key)
        else:
            assert _rel(lc[key], lp[key]) <= LOOSER.get(key, TOL), (what, key)


def _states_agree(a, b, tol: float = TOL) -> None:
    for name in ("q", "Gamma", "H"):
        assert _rel(getattr(a, name), getattr(b, name)) <= tol, name
    assert _rel(a.theta_hat, b.theta_hat) <= tol
    aux = SensingLayout(load_manifest().config("camera_in_hand")).aux
    counts = [aux[k] for k in ("k", "frame", "n_proj", "hits", "n_visible")]
    assert np.array_equal(a.aux[counts], b.aux[counts]) and _rel(a.aux, b.aux) <= tol
    assert np.array_equal(a.q_hist, b.q_hist) or _rel(a.q_hist, b.q_hist) <= tol


def test_the_c_backend_runs_the_laws_camera_loop_in_c():
    for law in LAWS:
        assert isinstance(_loops(law)[1], CLawSampledLoop)
    s = sc.with_overrides(sc.load("S1_CAMERA"), {"controller.law": "dls"})
    assert isinstance(Simulation(s, backend="numpy").controller.loop(), PythonLawSampledLoop)


@pytest.mark.parametrize("law", LAWS)
def test_the_c_camera_loop_is_the_python_reference(law):
    ctl, c, py = _loops(law)
    n, dt = round(ctl.scenario.integrator.T / ctl.dt), ctl.dt
    k = _jump_step(ctl, c)
    start = ctl.initial_state(c)
    cut = n if k is None else k
    a, la = c.run(start, dt, cut)
    b, lb = py.run(ctl.initial_state(py), dt, cut)
    _agree(la, lb, "before t_s")
    _states_agree(a, b)
    logs = [la]
    if k is not None:                       # the jump frame from the same state
        a1, l1 = c.run(a, dt, 1)
        b1, m1 = py.run(a.copy(), dt, 1)
        _agree(l1, m1, "the jump step")          # its rows describe the step's start
        for name in ("q", "Gamma", "H"):
            assert _rel(getattr(a1, name), getattr(b1, name)) <= TOL, name
        assert _rel(a1.theta_hat, a.theta_hat) > 1e-3            # it jumped
        assert _rel(a1.theta_hat, b1.theta_hat) < 1e-2           # ill-posed (docstring)
        a2, l2 = c.run(a1, dt, n - k - 1)
        b2, m2 = py.run(a1.copy(), dt, n - k - 1)
        _agree(l2, m2, "after t_s")
        _states_agree(a2, b2)
        logs += [l1, l2]
    rows = {key: np.concatenate([lg[key] for lg in logs]) for key in SAMPLED_ROW_KEYS}
    # what the run crossed: frames, the field of view, a joint limit, the laws' phases
    assert len(rows["q"]) == n and np.unique(rows["p_meas"], axis=0).shape[0] >= 30
    assert rows["n_visible"].min() < 4 and rows["n_visible"].max() == 4
    plan = c.plan
    assert rows["limit_hits"].sum() >= 1 and np.all(rows["q"] >= plan.q_min - 1e-12) \
        and np.all(rows["q"] <= plan.q_max + 1e-12)
    assert np.any(rows["scale"] < 1.0)                  # a saturation or the rate limit acted
    if law == "dls_excite":                             # the excitation, 0.3 s, then DLS
        assert c.opts.excitation_s == 0.3 and c.opts.excitation_amplitude > 0
    if law == "hybrid":                                 # the transpose flow, then the DLS step
        e = rows["p_meas"] - ctl.scenario.p_d
        rms = np.sqrt(np.sum(e * e, axis=1) / rows["n_visible"])
        assert rms.max() > c.opts.switch_px > rms.min()


def test_the_comparison_sees_the_transpose_flow(monkeypatch):
    """The check can fail: the reference holding −k_TMᵀe instead of its flow over the hold
    (transpose_hold_step, ported to C with its expm) parts from the C at once."""
    ctl, c, py = _loops("hybrid")
    monkeypatch.setattr(law_sampled, "transpose_hold_step",
                        lambda M, L_hat, e, k, hold: -k * M.T @ e)
    la = c.run(ctl.initial_state(c), ctl.dt, 40)[1]
    lb = py.run(ctl.initial_state(py), ctl.dt, 40)[1]
    assert _rel(la["u"], lb["u"]) > 1e-3


@pytest.mark.filterwarnings("error::RuntimeWarning")   # rows never written are never read
@pytest.mark.parametrize("entry", ["Gamma", "mu"])
def test_a_failure_in_the_c_is_the_python_loops_loop_failure(entry):
    """After 110 steps Γ gets a NaN (its next frame's Cholesky factor of I/(2h) + W̄ΓW̄ᵀ does
    not exist: return code LAWS_ERR_GAMMA_UPDATE), or, with μ = 0, the frozen law's Θ̂ is set
    to 0 (Π̂ = 0: the damped normal equations are singular, LAWS_ERR_SINGULAR); the C's return
    code surfaces as the LoopFailure the Python loop raises, with the rows before the failed
    step, at the same step."""
    law, over = ("dls", {}) if entry == "Gamma" else ("dls_frozen", {"controller.mu": 0.0})
    ctl, c, py = _loops(law, over)
    st = c.run(ctl.initial_state(c), ctl.dt, 110)[0]       # the next frame at step 133
    p = st.n_params
    if entry == "Gamma":
        st.x[6 + 1 + p] = np.nan
    else:
        st.x[6 + 1:6 + 1 + p] = 0.0
    failures = []
    for loop in (c, py):
        with pytest.raises(LoopFailure) as err:
            loop.run(st.copy(), ctl.dt, 100)
        failures.append(err.value)
    fc, fp = failures
    assert fc.detail == fp.detail
    assert ("Gamma update" if entry == "Gamma" else "damped normal equations") in fc.detail
    assert fc.at == fp.at == 23
    assert set(fc.logs) == set(fp.logs) and len(fc.logs["q"]) == fc.at
    _agree(fc.logs, fp.logs, "before the failure")
    with pytest.raises(LoopFailure):
        c.step(c.run(st.copy(), ctl.dt, fc.at)[0], ctl.dt)
