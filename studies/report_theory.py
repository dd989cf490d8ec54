"""Measurements behind the Theorem 1 section of ``vsgen report`` (numpy and a backend only).

* :func:`modes`: eigenvalues of the linearised error dynamics kZ⁻¹ΠΠ̂ᵀ (true Θ in Π, Θ̂ in Π̂,
  true depths in Z) at a sample of a run, their time constants, and the measured late decay.
* :func:`best_scale_residual`: min_c ‖Θ̂ − cΘ‖/‖Θ‖ (the part of Θ̃ that p could ever reveal).
* :func:`pe_windows`: the windowed integrals of conditions (50) ∫Π̂Π̂ᵀ and (51) ∫W̄ᵀW̄ along a
  logged trajectory (decimated), with their eigenvalues and numerical ranks.
* :func:`identifiability`: rank of Σ W̄ᵀW̄ at Θ̂ = Θ over random poses and the null direction
  against Θ (docs/errata-background.md#erratum-8).
* :func:`lyapunov`: is the logged V non-increasing?
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsgen.runtime.scenario import Scenario

__all__ = ["modes", "best_scale_residual", "pe_windows", "identifiability", "lyapunov",
           "decay_time_constant"]


def _pose(be: Any, s: Scenario, q: NDArray[np.float64]) -> tuple[Any, Any, NDArray[np.float64]]:
    R_r, x_r = be.fkine(q, s.dh)
    return R_r, x_r, np.asarray(be.jacob0(q, s.dh), float)


def decay_time_constant(t: NDArray[np.float64], rms: NDArray[np.float64],
                        start_frac: float = 0.6) -> float | None:
    """τ of a fit log rms ≈ a − t/τ over the last (1 − start_frac) of the run (None if not decaying)."""
    t, rms = np.asarray(t, float), np.asarray(rms, float)
    m = (t >= t[-1] * start_frac) & np.isfinite(rms) & (rms > 0)
    if m.sum() < 3:
        return None
    slope = float(np.polyfit(t[m], np.log(rms[m]), 1)[0])
    return -1.0 / slope if slope < 0 else None


def modes(be: Any, s: Scenario, traj: Mapping[str, NDArray[Any]], theta: NDArray[np.float64],
          index: int = -1) -> dict[str, Any]:
    """Eigen-analysis of ė ≈ −kZ⁻¹ΠΠ̂ᵀe at sample ``index`` (default: the end of the run)."""
    q, p = traj["q"][index], traj["p"][index]
    th_hat, z = traj["theta_hat"][index], np.asarray(traj["z"][index], float)
    R_r, x_r, J = _pose(be, s, q)
    Pi = np.asarray(be.Pi(R_r, x_r, J, p, s.p_d, theta), float)
    Pi_hat = np.asarray(be.Pi(R_r, x_r, J, p, s.p_d, th_hat), float)
    k = s.controller.k
    M = k * (Pi @ Pi_hat.T) / np.repeat(z, 2)[:, None]
    lam = np.linalg.eigvals(M)
    lam = lam[np.argsort(-np.abs(lam))]
    big = float(np.max(np.abs(lam)))
    nonzero = lam[np.abs(lam) > 1e-9 * big]
    tau = [1.0 / float(v.real) if v.real > 0 else math.inf for v in nonzero]
    t = np.asarray(traj["t"], float)
    return {"t": float(t[index]), "eigenvalues": lam, "n_zero": int(lam.size - nonzero.size),
            "nonzero": nonzero, "time_constants": tau,
            "slowest_tau": max(tau) if tau else None, "fastest_tau": min(tau) if tau else None,
            "stability_number": big * s.integrator.dt,
            "spread": float(np.max(np.abs(nonzero)) / np.min(np.abs(nonzero))) if nonzero.size
            else None,
            "measured_tau": decay_time_constant(t, np.asarray(traj["rms"], float))}


def best_scale_residual(theta_hat: NDArray[np.float64],
                        theta: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per sample: min_c ‖Θ̂ − cΘ‖/‖Θ‖ and the minimising c = Θ̂·Θ/‖Θ‖²."""
    th = np.asarray(theta, float)
    H = np.atleast_2d(np.asarray(theta_hat, float))
    n2 = float(th @ th)
    c = H @ th / n2
    r = np.linalg.norm(H - c[:, None] * th[None, :], axis=1) / math.sqrt(n2)
    return r, c


