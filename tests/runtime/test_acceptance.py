"""Acceptance runs (full horizons, C backend). RMS is per point, sqrt(Σ|e_i|²/N).

The README's measured figures, with margin: S1 < 1 px at ≈ 1.3 s,
< 0.5 px at ≈ 1.7 s, ≈ 0.37 px at 10 s, prediction ≈ 0.004 px; S2 < 1 px at ≈ 1.1–1.5 s,
≈ 0.14 px at 10 s; calibrated IBVS < 0.1 px at ≈ 6.8 s; k = 4e-4 diverges; a large Γ(0) stalls.
"""
from __future__ import annotations

import numpy as np
import pytest

from vsgen.runtime import scenario as sc
from vsgen.runtime.backends import load_backend
from vsgen.runtime.sim.simulation import SimResult, simulate

pytestmark = pytest.mark.e2e

_RUNS: dict[tuple, SimResult] = {}


def run(name: str, controller: str | None = None, **over) -> SimResult:
    key = (name, controller, tuple(sorted(over.items())))
    if key not in _RUNS:
        s = sc.with_overrides(sc.load(name), over) if over else sc.load(name)
        _RUNS[key] = simulate(s, load_backend(s.configuration, "c"), controller=controller)
    return _RUNS[key]


def test_s1_default_settings():
    r = run("S1")
    S, T = r.summary, r.trajectory
    assert S["T"] == 10.0 and S["steps"] == 10000 and S["t_end"] == pytest.approx(10.0)
    assert S["status"] == "converged" and r.success
    assert S["t_1px"] is not None and S["t_1px"] < 2.0
    assert S["t_05px"] is not None and S["t_05px"] < 3.0
    assert S["rms_final"] <= 0.45
    assert S["pred_rms_final"] <= 0.05
    V = T["V"]
    assert np.all(np.isfinite(V))
    assert np.all(np.diff(V) <= 1e-9 * np.abs(V[:-1])), "V increased"
    assert S["v_increases"] == 0
    assert S["min_z_hat"] >= sc.load("S1").controller.epsilon
    assert not [e for e in r.events if e["kind"] == "fov_exit"]
    # the rest of the README's finding: Θ̂ hardly moves, depths stay 15–25 % off, 0.1 px not reached
    assert S["theta_hat_rel_change"] < 0.1 and S["t_01px"] is None
    assert all(0.1 < d < 0.3 for d in S["depth_rel_error_final"])


def test_s2_default_settings():
    r = run("S2")
    S = r.summary
    assert S["configuration"] == "fixed_camera"
    assert S["status"] == "converged" and r.success
    assert S["t_1px"] is not None and S["t_1px"] < 2.0
    assert S["rms_final"] <= 0.2
    assert S["v_increases"] == 0
    assert not [e for e in r.events if e["kind"] in ("fov_exit", "diverged", "depth_lost")]


def test_calibrated_ibvs_on_s1():
    r = run("S1", "ibvs_true", **{"integrator.T": 7.5})
    S = r.summary
    assert S["controller"] == "ibvs_true" and S["controller"] == r.law
    assert S["t_01px"] is not None and S["t_01px"] < 7.5
    assert S["status"] == "converged"


def test_s1_gain_4e_4_is_reported_diverged():
    r = run("S1", **{"controller.k": 4e-4})
    S = r.summary
    assert S["status"] == "diverged" and not r.success
    kinds = [e["kind"] for e in r.events]
    assert "gain_above_stability_limit" in kinds and "diverged" in kinds
    assert S["t_end"] < 10.0  # stopped, everything up to the stop kept
    assert r.trajectory["t"].size == S["samples"]


def test_s1_large_gamma0_is_never_a_success():
    r = run("S1", **{"controller.gamma0_target": 2.0})  # Γ(0) 20 × the default
    S = r.summary
    assert S["gamma0_scale"] == pytest.approx(20 * run("S1").summary["gamma0_scale"], rel=1e-12)
    assert S["status"] in ("stalled", "not_converged") and not r.success
    assert S["rms_final"] > 1.0
