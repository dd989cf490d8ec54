"""The closed-loop simulator on the real backends: short horizons, outputs, bad input, monitors.

The full-length acceptance runs are in test_acceptance.py.
"""
from __future__ import annotations

import io
import json
import math
import subprocess
import sys
import threading
import tomllib

import numpy as np
import pytest

from vsgen.runtime import scenario as sc
from vsgen.runtime.backends import load_backend
from vsgen.runtime.io import simulate_cli
from vsgen.runtime.io.output import PARTIAL_MARKER
from vsgen.runtime.io.simulate_cli import load_source, parse_set, scenario_main, simulate_main
from vsgen.runtime.scenario import ScenarioError
from vsgen.runtime.sim import monitors
from vsgen.runtime.sim.monitors import HealthMonitor, Thresholds, final_status
from vsgen.runtime.sim.simulation import (
    CHUNK_STEPS,
    TRAJECTORY_KEYS,
    Simulation,
    auto_alpha,
    group_gamma0,
    rms_per_point,
    saturate,
    simulate,
)

SHORT = 0.2
FIGURES = {"image_plane.png", "errors.png", "depths.png", "joint_rates.png", "lyapunov.png"}
NPZ_KEYS = {"t", "q", "u", "p", "e", "p_hat", "z", "z_hat", "theta_hat", "V"}


def short(name: str, T: float = SHORT, **over) -> sc.Scenario:
    return sc.with_overrides(sc.load(name), {"integrator.T": T, **over})


@pytest.fixture(scope="module")
def backends():
    cache = {}

    def get(configuration: str, kind: str = "c"):
        if (configuration, kind) not in cache:
            cache[configuration, kind] = load_backend(configuration, backend=kind)
        return cache[configuration, kind]
    return get


def run_cli(argv, tmp_path=None):
    out, err = io.StringIO(), io.StringIO()
    rc = simulate_main(list(argv), stdout=out, stderr=err)
    return rc, out.getvalue(), err.getvalue()


# ------------------------------------------------------------------ backends agree
@pytest.mark.integration   # a whole run on the CasADi route; 20 steps are a unit test of test_backends
@pytest.mark.parametrize("name", ["S1", "S2"])
def test_c_and_casadi_agree_to_1e9(name, backends):
    s = short(name)
    conf = s.configuration
    rc = simulate(s, backends(conf, "c"))
    rk = simulate(s, backends(conf, "casadi"))
    assert rc.backend == "c" and rk.backend == "casadi"
    assert rc.trajectory["t"].size == rk.trajectory["t"].size == round(SHORT / 1e-3) + 1
    for key in ("q", "u", "p", "e", "p_hat", "z", "z_hat", "theta_hat", "V"):
        a, b = rc.trajectory[key], rk.trajectory[key]
        scale = max(float(np.max(np.abs(a))), 1.0)
        assert np.max(np.abs(a - b)) <= 1e-9 * scale, key
    assert rc.status == rk.status


def test_numpy_backend_agrees_too(backends):
    s = short("S1", T=0.05)
    rc = simulate(s, backends(s.configuration, "c"))
    rn = simulate(s, backends(s.configuration, "numpy"))
    for key in ("q", "theta_hat", "p", "V"):
        a, b = rc.trajectory[key], rn.trajectory[key]
        assert np.max(np.abs(a - b)) <= 1e-9 * max(float(np.max(np.abs(a))), 1.0), key


# ------------------------------------------------------------------ the logged trajectory
def test_trajectory_keys_shapes_and_consistency(backends):
    s = short("S1")
    r = simulate(s, backends(s.configuration))
    T = r.trajectory
    n = T["t"].size
    assert set(TRAJECTORY_KEYS) <= set(T) and NPZ_KEYS <= set(T)
    N, p = s.n_points, backends(s.configuration).n_params
    shapes = {"t": (n,), "q": (n, 6), "u": (n, 6), "p": (n, 2 * N), "e": (n, 2 * N),
              "p_hat": (n, 2 * N), "z": (n, N), "z_hat": (n, N), "theta_hat": (n, p),
              "V": (n,), "scale": (n,), "proj_active": (n,), "rms": (n,), "pred_rms": (n,)}
    for k, shape in shapes.items():
        assert T[k].shape == shape, k
        assert np.all(np.isfinite(T[k])), k
    np.testing.assert_allclose(T["t"], np.arange(n) * 1e-3, atol=1e-15)
    np.testing.assert_array_equal(T["q"][0], s.q0)
    np.testing.assert_allclose(T["e"], T["p"] - s.p_d, atol=1e-9)
    np.testing.assert_allclose(T["rms"], rms_per_point(T["e"]), rtol=1e-12)
    assert abs(T["rms"][0] - 86.8) < 0.1 and abs(T["pred_rms"][0] - 253) < 1
    # the logged u is the applied, saturated q̇ and q follows it (RK4 of q̇ = u)
    assert np.max(np.abs(T["u"])) <= s.controller.u_max * (1 + 1e-12)
    dq = np.diff(T["q"], axis=0) / 1e-3
    assert np.median(np.abs(dq - 0.5 * (T["u"][1:] + T["u"][:-1]))) < 1e-4
    # V = ½eᵀZe + ½Θ̃ᵀΓ⁻¹Θ̃ >= ½eᵀZe, and it never increases (relative 1e-9 a step)
    img = 0.5 * np.sum(np.repeat(T["z"], 2, axis=1) * T["e"] ** 2, axis=1)
    assert np.all(T["V"] >= img)
    assert np.all(np.diff(T["V"]) <= 1e-9 * np.abs(T["V"][:-1]))
    assert r.summary["v_increases"] == 0