def _spectrum(M: NDArray[np.float64]) -> tuple[NDArray[np.float64], int]:
    """Eigenvalues (descending) of MᵀM from the singular values of M, and the rank of M."""
    sv = np.linalg.svd(M, compute_uv=False)
    tol = sv[0] * max(M.shape) * np.finfo(float).eps if sv.size else 0.0
    return sv ** 2, int(np.sum(sv > tol))


def pe_windows(be: Any, s: Scenario, traj: Mapping[str, NDArray[Any]], window: float = 1.0,
               stride: int = 10) -> dict[str, Any]:
    """Windowed integrals of (50) ∫Π̂Π̂ᵀ (2N×2N) and (51) ∫W̄ᵀW̄ (p×p) over the run.

    Samples every ``stride`` logged steps (rectangle rule, weight stride·dt); Π̂ = be.Pi with Θ̂(t)
    and W̄ = be.regressors at the logged state. Ranks are numerical (SVD, numpy's default tol).
    """
    t = np.asarray(traj["t"], float)
    idx = np.arange(0, t.size, max(1, int(stride)))
    dt_w = float(t[1] - t[0]) * stride if t.size > 1 else 1.0
    pis, wbs = [], []
    for i in idx:
        R_r, x_r, J = _pose(be, s, traj["q"][i])
        th = traj["theta_hat"][i]
        pis.append(np.asarray(be.Pi(R_r, x_r, J, traj["p"][i], s.p_d, th), float))
        _, Wb = be.regressors(R_r, x_r, J, traj["u"][i], traj["p"][i], s.p_d, traj["p_hat"][i])
        wbs.append(np.asarray(Wb, float))
    pis, wbs = np.array(pis), np.array(wbs)
    w = math.sqrt(dt_w)
    n_win = max(1, int(math.floor((t[-1] - t[0]) / window + 1e-9)))
    out: list[dict[str, Any]] = []
    for k in range(n_win):
        a, b = t[0] + k * window, t[0] + (k + 1) * window
        m = (t[idx] >= a) & (t[idx] < b)
        if not m.any():
            continue
        P = np.concatenate(list(w * pis[m].transpose(0, 2, 1)), axis=0)  # rows: Π̂ᵀ samples
        lam50, r50 = _spectrum(P)
        lam50 = np.concatenate([lam50, np.zeros(pis.shape[1] - lam50.size)])
        W = w * wbs[m].reshape(-1, wbs.shape[2])
        lam51, r51 = _spectrum(W)
        out.append({"t0": float(a), "t1": float(b), "samples": int(m.sum()),
                    "eig50": lam50, "rank50": r50, "eig51": lam51, "rank51": r51})
    Wall = w * wbs.reshape(-1, wbs.shape[2])
    lam_all, r_all = _spectrum(Wall)
    return {"windows": out, "size50": int(pis.shape[1]), "size51": int(wbs.shape[2]),
            "rank51_whole_run": r_all, "eig51_whole_run": lam_all, "stride": int(stride),
            "window": float(window)}


