"""The identities of the paper, each as two sides and a denominator-free difference.

An ``Identity`` holds lists of expressions: ``lhs`` and ``rhs`` as the paper defines them
(evaluated numerically) and ``cleared``, the difference after multiplying out denominators,
which must expand to zero for a symbolic proof (None where only a numeric check applies);
an entry of ``cleared`` may be a pair (a, b) of unexpanded sides, proved by expanding a − b.
``holds`` is False for the paper's printed forms that the math refutes (the errata).
"""
from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import symengine as se

from .model import Model, jacobian_nu, time_derivative
from .symbols import Signals, expand_matrix


@dataclass
class Identity:
    key: str
    identity: str
    equation: str
    lhs: list[Any]
    rhs: list[Any]
    cleared: list[Any] | None
    holds: bool = True
    erratum: int | None = None


def clear_affine(expr: se.Basic, p_syms: list[se.Basic], numerators: list[se.Basic],
                 den: se.Basic) -> se.Basic:
    """den · expr with p_k = numerators_k / den, for expr affine in the p_k (no division)."""
    grads = [se.diff(expr, p) for p in p_syms]
    for p, g in zip(p_syms, grads, strict=False):
        if se.diff(g, p) != 0:
            raise ValueError(f"{expr} is not affine in {p}")
    base = expr.subs({p: 0 for p in p_syms})
    return se.expand(den * base + sum((nk * g for nk, g in zip(numerators, grads, strict=False)), se.Integer(0)))


def _flat(ms: Iterable[Any]) -> list[Any]:
    return [v for m in ms for v in (m if isinstance(m, se.DenseMatrix) else [m])]


def _theta_sym(m: Model) -> se.DenseMatrix:
    return se.DenseMatrix(m.p, 1, list(m.theta_hat))


