"""The paper's matrices for one configuration, computed from its geometry.

Equation numbers refer to the paper. R_r, x_r and the motion ν = J_r u stay inputs; every
rate is a time derivative along dR_r/dt = S(ω) R_r, dx_r/dt = v (base-frame J_r,
docs/conventions.md#frames-and-jacobian).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import symengine as se

from .errors import DerivationError
from .geometry import Configuration
from .parameterization import Parameterization, parameterize, split_monomials
from .symbols import NU, Signals, Unknowns, expand_matrix, skew

MIN_POINTS = 4


def time_derivative(expr: se.Basic, s: Signals) -> se.Basic:
    """d/dt of an expression in R_r, x_r along Ṙ_r = S(ω)R_r, ẋ_r = v."""
    R_dot = skew(s.omega) * s.R_r
    out = se.Integer(0)
    for j in range(3):
        for k in range(3):
            d = se.diff(expr, s.R_r[j, k])
            if d != 0:
                out += d * R_dot[j, k]
        d = se.diff(expr, s.x_r[j])
        if d != 0:
            out += d * s.v[j]
    return se.expand(out)


def jacobian_nu(vec: se.DenseMatrix, s: Signals) -> se.DenseMatrix:
    """The matrix G with vec = G ν (vec linear in ν)."""
    return se.DenseMatrix(vec.rows, NU, [se.expand(se.diff(vec[r], s.nu[c]))
                                         for r in range(vec.rows) for c in range(NU)])


@dataclass
class Model:
    """Every matrix of the paper for one configuration and N points."""

    config: Configuration
    n_points: int

    def __post_init__(self) -> None:
        if not isinstance(self.n_points, int) or self.n_points < MIN_POINTS:
            raise DerivationError(
                f"n_points must be an integer >= {MIN_POINTS} (four coplanar points determine the "
                f"pose, Remark 1), got {self.n_points!r}")
        self.s = Signals(self.n_points)
        self.x = Unknowns(self.n_points)

    # --- geometry and its rates -------------------------------------------------------------
    @cached_property
    def mbar(self) -> list[se.DenseMatrix]:
        """m̄_i of the configuration (eq. 29 in-hand)."""
        x = self.x
        return [expand_matrix(self.config.mbar(x.R_c, self.s.R_r, self.s.x_r, x.p_c, pt))
                for pt in x.points]

    @cached_property
    def z(self) -> list[se.Basic]:
        """Depths z_i = third coordinate of m̄_i (eq. 1; from the camera centre, erratum 5)."""
        return [m[2] for m in self.mbar]

    @cached_property
    def numerators(self) -> list[se.DenseMatrix]:
        """Ā m̄_i, the numerators of eq. (30)."""
        return [expand_matrix(self.x.A_bar * m) for m in self.mbar]

    @cached_property
    def mbar_dot(self) -> list[se.DenseMatrix]:
        """ṁ̄_i by differentiation (the corrected eq. 10)."""
        return [se.DenseMatrix(3, 1, [time_derivative(v, self.s) for v in m]) for m in self.mbar]

    @cached_property
    def z_dot(self) -> list[se.Basic]:
        """ż_i by differentiation (the corrected eq. 14)."""
        return [m[2] for m in self.mbar_dot]

    # --- the error system, Appendix I ------------------------------------------------------
    def A_e(self, i: int) -> se.DenseMatrix:
        """Ā_ei of eq. (9) with the measured pixels of point i."""
        u, v = self.s.pixel(self.s.p, i)
        return self.x.A_bar - se.DenseMatrix([[0, 0, u], [0, 0, v]])

    @cached_property
    def B1(self) -> se.DenseMatrix:
        """B1 of eq. (52), block i with Ā_ei (erratum 3): Zė = B1 J_r u (eq. 18)."""
        blocks = [self.A_e(i) * jacobian_nu(self.mbar_dot[i], self.s) for i in range(self.n_points)]
        return expand_matrix(se.DenseMatrix([[b[r, c] for c in range(NU)] for b in blocks for r in range(2)]))

    @cached_property
    def e(self) -> se.DenseMatrix:
        """e = p − p_d (eqs. 6, 16)."""
        return self.s.p - self.s.p_d

    @cached_property
    def E1(self) -> se.DenseMatrix:
        """E1 = diag(e) of eq. (54)."""
        n2 = 2 * self.n_points
        E = se.zeros(n2, n2)
        for r in range(n2):
            E[r, r] = self.e[r]
        return E

    @cached_property
    def C1(self) -> se.DenseMatrix:
        """C1 of eq. (56): d/dt [z1 z1 z2 z2 ...]ᵀ = C1 J_r u (eq. 55)."""
        rows = []
        for i in range(self.n_points):
            g = jacobian_nu(se.DenseMatrix(1, 1, [self.z_dot[i]]), self.s)
            rows += [list(g.row(0)), list(g.row(0))]
        return se.DenseMatrix(rows)

    @cached_property
    def Pi_nu(self) -> se.DenseMatrix:
        """B1 + ½E1C1, so that Π = (B1 + ½E1C1) J_r (eq. 57)."""
        return expand_matrix(self.B1 + self.E1 * self.C1 / 2)

    @cached_property
    def Pi_u(self) -> se.DenseMatrix:
        """Πu = (B1 + ½E1C1) J_r u, with J_r u = ν."""
        return expand_matrix(self.Pi_nu * self.s.nu)

    # --- the parameterization, eqs. (32)–(33), (21), (36)–(43) ------------------------------
    @cached_property
    def camera_names(self) -> dict[str, str]:
        """Names of the camera products that merging produces: M = Ā R_c and c = r_c3."""
        M = expand_matrix(self.x.A_bar * self.x.R_c)
        names = {str(M[a, j]): f"m{a + 1}{j + 1}" for a in range(2) for j in range(3)}
        names.update({str(self.x.R_c[2, j]): f"c{j + 1}" for j in range(3)})
        return names

    @cached_property
    def param(self) -> Parameterization:
        unknowns = set(self.x.all())
        return parameterize(self.numerators, self.z, unknowns, set(self.x.camera()),
                            set(self.s.x_r), self.camera_names)

    @property
    def p(self) -> int:
        return self.param.p

    @cached_property
    def theta_hat(self) -> se.DenseMatrix:
        """Symbols for Θ̂ (used in p̂, Π̂ and the proofs)."""
        return se.DenseMatrix(self.p, 1, [se.Symbol(f"thh{j}") for j in range(self.p)])

    @cached_property
    def W3(self) -> se.DenseMatrix:
        """W3 of eq. (21): Πu = W3 Θ, extracted from Πu over the monomials of Θ."""
        par = self.param
        W3 = se.zeros(2 * self.n_points, self.p)
        unknowns = set(self.x.all())
        for r in range(2 * self.n_points):
            terms = split_monomials(self.Pi_u[r], unknowns, f"row {r + 1} of Πu")
            per_param: dict[int, dict[str, se.Basic]] = {}
            for mono, coeff in terms.items():
                j = par.mono_index.get(str(mono))
                if j is None:
                    raise DerivationError(
                        f"row {r + 1} of Πu has the term ({coeff})*{mono}, whose monomial {mono} is "
                        f"not an entry of Θ: Πu is not linear in the Θ of eqs. (32)-(33)")
                per_param.setdefault(j, {})[str(mono)] = coeff
            for j, by_mono in per_param.items():
                entry = par.entries[j]
                coeffs = {str(se.expand(by_mono.get(str(m), 0))) for m in entry.monomials}
                if len(coeffs) != 1:
                    raise DerivationError(
                        f"row {r + 1} of Πu weighs the merged monomials of Θ entry "
                        f"'{entry.name}' differently; it cannot be written as W3 Θ")
                W3[r, j] = se.expand(by_mono[str(entry.monomials[0])])
        return W3

    def Pi_nu_of(self, theta: se.DenseMatrix) -> se.DenseMatrix:
        """Π(Θ) J_r⁻¹, i.e. the ν-matrix of W3 Θ: column l is W3(ν = e_l) Θ (Π̂ from Θ̂)."""
        return jacobian_nu(expand_matrix(self.W3 * theta), self.s)

    def predicted(self, theta: se.DenseMatrix) -> tuple[list[se.DenseMatrix], list[se.Basic]]:
        """Numerators W1 Θ1i and depths W2 Θ2i for a parameter vector (eqs. 32, 33, 36)."""
        n = expand_matrix(self.param.N * theta)
        zz = expand_matrix(self.param.Zd * theta)
        return ([se.DenseMatrix(2, 1, [n[2 * i], n[2 * i + 1]]) for i in range(self.n_points)],
                [zz[i] for i in range(self.n_points)])

    @cached_property
    def Wbar(self) -> se.DenseMatrix:
        """W̄ of eq. (43) at p̂: row (i, a) of [W1, −p̂_i W2] mapped to the global Θ."""
        par = self.param
        W = se.zeros(2 * self.n_points, self.p)
        for r in range(2 * self.n_points):
            i = r // 2
            for j in range(self.p):
                v = par.N[r, j] - self.s.p_hat[r] * par.Zd[i, j]
                if v != 0:
                    W[r, j] = se.expand(v)
        return W

    def F1(self, depths: list[se.Basic]) -> se.DenseMatrix:
        """F1 of eq. (58): diag(1/(W2Θ2i)) repeated for u and v."""
        n2 = 2 * self.n_points
        F = se.zeros(n2, n2)
        for r in range(n2):
            F[r, r] = 1 / depths[r // 2]
        return F

    def interaction_nu(self, theta: se.DenseMatrix) -> tuple[se.DenseMatrix, list[se.Basic]]:
        """z_i ṗ_i = d/dt(W1Θ1i) − p_i d/dt(W2Θ2i) as a 2N×NU matrix in ν, and the depths per row."""
        n_th = self.param.N * theta
        z_th = self.param.Zd * theta
        rates = [time_derivative(n_th[r], self.s) - self.s.p[r] * time_derivative(z_th[r // 2], self.s)
                 for r in range(2 * self.n_points)]
        G = jacobian_nu(se.DenseMatrix(2 * self.n_points, 1, rates), self.s)
        return G, [se.expand(z_th[r // 2]) for r in range(2 * self.n_points)]

    def control_factor(self, theta_hat: se.DenseMatrix) -> se.DenseMatrix:
        """Π̂_νᵀ e, so that the control law (27) is u = −k J_rᵀ Π̂_νᵀ e with Π̂ = Π̂_ν J_r."""
        return expand_matrix(self.Pi_nu_of(theta_hat).T * self.e)

    def update_regressor(self, theta_hat: se.DenseMatrix, alpha: se.Basic) -> se.DenseMatrix:
        """α W̄ᵀ p̃ + W3ᵀ e of (44) before Γ and Proj, with p̃ = p − p̂(Θ̂) (eq. 36)."""
        nh, zh = self.predicted(theta_hat)
        p_hat = {self.s.p_hat[r]: nh[r // 2][r % 2] / zh[r // 2] for r in range(2 * self.n_points)}
        p_tilde = se.DenseMatrix(2 * self.n_points, 1,
                                 [self.s.p[r] - p_hat[self.s.p_hat[r]] for r in range(2 * self.n_points)])
        Wbar = self.Wbar.subs(p_hat)
        return alpha * Wbar.T * p_tilde + self.W3.T * self.e