def test_summary_fields(backends):
    s = short("S1", T=2.5)
    r = simulate(s, backends(s.configuration))
    S = r.summary
    for k in ("status", "rms_final", "rms_at", "t_1px", "t_05px", "t_01px", "pred_rms_final",
              "max_abs_u", "min_z_hat", "min_z", "projection_steps", "sign_flips", "v_increases",
              "events", "wall_s", "backend", "controller", "steps"):
        assert k in S, k
    assert set(S["rms_at"]) == {"0.5", "1", "2"}  # the fixed times <= T
    assert S["rms_at"]["2"] == pytest.approx(r.trajectory["rms"][2000])
    assert S["steps"] == 2500 and S["controller"] == "adaptive" and S["backend"] == "c"
    assert S["rms_final"] == pytest.approx(r.trajectory["rms"][-1])
    assert S["t_1px"] is not None and r.trajectory["rms"][round(S["t_1px"] / 1e-3)] < 1.0
    assert r.trajectory["rms"][round(S["t_1px"] / 1e-3) - 1] >= 1.0
    assert S["t_01px"] is None
    assert S["min_z_hat"] >= s.controller.epsilon
    assert S["status"] == "converged" and S["success"] is True
    json.dumps(S, allow_nan=False, default=float)  # plain data


def test_gamma0_group_rule_hits_its_target(backends):
    s = sc.load("S1")
    sim = Simulation(s, backends(s.configuration))
    be = sim.be
    R_r, x_r = be.fkine(s.q0, s.dh)
    J = be.jacob0(s.q0, s.dh)
    p, _ = be.pixels(s.A_bar, s.R_c, s.p_c, s.x_p, R_r, x_r)
    p_hat, z_hat = be.predict(R_r, x_r, sim.theta_hat0)
    _, Wbar = be.regressors(R_r, x_r, J, np.zeros(6), p, s.p_d, p_hat)
    M = sim.alpha * (Wbar * sim.gamma0_diag) @ Wbar.T / np.repeat(z_hat, 2)[:, None]
    lam = np.max(np.linalg.eigvals(M).real)
    assert lam * s.integrator.dt == pytest.approx(s.controller.gamma0_target, rel=1e-9)
    # larger entries get larger gains: within a group Γ0 is constant, ∝ the group's RMS²
    groups = np.array(be.layout.groups)
    for g in set(be.layout.groups):
        d = sim.gamma0_diag[groups == g]
        rms_g = np.sqrt(np.mean(sim.theta_hat0[groups == g] ** 2))
        np.testing.assert_allclose(d, sim.gamma0_scale * rms_g ** 2, rtol=1e-12)
    # the rule is invariant to the scale of Θ̂ (only the overall factor changes)
    d2, c2, _ = group_gamma0(3 * sim.theta_hat0, list(be.layout.groups), Wbar, 3 * z_hat,
                             sim.alpha, 1e-3, 0.1, 0.05)
    np.testing.assert_allclose(d2 / d2.max(), sim.gamma0_diag / sim.gamma0_diag.max(), rtol=1e-9)


def test_scalar_gamma0_and_auto_alpha(backends):
    s = short("S1", T=0.01, **{"controller.gamma0": 1e-6, "controller.alpha": "auto"})
    sim = Simulation(s, backends(s.configuration))
    np.testing.assert_array_equal(sim.gamma0_diag, np.full(sim.theta.size, 1e-6))
    assert sim.alpha == pytest.approx(auto_alpha(sim.z0, 0.05))
    assert sim.alpha == pytest.approx(1 + np.max(sim.z0) ** 2 / 0.05)
    assert sim.alpha >= np.max(sim.z0)
    r = sim.run()
    assert r.summary["alpha"] == sim.alpha and r.summary["alpha_rule"].startswith("auto")