class _Terms:
    """One configuration's symbols and the intermediate expressions several identities share,
    each computed once."""

    def __init__(self, m: Model) -> None:
        self.m, self.s, self.x, self.par, self.n, self.cfg = m, m.s, m.x, m.param, m.n_points, m.config
        self.theta = self.par.theta()
        self.th = _theta_sym(m)

    @cached_property
    def ndots(self) -> list[list[se.Basic]]:
        """d/dt of the numerators Ā m̄_i."""
        return [[_dt(self.m, self.m.numerators[i][a]) for a in range(2)] for i in range(self.n)]

    @cached_property
    def zedot(self) -> list[se.Basic]:
        """Z ė, ė by differentiating p_i = Ā m̄_i / z_i."""
        m, out = self.m, []
        for i in range(self.n):
            zi, zdi = m.z[i], m.z_dot[i]
            for a in range(2):
                out.append(zi * (self.ndots[i][a] * zi - m.numerators[i][a] * zdi) / zi ** 2)
        return out

    @cached_property
    def zdot_e(self) -> list[se.Basic]:
        """Ż e."""
        return [self.m.z_dot[r // 2] * self.m.e[r] for r in range(2 * self.n)]

    @cached_property
    def z_param(self) -> list[se.Basic]:
        """The depths in the parameters, W2 Θ2i (eq. 33), expanded."""
        return [se.expand(w) for w in self.raw_W2t]

    @cached_property
    def raw_W2t(self) -> list[se.Basic]:
        """W2 Θ2i, unexpanded."""
        par = self.par
        return [(par.W2(i) * par.select(self.theta, par.theta2[i]))[0] for i in range(self.n)]

    @cached_property
    def raw(self) -> list[se.DenseMatrix]:
        """m̄_i from the configuration's geometry, unexpanded."""
        s, x = self.s, self.x
        return [self.cfg.mbar(x.R_c, s.R_r, s.x_r, x.p_c, pt) for pt in x.points]

    @cached_property
    def predicted(self) -> tuple[list[se.DenseMatrix], list[se.Basic]]:
        """(n̂_i, ẑ_i) at Θ̂."""
        return self.m.predicted(self.th)


def _rates(t: _Terms) -> list[Identity]:
    """(10) corrected, and the printed (10) and (14) it refutes (erratum 1)."""
    m, s, x, cfg = t.m, t.s, t.x, t.cfg
    corrected = [expand_matrix(cfg.corrected_rate(x.R_c, s.R_r, s.x_r, pt, x.p_c, s.nu))
                 for pt in x.points]
    out = [Identity("rate", "dm̄_i/dt = corrected closed form", "(10)",
                    _flat(m.mbar_dot), _flat(corrected),
                    _flat([a - b for a, b in zip(m.mbar_dot, corrected, strict=False)]))]
    if cfg.printed_rate is None:
        return out
    printed = [cfg.printed_rate(x.R_c, s.R_r, s.x_r, pt, x.p_c, s.nu) for pt in x.points]
    out.append(Identity("rate_printed", "dm̄_i/dt = (10) as printed, base-frame J_r", "(10)",
                        _flat(m.mbar_dot), _flat(printed), None, holds=False, erratum=1))
    nu_e = se.DenseMatrix(6, 1, list(s.R_r.T * s.v) + list(s.R_r.T * s.omega))
    sub_e = dict(zip(list(s.nu), list(nu_e), strict=False))
    printed_e = [p.subs(sub_e) for p in printed]
    out.append(Identity("rate_printed_ee", "dm̄_i/dt = (10) as printed, EE-frame J_e", "(10)",
                        _flat(m.mbar_dot), _flat(printed_e), None, holds=False, erratum=1))
    mixed = _printed_transposed(m)
    out.append(Identity("rate_printed_mixed",
                        "(10) with R_r transposed and mixed Jacobian [v; R_rᵀω]", "(10)",
                        _flat(m.mbar_dot), _flat(mixed), None))  # needs R_rᵀR_r = I
    z_printed = [pr[2] for pr in printed]
    out.append(Identity("zdot_printed", "dz_i/dt = (14) as printed", "(14)",
                        list(m.z_dot), z_printed, None, holds=False, erratum=1))
    return out


def _B1(t: _Terms) -> list[Identity]:
    """(18): Z ė = B1 J_r u, and (52) as printed with Ā_e1 in every block (erratum 3)."""
    m, s, n = t.m, t.s, t.n
    B1nu, cleared18 = expand_matrix(m.B1 * s.nu), []
    for i in range(n):
        zi, zdi = m.z[i], m.z_dot[i]
        for a in range(2):
            ni = m.numerators[i][a]
            cleared18.append(se.expand(t.ndots[i][a] * zi - ni * zdi)
                             - clear_affine(B1nu[2 * i + a], _pix(s, i), list(m.numerators[i]), zi))
    blocks = [m.A_e(0) * jacobian_nu(m.mbar_dot[i], s) for i in range(n)]
    B1_printed = se.DenseMatrix([[b[r, c] for c in range(6)] for b in blocks for r in range(2)])
    return [Identity("B1", "Z ė = B1 J_r u", "(18), (52)", t.zedot, list(B1nu), cleared18),
            Identity("B1_printed", "Z ė = B1 J_r u with Ā_e1 in every block, as printed", "(52)",
                     t.zedot, list(B1_printed * s.nu), None, holds=False, erratum=3)]


def _Pi(t: _Terms) -> list[Identity]:
    """(53)-(56): Ż e = E1 C1 J_r u; (20), (57): Z ė + ½ Ż e = Π u, Π = (B1 + ½ E1 C1) J_r."""
    m, s, n, zdot_e = t.m, t.s, t.n, t.zdot_e
    E1C1nu = list(expand_matrix(m.E1 * m.C1 * s.nu))
    out = [Identity("E1C1", "Ż e = E1 C1 J_r u", "(53)-(56)", zdot_e, E1C1nu,
                    [se.expand(a - b) for a, b in zip(zdot_e, E1C1nu, strict=False)])]
    lhs20 = [t.zedot[r] + zdot_e[r] / 2 for r in range(2 * n)]
    cleared20 = []
    for r in range(2 * n):
        i, a = divmod(r, 2)
        zi = m.z[i]
        nums = list(m.numerators[i])
        cleared20.append(se.expand(t.ndots[i][a] * zi - m.numerators[i][a] * m.z_dot[i])
                         + clear_affine(zdot_e[r] / 2 - m.Pi_u[r], _pix(s, i), nums, zi))
    out.append(Identity("Pi", "Z ė + ½ Ż e = Π u, Π = (B1 + ½E1C1) J_r", "(20), (57)",
                        lhs20, list(m.Pi_u), cleared20))
    return out


def _W3(t: _Terms) -> list[Identity]:
    """(21): Π u = W3 Θ, and Π(Θ) rebuilt from W3 (22)."""
    m, s, theta = t.m, t.s, t.theta
    W3theta = list(expand_matrix(m.W3 * theta))
    Pi_of = m.Pi_nu_of(theta)
    # unexpanded sides, so that each engine does the expansion of its own proof
    return [Identity("W3", "Π u = W3 Θ", "(21)", list(m.Pi_u), W3theta,
                     list(zip(m.Pi_nu * s.nu, m.W3 * theta, strict=False))),
            Identity("Pi_from_theta", "Π(Θ) built from W3 column by column equals Π", "(22), (57)",
                     list(m.Pi_nu), list(Pi_of),
                     [se.expand(a - b) for a, b in zip(m.Pi_nu, Pi_of, strict=False)])]


def _depths_and_pixels(t: _Terms) -> list[Identity]:
    """(33) z_i = W2 Θ2i and (35) p_i W2 Θ2i = W1 Θ1i."""
    m, x, par, n, raw, raw_W2t, z_param = t.m, t.x, t.par, t.n, t.raw, t.raw_W2t, t.z_param
    out = [Identity("z", "z_i = W2 Θ2i", "(33)", list(m.z), z_param,
                    [(raw[i][2], raw_W2t[i]) for i in range(n)])]
    lhs35, rhs35, cleared35 = [], [], []
    for i in range(n):
        W1t = par.W1(i) * par.select(t.theta, par.theta1[i])
        for a in range(2):
            pi = m.numerators[i][a] / m.z[i]
            lhs35.append(pi * z_param[i])
            rhs35.append(W1t[a])
            cleared35.append(((x.A_bar * raw[i])[a] * raw_W2t[i], raw[i][2] * W1t[a]))
    out.append(Identity("p", "p_i W2 Θ2i = W1 Θ1i", "(35)", lhs35, rhs35, cleared35))
    return out


def _kron(t: _Terms) -> list[Identity]:
    """(32): W1 = I₂ ⊗ W2 for every point."""
    kron_l, kron_r = [], []
    for i in range(t.n):
        W1, W2 = t.par.W1(i), t.par.W2(i)
        r2 = W2.cols
        if W1.cols != 2 * r2:
            kron_l.append(se.Integer(1))
            kron_r.append(se.Integer(0))
            continue
        kron_l += [W1[a, c] for a in range(2) for c in range(2 * r2)]
        kron_r += [W2[0, c % r2] if c // r2 == a else se.Integer(0) for a in range(2) for c in range(2 * r2)]
    kron = [se.expand(a - b) for a, b in zip(kron_l, kron_r, strict=False)]
    return [Identity("kron", "W1 = I₂ ⊗ W2 for every point", "(32)", kron_l, kron_r, kron)]


def _ptilde(t: _Terms) -> list[Identity]:
    """(43) with the corrected (38), and (38) as printed (erratum 2)."""
    m, s, par, theta, th = t.m, t.s, t.par, t.theta, t.th
    nh, zh = t.predicted
    tt = se.DenseMatrix(m.p, 1, [theta[j] - th[j] for j in range(m.p)])
    Wt = expand_matrix(m.Wbar * tt)
    lhs43, rhs43, cleared43, rhs38p = [], [], [], []
    in_theta1 = set().union(*map(set, par.theta1))
    th38 = se.DenseMatrix(m.p, 1, [th[j] if j in in_theta1 else tt[j] for j in range(m.p)])
    W38 = expand_matrix(m.Wbar * th38)
    F1Wt = m.F1(t.z_param) * Wt                  # F1 of (58) with the true depths W2Θ2i
    for r in range(2 * t.n):
        i = r // 2
        lhs43.append(m.numerators[i][r % 2] / m.z[i] - m.s.p_hat[r])
        rhs43.append(F1Wt[r])
        rhs38p.append(W38[r] / t.z_param[i])
        # multiply by z_i ẑ_i and put p̂ = n̂/ẑ
        cleared43.append(se.expand(zh[i] * m.numerators[i][r % 2] - m.z[i] * nh[i][r % 2])
                         - clear_affine(Wt[r], [s.p_hat[r]], [nh[i][r % 2]], zh[i]))
    return [Identity("ptilde", "p̃ = F1 W̄ Θ̃ with the corrected (38) [Θ̃1ᵀ Θ̃2ᵀ]ᵀ", "(38), (43), (58)",
                     lhs43, rhs43, cleared43),
            Identity("ptilde_printed", "p̃ = F1 W̄ [Θ̂1ᵀ Θ̃2ᵀ]ᵀ, (38) as printed", "(38)",
                     lhs43, rhs38p, None, holds=False, erratum=2)]


def _null_and_sign(t: _Terms) -> list[Identity]:
    """W̄(p̂) Θ̂ ≡ 0 and the sign branch Θ → −Θ (errata 8, 9)."""
    m, s, n, th = t.m, t.s, t.n, t.th
    nh, zh = t.predicted
    Wth = expand_matrix(m.Wbar * th)
    cleared_w = [clear_affine(Wth[r], [s.p_hat[r]], [nh[r // 2][r % 2]], zh[r // 2])
                 for r in range(2 * n)]
    nth = expand_matrix(t.par.N * th)
    pz = [s.p_hat[r] * zh[r // 2] for r in range(2 * n)]
    neg = se.DenseMatrix(m.p, 1, [-v for v in th])
    nh_n, zh_n = m.predicted(neg)
    Pi_n = m.Pi_nu_of(neg)
    Pi_p = m.Pi_nu_of(th)
    sign = ([se.expand(nh_n[i][a] * zh[i] - nh[i][a] * zh_n[i]) for i in range(n) for a in range(2)]
            + [se.expand(zh_n[i] + zh[i]) for i in range(n)]
            + [se.expand(a + b) for a, b in zip(Pi_n, Pi_p, strict=False)])
    lhs_sign = ([nh_n[i][a] / zh_n[i] for i in range(n) for a in range(2)] + [-z for z in zh_n]
                + [-v for v in Pi_n])
    rhs_sign = [nh[i][a] / zh[i] for i in range(n) for a in range(2)] + list(zh) + list(Pi_p)
    return [Identity("Wbar_null", "W̄(p̂) Θ̂ = 0, i.e. W1Θ̂1i = p̂_i W2Θ̂2i: no signal along Θ̂",
                     "(36), (43)", list(nth), pz, cleared_w, erratum=8),
            Identity("sign", "Θ → −Θ: same p̂, every ẑ negated, Π̂ reversed", "(36), (22)",
                     lhs_sign, rhs_sign, sign, erratum=9)]


# every identity, in the order the verifier reports them
GROUPS: tuple[Callable[[_Terms], list[Identity]], ...] = (
    _rates, _B1, _Pi, _W3, _depths_and_pixels, _kron, _ptilde, _null_and_sign)


def identities(m: Model) -> list[Identity]:
    """All identities for one configuration."""
    terms = _Terms(m)
    return [ident for group in GROUPS for ident in group(terms)]


def _pix(s: Signals, i: int) -> list[se.Basic]:
    return [s.p[2 * i], s.p[2 * i + 1]]


def _dt(m: Model, expr: se.Basic) -> se.Basic:
    return time_derivative(expr, m.s)


def _printed_transposed(m: Model) -> list[se.DenseMatrix]:
    """(10) with R_r → R_rᵀ and the mixed Jacobian: R_c [−R_rᵀ, S(R_rᵀ(x − x_r))] [v; R_rᵀω]."""
    s, x = m.s, m.x
    mixed = se.DenseMatrix(6, 1, list(s.v) + list(s.R_r.T * s.omega))
    printed_rate = m.config.printed_rate
    assert printed_rate is not None, "only for a configuration the paper printed a rate for"
    return [expand_matrix(printed_rate(x.R_c, s.R_r.T, s.x_r, pt, x.p_c, mixed))
            for pt in x.points]

