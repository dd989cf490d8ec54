"""Symbol factories and the symbols shared by every configuration.

Naming is part of the interface: Θ entries are named from these symbols
(``m12*x3_2`` is M[0,1] times coordinate 3 of point 2), and generated code sorts by them.
"""
from __future__ import annotations

import symengine as se

NU = 6
"""Entries of the twist ν = J_r u = [v; ω] (any number of joints)."""


def matrix(prefix: str, rows: int, cols: int) -> se.DenseMatrix:
    """A rows×cols matrix of symbols named ``{prefix}{row}{col}`` (1-based)."""
    return se.DenseMatrix(rows, cols, [se.Symbol(f"{prefix}{i + 1}{j + 1}")
                                       for i in range(rows) for j in range(cols)])


def vector(names: list[str]) -> se.DenseMatrix:
    """A column of symbols with the given names."""
    return se.DenseMatrix(len(names), 1, [se.Symbol(n) for n in names])


def skew(xi: se.DenseMatrix) -> se.DenseMatrix:
    """S(ξ) of eq. (11): S(ξ)η = ξ × η."""
    x, y, z = xi[0], xi[1], xi[2]
    return se.DenseMatrix(3, 3, [0, -z, y, z, 0, -x, -y, x, 0])


def column(m: se.DenseMatrix, j: int) -> se.DenseMatrix:
    return se.DenseMatrix(m.rows, 1, [m[i, j] for i in range(m.rows)])


def stack(blocks: list[se.DenseMatrix]) -> se.DenseMatrix:
    """Vertical concatenation."""
    rows = [[b[i, j] for j in range(b.cols)] for b in blocks for i in range(b.rows)]
    return se.DenseMatrix(rows)


def expand_matrix(m: se.DenseMatrix) -> se.DenseMatrix:
    return se.DenseMatrix(m.rows, m.cols, [se.expand(v) for v in m])


class Signals:
    """The measured signals (Remark 2) and the motion ν = J_r u = [v; ω] (docs/conventions.md#frames-and-jacobian)."""

    def __init__(self, n_points: int):
        self.R_r = matrix("Rr", 3, 3)
        self.x_r = vector(["xr1", "xr2", "xr3"])
        self.nu = vector([f"nu{k}" for k in range(1, NU + 1)])
        self.p = vector([f"{c}_{i}" for i in range(1, n_points + 1) for c in ("u", "v")])
        self.p_d = vector([f"{c}d_{i}" for i in range(1, n_points + 1) for c in ("u", "v")])
        self.p_hat = vector([f"{c}h_{i}" for i in range(1, n_points + 1) for c in ("u", "v")])

    @property
    def v(self) -> se.DenseMatrix:
        return se.DenseMatrix(3, 1, [self.nu[0], self.nu[1], self.nu[2]])

    @property
    def omega(self) -> se.DenseMatrix:
        return se.DenseMatrix(3, 1, [self.nu[3], self.nu[4], self.nu[5]])

    def pixel(self, vec: se.DenseMatrix, i: int) -> se.DenseMatrix:
        return se.DenseMatrix(2, 1, [vec[2 * i], vec[2 * i + 1]])

    def motion_symbols(self) -> list[se.Symbol]:
        return list(self.R_r) + list(self.x_r)


class Unknowns:
    """The unknown constants: Ā (2×3, eq. 5, kept general), R_c, the offset p_c, the points."""

    def __init__(self, n_points: int):
        self.A_bar = matrix("a", 2, 3)
        self.R_c = matrix("Rc", 3, 3)
        self.p_c = vector(["pc1", "pc2", "pc3"])
        self.points = [vector([f"x{k}_{i}" for k in (1, 2, 3)]) for i in range(1, n_points + 1)]

    def camera(self) -> list[se.Symbol]:
        return list(self.A_bar) + list(self.R_c)

    def geometric(self) -> list[se.Symbol]:
        return list(self.p_c) + [s for pt in self.points for s in pt]

    def all(self) -> list[se.Symbol]:
        return self.camera() + self.geometric()
