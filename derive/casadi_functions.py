"""The public CasADi functions of a configuration, built from the symbolic model.

SymEngine expressions are translated node by node into CasADi SX (Add/Mul arguments in a
sorted order, so the SX graph, and with it the generated C, does not depend on hashing).
ν = J_r u is formed inside the functions, so R_r, x_r, J_r stay inputs (docs/conventions.md#frames-and-jacobian).
"""
from __future__ import annotations

from collections.abc import Callable, Iterable

import casadi as ca
import symengine as se

from . import robot
from .layout import symbol_inputs
from .model import Model
from .symbols import NU


class Translator:
    """SymEngine → CasADi SX with a symbol table and memoisation."""

    def __init__(self, table: dict[str, ca.SX]):
        self.table = table
        self.memo: dict[se.Basic, ca.SX] = {}

    def __call__(self, e: se.Basic) -> ca.SX:
        hit = self.memo.get(e)
        if hit is not None:
            return hit
        out = self._convert(e)
        self.memo[e] = out
        return out

    def _convert(self, e: se.Basic) -> ca.SX:
        if isinstance(e, se.Symbol):
            try:
                return self.table[e.name]
            except KeyError:
                raise KeyError(f"symbol {e.name} has no CasADi input") from None
        if e.is_Number:
            return ca.SX(float(e))
        args = sorted(e.args, key=str)
        if isinstance(e, se.Add):
            acc = self(args[0])
            for a in args[1:]:
                acc = acc + self(a)
            return acc
        if isinstance(e, se.Mul):
            acc = self(args[0])
            for a in args[1:]:
                acc = acc * self(a)
            return acc
        if isinstance(e, se.Pow):
            base, exp = e.args
            if exp.is_Integer and int(exp) == 2:
                b = self(base)
                return b * b
            if exp.is_Integer and int(exp) == -1:
                return 1 / self(base)
            return ca.power(self(base), self(exp))
        raise TypeError(f"cannot translate {type(e).__name__}: {e}")

    def matrix(self, m: Iterable[se.Basic], rows: int, cols: int) -> ca.SX:
        """Dense SX from a row-major sequence, structural zeros kept as zeros (sparse)."""
        out = ca.SX(rows, cols)
        vals = list(m)
        for r in range(rows):
            for c in range(cols):
                v = vals[r * cols + c]
                if v != 0:
                    out[r, c] = self(v)
        return out


class Inputs:
    """The CasADi input symbols shared by all functions of one configuration."""

    def __init__(self, m: Model, n_joints: int):
        n, p = m.n_points, m.p
        self.R_r, self.x_r = ca.SX.sym("R_r", 3, 3), ca.SX.sym("x_r", 3)
        self.J_r, self.u = ca.SX.sym("J_r", 6, n_joints), ca.SX.sym("u", n_joints)
        self.p, self.p_d, self.p_hat = (ca.SX.sym(s, 2 * n) for s in ("p", "p_d", "p_hat"))
        self.Theta, self.Theta_hat = ca.SX.sym("Theta", p), ca.SX.sym("Theta_hat", p)
        self.k = ca.SX.sym("k")
        self.A_bar, self.R_c = ca.SX.sym("A_bar", 2, 3), ca.SX.sym("R_c", 3, 3)
        self.p_c, self.x_p = ca.SX.sym("p_c", 3), ca.SX.sym("x_p", 3, n)

    def table(self, m: Model, nu: ca.SX, theta: ca.SX | None = None) -> dict[str, ca.SX]:
        """The SX entry each symbol of the model stands for (symbols of Θ̂ only with ``theta``)."""
        inputs = {"x_r": self.x_r, "p_c": self.p_c, "R_r": self.R_r, "R_c": self.R_c,
                  "A_bar": self.A_bar, "x_p": self.x_p, "p": self.p, "p_d": self.p_d,
                  "p_hat": self.p_hat, "nu": nu, "Theta": theta}
        out: dict[str, ca.SX] = {}
        for name, (inp, idx) in symbol_inputs(m.n_points, m.p).items():
            source = inputs[inp]
            if source is not None:
                out[name] = source[idx if len(idx) == 2 else idx[0]]
        return out


def build(m: Model, n_joints: int = robot.N_JOINTS) -> dict[str, ca.Function]:
    """All CasADi functions of one configuration for an ``n_joints`` arm (J_r 6×n, u n; dense
    outputs), plus the sparse core."""
    sym = Inputs(m, n_joints)
    nu = ca.mtimes(sym.J_r, sym.u)
    zero_nu = ca.SX.zeros(NU)

    def tr(nu_expr: ca.SX, theta: ca.SX | None = None) -> Translator:
        return Translator(sym.table(m, nu_expr, theta))

    f: dict[str, ca.Function] = {}
    _add_geometry(f, m, sym, tr(zero_nu))
    p_hat, z_hat, Zd = _add_prediction(f, m, sym, tr(zero_nu, sym.Theta))
    W3, Wbar = _add_regressors(f, m, sym, tr(nu))
    u_ctl = _add_control(f, m, sym, tr)
    # the core of one controller step for the C kernel: sparse regressors at the computed u
    zh_core = ca.substitute(z_hat, sym.Theta, sym.Theta_hat)
    ph_core = ca.substitute(p_hat, sym.Theta, sym.Theta_hat)
    W3_core = ca.substitute(W3, sym.u, u_ctl)
    Wbar_core = ca.substitute(Wbar, sym.p_hat, ph_core)
    f["core"] = ca.Function("core", [sym.R_r, sym.x_r, sym.J_r, sym.p, sym.p_d, sym.Theta_hat, sym.k],
                            [u_ctl, ph_core, zh_core, W3_core, Wbar_core, Zd],
                            ["R_r", "x_r", "J_r", "p", "p_d", "Theta_hat", "k"],
                            ["u", "p_hat", "z_hat", "W3", "Wbar", "Zd"])
    return f


