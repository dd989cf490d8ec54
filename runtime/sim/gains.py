"""The controller's gains from a scenario: α of (45)-(47), the group-scaled Γ(0) of docs/scenarios.md#gamma0,
the |u|∞ limit by uniform scaling, and the stability number k·λmax(Z⁻¹ΠΠ̂ᵀ)·dt."""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from vsgen.runtime.scenario import ScenarioError


def saturate(u: NDArray[np.float64], u_max: float | None) -> tuple[NDArray[np.float64], float]:
    """Uniform scaling so that |u|∞ ≤ u_max (None, or ≤ 0 as in the kernels: no limit);
    returns (u, factor ≤ 1)."""
    if u_max is None or u_max <= 0:
        return u, 1.0
    m = float(np.max(np.abs(u)))
    if m > u_max:
        s = u_max / m
        return u * s, s
    return u, 1.0


def auto_alpha(z0: NDArray[np.float64], epsilon: float) -> float:
    """α = 1 + max_i z_i(0)²/ε: eq. (45)-(47) with ρ_i = z_i(0), ε̄ = ε (conservative)."""
    return 1.0 + float(np.max(z0)) ** 2 / epsilon


def group_gamma0(theta_hat0: NDArray[np.float64], groups: list[str], Wbar: NDArray[np.float64],
                 z_hat: NDArray[np.float64], alpha: float, dt: float, target: float,
                 epsilon: float) -> tuple[NDArray[np.float64], float, float]:
    """The group-scaled Γ(0) of docs/scenarios.md#gamma0: Γ0_jj = c·rms_g(Θ̂(0))² over the entry's group g (row
    u/v/z × rotation/translation/constant; a group of zeros takes the RMS of all of Θ̂(0)), with c
    such that λmax(α D⁻¹ W̄ Γ0 W̄ᵀ)·dt = ``target`` at t = 0 (D: the predicted depths of the rows,
    floored at ε). Returns the diagonal, c, and λ for c = 1."""
    th = np.asarray(theta_hat0, dtype=float)
    g = np.asarray(groups)
    if g.shape != th.shape:
        raise ValueError(f"layout.groups has {g.size} entries, Θ̂ has {th.size}")
    overall = float(np.sqrt(np.mean(th * th)))
    d = np.empty_like(th)
    for name in np.unique(g):
        idx = g == name
        r = float(np.sqrt(np.mean(th[idx] ** 2)))
        d[idx] = (r if r > 0 else (overall if overall > 0 else 1.0)) ** 2
    zr = np.repeat(np.maximum(np.asarray(z_hat, dtype=float), epsilon), 2)
    S = (Wbar * d) @ Wbar.T
    w = 1.0 / np.sqrt(zr)
    S = S * w[:, None] * w[None, :]
    if not np.all(np.isfinite(S)):
        raise ScenarioError("controller.gamma0", "the group rule met non-finite numbers at t = 0 "
                            "(Θ̂(0) or the regressor W̄ overflow: check the estimate)")
    lam = alpha * float(np.max(np.linalg.eigvalsh(0.5 * (S + S.T))))
    if not lam > 0 or not math.isfinite(lam):
        raise ScenarioError("controller.gamma0", "the group rule needs a nonzero regressor W̄ at "
                            f"t = 0 (λmax = {lam!r})")
    c = target / (lam * dt)
    return c * d, c, lam


def lam_max_sym(A: NDArray[np.float64], zrows: NDArray[np.float64]) -> float:
    """λmax(Z⁻¹ A Aᵀ) via the similar symmetric Z^-½ A Aᵀ Z^-½ (zrows > 0)."""
    w = 1.0 / np.sqrt(zrows)
    B = A * w[:, None]
    M = B @ B.T
    if not np.all(np.isfinite(M)):
        return float("inf")      # reported as a gain above the stability limit
    return float(np.max(np.linalg.eigvalsh(M)))