def identifiability(be: Any, s: Scenario, theta: NDArray[np.float64], n_poses: int = 200,
                    spread: float = 0.3, seed: int = 0) -> dict[str, Any]:
    """Rank of Σ W̄ᵀW̄ at Θ̂ = Θ over random poses q_goal + N(0, spread²) with every true depth
    ≥ 0.05 m, its smallest singular values and |cos(null direction, Θ)|.

    Columns are normalised before the SVD (the rank does not depend on it); the null vector is
    mapped back to Θ coordinates.
    """
    rng = np.random.default_rng(seed)
    q_c = np.asarray(s.q_d if s.q_d is not None else s.q0, float)
    rows, tries = [], 0
    while len(rows) < n_poses and tries < 50 * n_poses:
        tries += 1
        q = q_c + rng.normal(0.0, spread, 6)
        R_r, x_r, J = _pose(be, s, q)
        p, z = be.pixels(s.A_bar, s.R_c, s.p_c, s.x_p, R_r, x_r)
        if not np.all(np.asarray(z) >= 0.05):
            continue
        _, Wb = be.regressors(R_r, x_r, J, np.zeros(6), p, s.p_d, p)
        rows.append(np.asarray(Wb, float))
    W = np.concatenate(rows, axis=0)
    norms = np.linalg.norm(W, axis=0)
    norms[norms == 0] = 1.0
    _, sv, Vt = np.linalg.svd(W / norms, full_matrices=False)
    tol = sv[0] * max(W.shape) * np.finfo(float).eps
    rank = int(np.sum(sv > tol))
    v = Vt[-1] / norms
    th = np.asarray(theta, float)
    cos = abs(float(v @ th) / (np.linalg.norm(v) * np.linalg.norm(th)))
    resid = float(np.linalg.norm(W @ th) / (np.linalg.norm(W) * np.linalg.norm(th)))
    return {"poses": len(rows), "n_params": int(W.shape[1]), "rank": rank, "sv_smallest": sv[-3:][::-1],
            "sv_largest": float(sv[0]), "gap": float(sv[-2] / sv[-1]) if sv[-1] > 0 else math.inf,
            "null_cos_theta": cos, "W_theta_rel": resid, "spread": spread}


def lyapunov(V: NDArray[np.float64], rel: float = 1e-2) -> dict[str, Any]:
    """Increases of the logged V beyond ``rel``·|ΔV| of the previous step plus 64 ulps of |V|
    (the size of what one integration step can get wrong), the largest one, V(0), V(end)."""
    V = np.asarray(V, float)
    V = V[np.isfinite(V)]
    if V.size < 3:
        return {"samples": int(V.size), "increases": 0, "monotone": None, "rel": rel}
    d = np.diff(V)
    tol = rel * np.abs(np.concatenate([[0.0], d[:-1]])) + 64 * np.finfo(float).eps * np.abs(V[:-1])
    inc = d > tol
    return {"samples": int(V.size), "increases": int(inc.sum()), "monotone": not bool(inc.any()),
            "max_increase": float(max(np.max(d), 0.0)), "V0": float(V[0]), "V_end": float(V[-1]),
            "rel": rel}


def adaptation_benefit(be: Any, s: Scenario, adaptive: Mapping[str, NDArray[Any]],
                       frozen: Mapping[str, NDArray[Any]], theta: NDArray[np.float64]) -> dict[str, Any]:
    """The adaptive run against the frozen-Θ̂ run of the same scenario: final RMS, worst
    relative depth-estimate error at the start and the end, and the slowest linearised mode
    with Θ̂(end) and with the true Θ (calibrated: Π̂ = Π), both at the adaptive run's end."""
    def depth_err(tr: Mapping[str, NDArray[Any]], i: int) -> float:
        z, zh = np.asarray(tr["z"][i], float), np.asarray(tr["z_hat"][i], float)
        return float(np.max(np.abs(zh - z) / z))
    calibrated = dict(adaptive)
    calibrated["theta_hat"] = np.tile(np.asarray(theta, float), (len(adaptive["t"]), 1))
    m_est, m_cal = modes(be, s, adaptive, theta), modes(be, s, calibrated, theta)
    return {"T": float(adaptive["t"][-1]),
            "rms_final": {"adaptive": float(adaptive["rms"][-1]), "frozen": float(frozen["rms"][-1])},
            "depth_err_0": depth_err(adaptive, 0),
            "depth_err_end": {"adaptive": depth_err(adaptive, -1), "frozen": depth_err(frozen, -1)},
            "slowest_tau": {"estimated": m_est["slowest_tau"], "calibrated": m_cal["slowest_tau"]},
            "spread": {"estimated": m_est["spread"], "calibrated": m_cal["spread"]},
            "stability_number": m_est["stability_number"]}