def test_saturation_helper():
    u, s = saturate(np.array([2.0, -4.0, 1.0]), 1.0)
    np.testing.assert_allclose(u, [0.5, -1.0, 0.25])
    assert s == 0.25
    u2, s2 = saturate(np.array([2.0, -4.0]), 0.0)
    assert s2 == 1.0 and np.array_equal(u2, [2.0, -4.0])


# ------------------------------------------------------------------ baselines
@pytest.mark.parametrize("law", ["ibvs_true", "ibvs_wrong", "transpose_frozen"])
def test_baselines_run(law, backends):
    s = short("S1")
    r = simulate(s, backends(s.configuration), controller=law)
    T = r.trajectory
    assert r.law == law and r.summary["controller"] == law
    assert T["t"].size == round(SHORT / 1e-3) + 1
    assert T["rms"][-1] < T["rms"][0]  # it moves towards the goal
    assert np.max(np.abs(T["u"])) <= 1.0 + 1e-12
    assert np.all(T["theta_hat"] == T["theta_hat"][0])  # Θ̂ frozen / not used
    if law.startswith("ibvs"):
        assert np.all(np.isnan(T["V"])) and r.summary["v_increases"] is None
    else:
        assert np.all(np.isfinite(T["V"]))
    if law == "ibvs_true":
        np.testing.assert_allclose(T["p_hat"], T["p"], atol=1e-8)  # the true Θ predicts p
    if law == "ibvs_wrong":
        assert T["pred_rms"][0] > 100


def test_ibvs_first_step_is_minus_lambda_pinv_L_e(backends):
    s = short("S1", T=0.002, **{"controller.u_max": "none", "controller.ibvs_gain": 0.5})
    be = backends(s.configuration)
    r = simulate(s, be, controller="ibvs_true")
    R_r, x_r = be.fkine(s.q0, s.dh)
    J = be.jacob0(s.q0, s.dh)
    p, _ = be.pixels(s.A_bar, s.R_c, s.p_c, s.x_p, R_r, x_r)
    L = be.interaction(R_r, x_r, J, p, be.theta(s.A_bar, s.R_c, s.p_c, s.x_p))
    u = -0.5 * np.linalg.pinv(np.asarray(L)) @ (p - s.p_d)
    np.testing.assert_allclose(r.trajectory["u"][0], u, rtol=1e-10, atol=1e-12)
    # and = -λ J_r⁺ L_img⁺ e: L = L_img J_r
    L_img = np.asarray(L) @ np.linalg.inv(J)
    np.testing.assert_allclose(u, -0.5 * np.linalg.inv(J) @ np.linalg.pinv(L_img) @ (p - s.p_d),
                               rtol=1e-8, atol=1e-10)


def test_euler_runs_and_differs_from_rk4(backends):
    s = short("S1", T=0.05)
    be = backends(s.configuration)
    a = simulate(s, be)
    b = simulate(sc.with_overrides(s, {"integrator.method": "euler"}), be)
    assert b.summary["method"] == "euler" and b.summary["stability_limit"] == 2.0
    d = np.max(np.abs(a.trajectory["q"][-1] - b.trajectory["q"][-1]))
    assert 0 < d < 1e-3


# ------------------------------------------------------------------ monitors in closed loop
def test_gain_above_stability_limit_is_warned_before_the_run(backends):
    s = short("S1", T=0.01, **{"controller.k": 4e-4})
    r = simulate(s, backends(s.configuration))
    ev = [e for e in r.events if e["kind"] == "gain_above_stability_limit"]
    assert len(ev) == 1 and ev[0]["time"] == 0.0 and ev[0]["value"] > 2.785
    ok = simulate(short("S1", T=0.01), backends(s.configuration))
    assert not [e for e in ok.events if e["kind"] == "gain_above_stability_limit"]
    assert ok.summary["stability_number"] < 2.785


def test_fov_exit_stops_and_names_the_point(backends):
    # a 120° error of R̂_c about the optical axis drives the points out of the image
    s = short("S1", T=1.0, **{"estimate.R_c_axis": [0, 0, 1], "estimate.R_c_angle_deg": 120.0})
    r = simulate(s, backends(s.configuration))
    assert r.status == "fov_exit" and not r.success
    ev = [e for e in r.events if e["kind"] == "fov_exit"]
    assert len(ev) == 1 and 1 <= ev[0]["point"] <= 4
    t_stop = ev[0]["time"]
    assert r.trajectory["t"][-1] == pytest.approx(t_stop) and t_stop < 1.0
    i = ev[0]["point"] - 1
    u, v = r.trajectory["p"][-1, 2 * i], r.trajectory["p"][-1, 2 * i + 1]
    assert not (0 <= u <= 640 and 0 <= v <= 480)
    assert np.all(r.trajectory["rms"] > 0)  # everything up to the stop is kept
    assert r.summary["rms_at"]["1"] is None  # past the stop