def _add_geometry(f: dict[str, ca.Function], m: Model, sym: Inputs, T: Translator) -> None:
    """Θ from the camera and points, and the true pixels (29)–(30) of a pose."""
    n, p = m.n_points, m.p
    f["theta"] = ca.Function("theta", [sym.A_bar, sym.R_c, sym.p_c, sym.x_p],
                             [ca.densify(T.matrix(m.param.theta(), p, 1))],
                             ["A_bar", "R_c", "p_c", "x_p"], ["Theta"])
    num = T.matrix([v for blk in m.numerators for v in blk], 2 * n, 1)
    z = T.matrix(m.z, n, 1)
    pix = num / ca.repmat(z, 1, 1)[[i // 2 for i in range(2 * n)]]
    f["pixels"] = ca.Function("pixels", [sym.A_bar, sym.R_c, sym.p_c, sym.x_p, sym.R_r, sym.x_r],
                              [ca.densify(pix), ca.densify(z)],
                              ["A_bar", "R_c", "p_c", "x_p", "R_r", "x_r"], ["p", "z"])


def _add_prediction(f: dict[str, ca.Function], m: Model, sym: Inputs,
                    Tth: Translator) -> tuple[ca.SX, ca.SX, ca.SX]:
    """p̂, ẑ linear in Θ (the numerator and depth regressors N, Zd); returns p̂, ẑ, Zd."""
    n, p = m.n_points, m.p
    N = Tth.matrix(m.param.N, 2 * n, p)
    Zd = Tth.matrix(m.param.Zd, n, p)
    n_hat = ca.mtimes(N, sym.Theta)
    z_hat = ca.mtimes(Zd, sym.Theta)
    p_hat = n_hat / z_hat[[i // 2 for i in range(2 * n)]]
    f["predict"] = ca.Function("predict", [sym.R_r, sym.x_r, sym.Theta], [ca.densify(p_hat), ca.densify(z_hat)],
                               ["R_r", "x_r", "Theta"], ["p_hat", "z_hat"])
    f["depth_regressor"] = ca.Function("depth_regressor", [sym.R_r, sym.x_r], [ca.densify(Zd)],
                                       ["R_r", "x_r"], ["Zd"])
    return p_hat, z_hat, Zd


def _add_regressors(f: dict[str, ca.Function], m: Model, sym: Inputs,
                    Tnu: Translator) -> tuple[ca.SX, ca.SX]:
    """W3 and W̄ at the motion ν = J_r u; returns both."""
    n, p = m.n_points, m.p
    W3 = Tnu.matrix(m.W3, 2 * n, p)
    Wbar = Tnu.matrix(m.Wbar, 2 * n, p)
    f["regressors"] = ca.Function("regressors", [sym.R_r, sym.x_r, sym.J_r, sym.u, sym.p, sym.p_d, sym.p_hat],
                                  [ca.densify(W3), ca.densify(Wbar)],
                                  ["R_r", "x_r", "J_r", "u", "p", "p_d", "p_hat"], ["W3", "Wbar"])
    return W3, Wbar


def _add_control(f: dict[str, ca.Function], m: Model, sym: Inputs,
                 tr: Callable[..., Translator]) -> ca.SX:
    """Π of (57), the paper's law u = −kΠ̂ᵀe and the image Jacobian L; returns u."""
    n, p = m.n_points, m.p
    theta_sym = se.DenseMatrix(p, 1, list(m.theta_hat))
    Pi_nu = tr(ca.SX.zeros(NU), sym.Theta).matrix(m.Pi_nu_of(theta_sym), 2 * n, NU)
    Pi = ca.mtimes(Pi_nu, sym.J_r)
    f["Pi"] = ca.Function("Pi", [sym.R_r, sym.x_r, sym.J_r, sym.p, sym.p_d, sym.Theta], [ca.densify(Pi)],
                          ["R_r", "x_r", "J_r", "p", "p_d", "Theta"], ["Pi"])
    e = sym.p - sym.p_d
    Pi_hat = ca.substitute(Pi, sym.Theta, sym.Theta_hat)
    u_ctl = -sym.k * ca.mtimes(Pi_hat.T, e)
    f["control"] = ca.Function("control", [sym.R_r, sym.x_r, sym.J_r, sym.p, sym.p_d, sym.Theta_hat, sym.k],
                               [ca.densify(u_ctl)], ["R_r", "x_r", "J_r", "p", "p_d", "Theta_hat", "k"], ["u"])
    L = interaction(m, sym, tr)
    f["interaction"] = ca.Function("interaction", [sym.R_r, sym.x_r, sym.J_r, sym.p, sym.Theta], [ca.densify(L)],
                                   ["R_r", "x_r", "J_r", "p", "Theta"], ["L"])
    return u_ctl


def interaction(m: Model, sym: Inputs, tr: Callable[..., Translator]) -> ca.SX:
    """L(Θ) with ṗ = L u (eqs. 8, 18): rows of Model.interaction_nu divided by the depths."""
    G, depths = m.interaction_nu(se.DenseMatrix(m.p, 1, list(m.theta_hat)))
    T = tr(ca.SX.zeros(NU), sym.Theta)
    Lnu = T.matrix(G, 2 * m.n_points, NU)
    zz = T.matrix(depths, 2 * m.n_points, 1)
    return ca.mtimes(Lnu / ca.repmat(zz, 1, NU), sym.J_r)


def robot_functions(n_joints: int = robot.N_JOINTS) -> dict[str, ca.Function]:
    return robot.functions(n_joints)
