"""The identities the laws beyond the paper's rest on (docs/laws.md), in the form `vsgen verify`
proves and checks (:class:`~vsgen.derive.identities.Identity`):

* ``recorded_null``: W̄ at the measured pixels annihilates the true Θ, W̄(p)Θ = 0 (from (35)):
  the recorded-data matrix H = ∫W̄(p)ᵀW̄(p) has Θ in its null space, so the history estimator's
  term HΘ̂ vanishes on the whole ray Θ̂ = cΘ and its null vector is that ray;
* ``prediction_on_ray``: p̂(cΘ) = p for any c ≠ 0 (36): the prediction-error term αW̄ᵀp̃ of
  (44) vanishes on the ray, the scale is not identifiable (here c = 3);
* ``gauge_tangent``: the scale-fixed rate (I − Θ̂Θ̂ᵀ/Θ̂ᵀΘ̂) v is orthogonal to Θ̂, so |Θ̂| is
  constant along it (checked numerically with v = W3ᵀe; proved for any v, a vector of free
  symbols).
"""
from __future__ import annotations

import symengine as se

from .identities import Identity, clear_affine
from .model import Model
from .symbols import expand_matrix

RAY_SCALE = 3   # the c of prediction_on_ray


def law_identities(m: Model) -> list[Identity]:
    """The laws' identities for one configuration."""
    s, n = m.s, m.n_points
    theta = se.DenseMatrix(m.p, 1, list(m.param.theta()))
    num, z = m.numerators, m.z
    # W̄(p)Θ = W1Θ1i − p_i W2Θ2i with p the true pixels Ām̄_i/z_i: cleared by z_i
    Wt = expand_matrix(m.Wbar * theta)
    n_th, z_th = expand_matrix(m.param.N * theta), expand_matrix(m.param.Zd * theta)
    lhs_null = [n_th[r] for r in range(2 * n)]
    rhs_null = [num[r // 2][r % 2] / z[r // 2] * z_th[r // 2] for r in range(2 * n)]
    cleared_null = [clear_affine(Wt[r], [s.p_hat[r]], [num[r // 2][r % 2]], z[r // 2])
                    for r in range(2 * n)]
    out = [Identity("recorded_null", "W̄(p) Θ = 0: the recorded rows vanish on the ray cΘ",
                    "(35), (43)", lhs_null, rhs_null, cleared_null)]

    nc, zc = m.predicted(theta * RAY_SCALE)
    lhs_ray = [nc[r // 2][r % 2] / zc[r // 2] for r in range(2 * n)]
    rhs_ray = [num[r // 2][r % 2] / z[r // 2] for r in range(2 * n)]
    cleared_ray = [se.expand(nc[r // 2][r % 2] * z[r // 2] - num[r // 2][r % 2] * zc[r // 2])
                   for r in range(2 * n)]
    out.append(Identity("prediction_on_ray", f"p̂({RAY_SCALE}Θ) = p: p̃ = 0 on the ray",
                        "(32), (36)", lhs_ray, rhs_ray, cleared_ray))

    th = se.DenseMatrix(m.p, 1, list(m.theta_hat))
    v = expand_matrix(m.W3.T * m.e)
    a = sum((th[j] * v[j] for j in range(m.p)), se.Integer(0))
    b = sum((th[j] * th[j] for j in range(m.p)), se.Integer(0))
    # Θ̂ᵀ · b(I − Θ̂Θ̂ᵀ/b)v = b Θ̂ᵀv − (Θ̂ᵀv) Θ̂ᵀΘ̂, two sides evaluated separately
    lhs_g = sum((th[j] * b * v[j] for j in range(m.p)), se.Integer(0))
    rhs_g = a * sum((th[j] * th[j] for j in range(m.p)), se.Integer(0))
    # proved for a v of independent symbols w: a polynomial identity in (Θ̂, w) holds for
    # every substitution w = W3ᵀe (expanding with W3ᵀe itself in it gave the same 0, slowly)
    w = [se.Symbol(f"gauge_w{j}") for j in range(m.p)]
    lhs_w = sum((th[j] * b * w[j] for j in range(m.p)), se.Integer(0))
    rhs_w = sum((th[j] * w[j] for j in range(m.p)), se.Integer(0)) * b
    out.append(Identity("gauge_tangent", "Θ̂ᵀ(I − Θ̂Θ̂ᵀ/Θ̂ᵀΘ̂)W3ᵀe = 0: |Θ̂| constant",
                        "(44), docs/laws.md", [lhs_g], [rhs_g], [se.expand(lhs_w - rhs_w)]))
    return out