def test_alpha_below_max_depth_is_warned_and_V_increase_counted(backends):
    s = short("S1", T=0.1, **{"controller.alpha": 0.3})
    r = simulate(s, backends(s.configuration))
    kinds = [e["kind"] for e in r.events]
    assert "alpha_below_max_depth" in kinds
    assert r.summary["v_increases"] > 0 and r.summary["v_first_increase"] is not None


class _NegatedEstimate:
    """A real backend whose Θ̂(0) comes out on the wrong sign branch (Θ → −Θ)."""

    def __init__(self, be, truth):
        self._be, self._truth = be, truth

    def __getattr__(self, name):
        return getattr(self._be, name)

    def theta(self, A_bar, R_c, p_c, x_p):
        th = self._be.theta(A_bar, R_c, p_c, x_p)
        return th if np.array_equal(A_bar, self._truth) else -th


def test_sign_guard_flips_a_wrong_branch_estimate(backends):
    s = short("S1", T=0.05)
    be = backends(s.configuration)
    ref = simulate(s, be)
    r = simulate(s, _NegatedEstimate(be, s.A_bar))
    assert r.summary["sign_flips"] == 1 and r.summary["sign_flipped_at_start"]
    assert [e for e in r.events if e["kind"] == "sign_flip"][0]["time"] == 0.0
    np.testing.assert_allclose(r.trajectory["q"], ref.trajectory["q"], atol=1e-14)
    off = sc.with_overrides(s, {"controller.sign_guard": False})
    bad = Simulation(off, _NegatedEstimate(be, s.A_bar))
    assert "wrong_sign_branch" in [e["kind"] for e in bad.monitor.events]
    assert np.all(bad.z_hat0 < 0)


# ------------------------------------------------------------------ monitors, unit level
def _mon(**kw) -> HealthMonitor:
    return HealthMonitor(width=640, height=480, n_points=4, dt=1e-3,
                         thresholds=Thresholds(**kw) if kw else None)


P_IN = np.array([100.0, 100.0, 500.0, 100.0, 500.0, 400.0, 100.0, 400.0])
Z = np.full(4, 0.5)
U = np.full(6, 0.1)


def test_monitor_fov_depth_and_divergence():
    m = _mon()
    assert m.sample(0.0, P_IN, Z, 50.0, U, 0.1, 1.0) is None
    p = P_IN.copy()
    p[5] = 481.0  # point 3, v
    assert m.sample(0.001, p, Z, 50.0, U, 0.1, 1.0) == "fov_exit"
    assert m.events[-1]["point"] == 3 and m.events[-1]["time"] == 0.001
    m = _mon()
    z = Z.copy()
    z[1] = -0.01
    assert m.sample(0.0, P_IN, z, 50.0, U, 0.1) == "depth_lost" and m.events[-1]["point"] == 2
    for bad in (dict(V=math.nan), dict(finite=False)):
        m = _mon()
        assert m.sample(0.0, P_IN, Z, 50.0, U, 0.1, **bad) == "diverged"
    m = _mon()
    m.sample(0.0, P_IN, Z, 50.0, U, 0.1)
    assert m.sample(0.001, P_IN, Z, 501.0, U, 0.1) == "diverged"  # > 10 x the initial RMS
    m = _mon()
    p = P_IN.copy()
    p[0] = -2e4
    assert m.sample(0.0, p, Z, 50.0, U, 0.1) == "diverged"  # beyond 1e4 px, not just fov


