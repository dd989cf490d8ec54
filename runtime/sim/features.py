"""Checks of the feature set before a run: an interaction matrix of rank < 6 at the start is
refused (the points do not determine the camera's motion); three collinear points are a
warning event (the set is close to a degenerate one)."""
from __future__ import annotations

from itertools import combinations
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsgen.runtime.scenario import Scenario, ScenarioError

__all__ = ["check_rank", "collinear_triples", "RANK_TOL", "COLLINEAR_SIN"]

RANK_TOL = 1e-9        # σ_min/σ_max below this: rank deficient
COLLINEAR_SIN = 1e-6   # sin of the angle at the first point below this: collinear


def collinear_triples(x_p: NDArray[np.float64]) -> list[tuple[int, int, int]]:
    """Triples (1-based) of distinct points on one line, from the (3, N) point array."""
    X = np.asarray(x_p, float).T
    out = []
    for a, b, c in combinations(range(len(X)), 3):
        u, v = X[b] - X[a], X[c] - X[a]
        nu, nv = float(np.linalg.norm(u)), float(np.linalg.norm(v))
        if nu > 0 and nv > 0 and float(np.linalg.norm(np.cross(u, v))) < COLLINEAR_SIN * nu * nv:
            out.append((a + 1, b + 1, c + 1))
    return out


def check_rank(s: Scenario, be: Any, R_r: NDArray[np.float64], x_r: NDArray[np.float64],
               J: NDArray[np.float64], p0: NDArray[np.float64],
               theta: NDArray[np.float64]) -> None:
    """ScenarioError (field ``points.x_p``) if the true joint-space interaction matrix at q0 has
    rank < 6 while J_r has full rank."""
    sj = np.linalg.svd(np.asarray(J, float), compute_uv=False)
    if not np.all(np.isfinite(sj)) or sj[-1] <= RANK_TOL * sj[0]:
        return  # a robot singularity: the monitors report σ_min(J_r)
    L = np.asarray(be.interaction(R_r, x_r, J, p0, theta), float)
    sv = np.linalg.svd(L, compute_uv=False)
    if not np.all(np.isfinite(sv)):
        return
    rank = int(np.sum(sv > RANK_TOL * sv[0])) if sv[0] > 0 else 0
    if rank < 6:
        raise ScenarioError("points.x_p", f"the interaction matrix at the start has rank {rank} "
                            f"< 6 (σ_min/σ_max = {sv[-1] / sv[0] if sv[0] else 0.0:.2g}): these "
                            "feature points do not determine the camera's motion")