def test_monitor_chatter_is_divergence():
    m = _mon()
    status = None
    for i in range(60):
        status = m.sample(i * 1e-3, P_IN, Z, 1.0, U * (-1) ** (i // 2), 0.1)
        if status:
            break
    assert status == "diverged" and "reversed direction" in m.events[-1]["detail"]
    smooth = _mon()
    for i in range(2000):  # a slow oscillation (5 Hz) is a solution, not chatter
        u = U * math.cos(2 * math.pi * 5 * i * 1e-3)
        assert smooth.sample(i * 1e-3, P_IN, Z, 1.0, u, float(np.max(np.abs(u)))) is None


def test_monitor_stall_v_and_projection():
    m = _mon()
    tiny = np.full(6, 1e-6)
    for i in range(700):
        m.sample(i * 1e-3, P_IN, Z, 5.0, tiny, 1e-6, V=10.0 - i * 1e-3,
                 proj_active=1 if i < 3 else 0)
    assert m.stalled and m.stall_time == pytest.approx(0.501)
    assert [e["kind"] for e in m.events].count("stalled") == 1
    assert m.projection_steps == 3 and [e["kind"] for e in m.events].count("projection") == 1
    assert m.v_increases == 0
    m.sample(0.7, P_IN, Z, 5.0, tiny, 1e-6, V=11.0)
    assert m.v_increases == 1 and m.v_first_increase == 0.7
    # below tolerance a tiny u is convergence, not a stall
    q = _mon()
    for i in range(700):
        q.sample(i * 1e-3, P_IN, Z, 0.3, tiny, 1e-6)
    assert not q.stalled


def test_monitor_sigma_checks_are_edge_triggered():
    m = _mon()
    J_sing = np.diag([1, 1, 1, 1, 1, 1e-5])
    Pi_ok = np.vstack([np.eye(6), np.zeros((2, 6))])
    for t in (0.0, 0.01, 0.02):
        m.periodic(t, J_sing, Pi_ok)
    m.periodic(0.03, np.eye(6), Pi_ok)
    kinds = [e["kind"] for e in m.events]
    assert kinds.count("J_r_near_singular") == 1
    assert m.sigma_min_J == pytest.approx(1e-5)
    rank5 = Pi_ok.copy()
    rank5[5, 5] = 1e-9
    m.periodic(0.04, np.eye(6), rank5)
    assert [e["kind"] for e in m.events].count("Pi_hat_ill_conditioned") == 1


def test_final_status_rule():
    assert final_status(0.3, None, False) == "converged"
    assert final_status(0.5, None, False) == "converged"
    assert final_status(0.7, None, False) == "ok"
    assert final_status(1.0, None, False) == "not_converged"
    assert final_status(3.0, None, True) == "stalled"
    assert final_status(0.1, "fov_exit", False) == "fov_exit"
    assert final_status(0.1, None, False, interrupted=True) == "interrupted"
    assert final_status(math.nan, None, False) == "diverged"
    assert set(monitors.SUCCESS) == {"converged", "ok"}


def test_event_list_is_capped_but_counted():
    m = _mon(max_events_per_kind=3)
    for i in range(10):
        m.event(i, "v_increase", "x")
    assert len(m.events) == 3 and m.event_counts["v_increase"] == 10


# ------------------------------------------------------------------ interruption
class _StopAfter:
    def __init__(self, n):
        self.n = n

    def is_set(self):
        self.n -= 1
        return self.n < 0


def test_stop_event_interrupts_and_keeps_the_samples(backends):
    s = short("S1")
    r = simulate(s, backends(s.configuration), stop_event=_StopAfter(50))
    assert r.status == "interrupted" and r.summary["interrupted"] and not r.success
    assert r.trajectory["t"].size == 50
    ev = threading.Event()
    ev.set()
    r0 = simulate(s, backends(s.configuration), stop_event=ev)
    assert r0.status == "interrupted" and r0.trajectory["t"].size == 0


def _interrupt_at(monkeypatch, t_stop):
    """Ctrl-C when the monitors get the first chunk of samples from ``t_stop`` on."""
    orig = HealthMonitor.check_rows

    def check_rows(self, rows):
        if rows.t[0] >= t_stop - 1e-12:
            raise KeyboardInterrupt
        return orig(self, rows)
    monkeypatch.setattr(HealthMonitor, "check_rows", check_rows)


@pytest.mark.integration   # a command-line run that draws its figures
def test_ctrl_c_leaves_a_marked_partial_folder(tmp_path, monkeypatch):
    _interrupt_at(monkeypatch, CHUNK_STEPS * 1e-3)      # at the second chunk: one is logged
    out = tmp_path / "run"
    rc, stdout, err = run_cli(["S1", "--T", "0.2", "--out", str(out), "--quiet"])
    assert rc == 130 and "interrupted" in err
    part = tmp_path / "run.partial"
    assert not out.exists() and part.is_dir()
    assert "interrupted" in (part / PARTIAL_MARKER).read_text()
    summary = json.loads((part / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    with np.load(part / "trajectory.npz") as z:
        assert z["t"].size == CHUNK_STEPS and z["t"][-1] == pytest.approx((CHUNK_STEPS - 1) * 1e-3)
    assert (part / "scenario.json").is_file() and (part / "errors.png").is_file()


def test_ctrl_c_while_writing_marks_partial(tmp_path, monkeypatch):
    def boom(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(simulate_cli, "write_run", boom)
    out = tmp_path / "run"
    rc, _, err = run_cli(["S1", "--T", "0.01", "--out", str(out), "--quiet"])
    assert rc == 130 and not out.exists()
    assert (tmp_path / "run.partial" / PARTIAL_MARKER).is_file()


def test_uninterruptible_run_reraises(backends, monkeypatch):
    _interrupt_at(monkeypatch, 0.0)
    s = short("S1")
    with pytest.raises(KeyboardInterrupt):
        Simulation(s, backends(s.configuration)).run(interruptible=False)


# ------------------------------------------------------------------ the command line
@pytest.mark.integration   # two command-line runs, one drawing every figure
def test_cli_writes_a_complete_folder_that_reproduces_the_run(tmp_path):
    out = tmp_path / "s1"
    rc, stdout, err = run_cli(["S1", "--T", "0.2", "--out", str(out)])
    assert rc == 0, err
    names = {p.name for p in out.iterdir()}
    assert {"trajectory.npz", "summary.json", "scenario.json"} | FIGURES <= names
    assert PARTIAL_MARKER not in names and not (tmp_path / "s1.partial").exists()
    assert "status" in stdout and str(out) in stdout and "time to 1 px" in stdout
    with np.load(out / "trajectory.npz") as z:
        assert NPZ_KEYS <= set(z.files)
        assert z["q"].shape == (201, 6) and z["theta_hat"].shape == (201, 120)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["backend"] == "c" and summary["controller"] == "adaptive"
    d = json.loads((out / "scenario.json").read_text())
    for key in ("configuration", "truth", "estimate", "q0", "p_d", "controller", "integrator"):
        assert key in d
    assert set(d["robot"]["dh"]) == {"a", "d", "alpha", "offset"}
    assert set(d["truth"]) == {"A_bar", "R_c", "p_c", "x_p"}
    assert d["run"]["backend"] == "c" and d["run"]["controller"] == "adaptive"
    assert d["integrator"]["T"] == 0.2
    again = load_source(str(out / "scenario.json"))
    assert again == short("S1")
    out2 = tmp_path / "s1again"
    rc2, _, _ = run_cli([str(out / "scenario.json"), "--out", str(out2), "--no-figures",
                         "--quiet"])
    assert rc2 == 0
    with np.load(out / "trajectory.npz") as a, np.load(out2 / "trajectory.npz") as b:
        np.testing.assert_array_equal(a["q"], b["q"])
        np.testing.assert_array_equal(a["theta_hat"], b["theta_hat"])
    assert not {p.name for p in out2.iterdir()} & FIGURES


def test_cli_options_reach_the_run(tmp_path):
    out = tmp_path / "x"
    rc, stdout, err = run_cli(["S2", "--controller", "ibvs_wrong", "--dt", "0.002", "--T", "0.1",
                               "--method", "euler", "--set", "controller.ibvs_gain=0.5",
                               "--set", "controller.u_max=none", "--out", str(out), "--quiet",
                               "--no-figures"])
    assert rc == 0, err
    s = json.loads((out / "summary.json").read_text())
    assert (s["controller"], s["method"], s["dt"], s["steps"]) == ("ibvs_wrong", "euler", 0.002, 50)
    assert s["ibvs_gain"] == 0.5 and s["u_max"] == "none" and s["configuration"] == "fixed_camera"
    d = json.loads((out / "scenario.json").read_text())
    assert d["controller"]["law"] == "ibvs_wrong" and d["integrator"]["method"] == "euler"


def test_cli_casadi_backend(tmp_path):
    out = tmp_path / "k"
    rc, _, err = run_cli(["S1", "--backend", "casadi", "--T", "0.02", "--out", str(out),
                          "--quiet", "--no-figures"])
    assert rc == 0, err
    assert json.loads((out / "summary.json").read_text())["backend"] == "casadi"


BAD = [
    (["--set", "controller.k=-1"], "controller.k"),
    (["--set", "controller.k=0"], "controller.k"),
    (["--set", "camera.fku=0"], "camera.fku"),
    (["--set", "controller.kk=1"], "controller.kk"),
    (["--dt", "0"], "integrator.dt"),
    (["--T", "-1"], "integrator.T"),
    (["--set", "camera.R_c=[[1,0,0],[0,1,0],[0,0,2]]"], "camera.R_c"),
    (["--set", "points.x_p=[[1,0,0],[0,1,0],[0,0,1]]"], "points.x_p"),
    (["--set", "start.q0=[0,0,0]"], "start.q0"),
    (["--set", "start.q0.4=1.2"], "start.q0"),  # a point leaves the image at q0
    (["--set", "controller.law=pid"], "controller.law"),
]


@pytest.mark.parametrize("extra,field", BAD)
def test_cli_rejects_bad_input_before_the_run(extra, field, tmp_path, monkeypatch):
    def never(*a, **k):
        raise AssertionError("the run must not start")
    monkeypatch.setattr(Simulation, "run", never)
    out = tmp_path / "o"
    rc, _, err = run_cli(["S1", "--out", str(out), *extra])
    assert rc == 2
    assert err.startswith("vsgen simulate: ") and f"'{field}'" in err, err
    assert not out.exists() and not (tmp_path / "o.partial").exists()


def test_cli_rejects_bad_files_and_arguments(tmp_path, monkeypatch):
    monkeypatch.setattr(Simulation, "run", lambda *a, **k: pytest.fail("must not run"))
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\n[camera\n")
    rc, _, err = run_cli([str(bad)])
    assert rc == 2 and "not valid TOML" in err
    text = sc.builtin_toml("S1").replace("fku = 800.0", "fku = -800.0")
    neg = tmp_path / "neg.toml"
    neg.write_text(text)
    rc, _, err = run_cli([str(neg)])
    assert rc == 2 and "'camera.fku'" in err and "positive" in err
    behind = tmp_path / "behind.toml"
    behind.write_text(sc.builtin_toml("S1").replace("q0 = [0.27, -0.61, 0.26, -0.24, -1.24, 0.78]",
                                                    "q0 = [3.4, -0.61, 0.26, -0.24, -1.24, 0.78]"))
    rc, _, err = run_cli([str(behind)])
    assert rc == 2 and "'start.q0'" in err
    for argv, what in ((["S3"], "S1, S2"), (["--backend", "fortran"], "fortran"),
                       (["--controller", "pid"], "pid"), (["--set", "novalue"], "FIELD=VALUE"),
                       (["--T", "abc"], "abc")):
        rc, _, err = run_cli(argv)
        assert rc == 2 and what in err, (argv, err)
    garbage = tmp_path / "s.json"
    garbage.write_text("{not json")
    rc, _, err = run_cli([str(garbage)])
    assert rc == 2 and "not valid JSON" in err


def test_cli_refuses_an_existing_folder_unless_forced(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("user data")
    rc, _, err = run_cli(["S1", "--T", "0.01", "--out", str(out), "--quiet", "--no-figures"])
    assert rc == 2 and "not empty" in err and (out / "keep.txt").exists()
    rc, _, err = run_cli(["S1", "--T", "0.01", "--out", str(out), "--quiet", "--no-figures",
                          "--force"])
    assert rc == 0 and not (out / "keep.txt").exists() and (out / "summary.json").exists()


def test_cli_default_folder_under_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, stdout, _ = run_cli(["S1", "--T", "0.01", "--quiet", "--no-figures"])
    assert rc == 0
    made = list((tmp_path / "runs").iterdir())
    assert len(made) == 1 and made[0].name.startswith("S1-") and str(made[0]) in stdout


def test_parse_set_values():
    assert parse_set(["a.b=4e-4", "c=auto", "d=[1, 2]", "e=false", "f = null"]) == \
        {"a.b": 4e-4, "c": "auto", "d": [1, 2], "e": False, "f": None}


def test_vsgen_entry_point_help_and_exit_codes():
    out = subprocess.run([sys.executable, "-m", "vsgen.cli", "simulate", "--help"],
                         capture_output=True, text=True)
    assert out.returncode == 0 and "--backend" in out.stdout and "--set" in out.stdout
    out = subprocess.run([sys.executable, "-m", "vsgen.cli", "simulate", "S1", "--set",
                          "controller.k=-1"], capture_output=True, text=True)
    assert out.returncode == 2 and "controller.k" in out.stderr


def test_simulator_does_not_import_symbolic_packages():
    code = ("import sys, vsgen.runtime.sim.simulation, vsgen.runtime.io.simulate_cli, "
            "vsgen.runtime.sim.monitors;"
            "from vsgen.runtime import scenario as sc;"
            "s = sc.with_overrides(sc.load('S1'), {'integrator.T': 0.005});"
            "vsgen.runtime.sim.simulation.simulate(s, 'c');"
            "vsgen.runtime.sim.simulation.simulate(s, 'c', controller='ibvs_true');"
            "print(sorted(m for m in ('sympy', 'symengine', 'casadi') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# ------------------------------------------------------------------ vsgen scenario
def test_scenario_command_prints_the_builtin_toml(tmp_path):
    for name in ("S1", "s2"):
        out, err = io.StringIO(), io.StringIO()
        assert scenario_main([name], stdout=out, stderr=err) == 0
        text = out.getvalue()
        assert text == sc.builtin_toml(name)
        f = tmp_path / f"{name}.toml"
        f.write_text(text)
        assert sc.load(f) == sc.load(name.upper())
        assert tomllib.loads(text)["name"] == name.upper()
    out, err = io.StringIO(), io.StringIO()
    assert scenario_main(["S9"], stdout=out, stderr=err) == 2
    assert "S1, S2" in err.getvalue() and out.getvalue() == ""
    assert scenario_main([], stdout=out, stderr=err) == 2
    assert scenario_main(["--help"], stdout=out, stderr=err) == 0


def test_simulation_rejects_bad_arguments(backends):
    s = short("S1", T=0.01)
    with pytest.raises(ScenarioError) as e:
        Simulation(s, backends(s.configuration), controller="pid")
    assert e.value.field == "controller.law"
    with pytest.raises(ScenarioError) as e:
        Simulation(s, "fortran")
    assert e.value.field == "backend"
    with pytest.raises(ScenarioError) as e:
        Simulation(s, backends("fixed_camera"))
    assert e.value.field == "configuration"


def test_real_sigint_leaves_a_marked_partial_folder(tmp_path):
    import signal
    import time
    out = tmp_path / "sig"
    # A process started with SIGINT ignored (a background job of a non-interactive shell, as
    # scripts start them) passes SIG_IGN on, and Python then keeps ignoring Ctrl-C: give the
    # child the default disposition, as a terminal's foreground job has.
    proc = subprocess.Popen([sys.executable, "-m", "vsgen.cli", "simulate", "S1",
                             "--T", "600", "--out", str(out), "--no-figures", "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    part = tmp_path / "sig.partial"
    deadline = time.monotonic() + 120
    while not part.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(2.0)  # the run has started (the folder is made just before it); a few chunks done
    assert part.exists() and proc.poll() is None, "the run never started, or ended before SIGINT"
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert not out.exists() and (part / PARTIAL_MARKER).is_file()
    summary = json.loads((part / "summary.json").read_text())
    assert summary["status"] == "interrupted" and 0 < summary["t_end"] < 600
    with np.load(part / "trajectory.npz") as z:
        assert z["t"].size == summary["samples"] and z["t"][-1] == pytest.approx(summary["t_end"])


def test_a_simulation_can_run_twice_with_the_same_result(backends):
    s = short("S1", T=0.03, **{"controller.k": 4e-4})
    sim = Simulation(s, backends(s.configuration))
    a, b = sim.run(), sim.run()
    np.testing.assert_array_equal(a.trajectory["q"], b.trajectory["q"])
    assert a.events == b.events and a.summary["event_counts"] == b.summary["event_counts"]


class _FakeNegativeDepthBackend:
    """A real backend whose closed loop reports, once, all predicted depths negative in the
    middle of a chunk: the guard must cut the chunk there, rebuild the state by stepping, flip
    Θ̂, and go on (the real ẑ is then negative, so it flips straight back)."""

    def __init__(self, be, at_step: int):
        self._be, self._at = be, at_step

    def __getattr__(self, name):
        return getattr(self._be, name)

    def closed_loop(self, *args, **kwargs):
        inner = self._be.closed_loop(*args, **kwargs)
        outer = self

        class Loop:
            done = 0

            def __getattr__(self, name):
                return getattr(inner, name)

            def run(self, state, dt, n_steps, method="rk4"):
                end, logs = inner.run(state, dt, n_steps, method)
                start = Loop.done
                Loop.done += n_steps
                if start <= outer._at < start + n_steps and outer._at >= 0:
                    logs = dict(logs)
                    logs["z_hat"] = logs["z_hat"].copy()
                    logs["z_hat"][outer._at - start] = -1.0
                    outer._at = -1                   # once
                return end, logs

        return Loop()


def test_sign_guard_mid_chunk_replays_and_flips(backends):
    s = short("S1", T=0.5)
    be = backends(s.configuration)
    plain = simulate(s, be)
    r = simulate(s, _FakeNegativeDepthBackend(be, at_step=137))
    flips = [e for e in r.events if e["kind"] == "sign_flip"]
    assert r.summary["sign_flips"] == 2 and len(flips) == 2
    assert flips[0]["time"] == pytest.approx(0.137) and flips[1]["time"] == pytest.approx(0.137)
    # flipping twice is the identity: the run must continue exactly as the plain one (V up to
    # its s term, which the flip recomputes exactly as Θ̃ᵀΓ⁻¹Θ̃ instead of carrying the RK4 value)
    for key in ("q", "theta_hat", "u"):
        np.testing.assert_allclose(r.trajectory[key], plain.trajectory[key], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(r.trajectory["V"], plain.trajectory["V"], rtol=1e-7)
