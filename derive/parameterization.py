"""Linear parameterization of the pixel numerators and depths, eqs. (32)–(33), and the
stacked Θ with the parameters shared by all points merged (Remark 5).

The numerator rows Ā m̄_i and the depth rows z_i are expanded and split into monomials of
the unknown constants times coefficients in the measured signals. Monomials whose
coefficient columns are identical over every row are merged into one parameter; that is
how M = Ā R_c, c = r_c3 and the inner products m1·p_c, m2·p_c, c·p_c arise (docs/parameterization.md#theta),
without being typed in.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import symengine as se

from .errors import DerivationError

ROW_KINDS = ("u", "v", "z")
COEFF_KINDS = ("rotation", "translation", "constant")


def split_monomials(expr: se.Basic, unknowns: set[se.Symbol], where: str) -> dict[se.Basic, se.Basic]:
    """Write ``expr`` as Σ coeff·monomial with monomials in ``unknowns`` only.

    Raises DerivationError naming the term if ``expr`` is not polynomial in the unknowns or a
    factor mixes unknowns with measured signals.
    """
    out: dict[se.Basic, se.Basic] = {}
    expr = se.expand(expr)
    terms = expr.args if isinstance(expr, se.Add) else (expr,)
    for term in terms:
        factors = term.args if isinstance(term, se.Mul) else (term,)
        mono, coeff = se.Integer(1), se.Integer(1)
        for f in factors:
            fs = f.free_symbols
            if not fs & unknowns:
                coeff = coeff * f
            elif fs <= unknowns and _is_power_of_symbol(f):
                mono = mono * f
            elif fs <= unknowns:
                raise DerivationError(
                    f"{where}: the term {term} is not polynomial in the unknowns (factor {f})")
            else:
                raise DerivationError(
                    f"{where}: in the term {term} the factor {f} mixes unknowns "
                    f"{sorted(map(str, fs & unknowns))} with measured signals "
                    f"{sorted(map(str, fs - unknowns))}; the unknowns cannot be separated")
        out[mono] = out.get(mono, se.Integer(0)) + coeff
    return {m: c for m, c in out.items() if c != 0}


def _is_power_of_symbol(f: se.Basic) -> bool:
    if isinstance(f, se.Symbol):
        return True
    if isinstance(f, se.Pow):
        base, exp = f.args
        return isinstance(base, se.Symbol) and isinstance(exp, se.Integer) and int(exp) > 0
    return False


@dataclass(frozen=True)
class ThetaEntry:
    """One entry of Θ: a monomial, or a sum of monomials merged by Remark 5."""

    name: str
    expr: se.Basic                   # in the physical unknowns (Ā, R_c, p_c, points)
    monomials: tuple[se.Basic, ...]
    point: int | None                # 0-based point for per-point entries, None if common
    row_kind: str                    # u, v or z: which rows it enters
    coeff_kind: str                  # rotation, translation or constant (its W2 coefficient)

    @property
    def group(self) -> str:
        return f"{self.row_kind}/{self.coeff_kind}"


@dataclass
class Parameterization:
    """Θ, its index map, and the coefficient matrices: numerators = N·Θ, depths = Zd·Θ."""

    entries: list[ThetaEntry]
    N: se.DenseMatrix                # 2n × p, row 2i+a is the numerator of pixel a of point i
    Zd: se.DenseMatrix               # n × p
    theta1: list[list[int]]          # per point: global indices of Θ1i (eq. 32)
    theta2: list[list[int]]          # per point: global indices of Θ2i (eq. 33)
    mono_index: dict[str, int] = field(default_factory=dict)

    @property
    def p(self) -> int:
        return len(self.entries)

    @property
    def names(self) -> list[str]:
        return [e.name for e in self.entries]

    def theta(self) -> se.DenseMatrix:
        """Θ in the physical unknowns."""
        return se.DenseMatrix(self.p, 1, [e.expr for e in self.entries])

    def W1(self, i: int) -> se.DenseMatrix:
        """W1 of eq. (32) for point i: numerators = W1 Θ1i."""
        idx = self.theta1[i]
        return se.DenseMatrix(2, len(idx), [self.N[2 * i + a, j] for a in range(2) for j in idx])

    def W2(self, i: int) -> se.DenseMatrix:
        """W2 of eq. (33) for point i: z_i = W2 Θ2i."""
        idx = self.theta2[i]
        return se.DenseMatrix(1, len(idx), [self.Zd[i, j] for j in idx])

    def select(self, vec: se.DenseMatrix, idx: list[int]) -> se.DenseMatrix:
        return se.DenseMatrix(len(idx), 1, [vec[j] for j in idx])


def _coeff_kind(coeff: se.Basic, translation: set[se.Symbol]) -> str:
    fs = coeff.free_symbols
    if not fs:
        return "constant"
    return "translation" if fs & translation else "rotation"


def _entry_name(monos: list[se.Basic], camera: set[se.Symbol], camera_names: dict[str, str]) -> str:
    """A readable name: camera products recognised as entries of M = Ā R_c or c = r_c3."""
    by_geo: dict[str, se.Basic] = {}
    for m in monos:
        factors = m.args if isinstance(m, se.Mul) else (m,)
        cam = se.Integer(1)
        geo = se.Integer(1)
        for f in factors:
            if f.free_symbols <= camera:
                cam = cam * f
            else:
                geo = geo * f
        key = "*".join(sorted(str(f).replace("**", "^")
                              for f in (geo.args if isinstance(geo, se.Mul) else (geo,)))) \
            if geo != 1 else ""
        by_geo[key] = by_geo.get(key, se.Integer(0)) + cam
    parts = []
    for geo, cam in sorted(by_geo.items()):
        cname = camera_names.get(str(se.expand(cam)), f"({se.expand(cam)})")
        parts.append(f"{cname}*{geo}" if geo else cname)
    return "+".join(parts)


def parameterize(numerators: list[se.DenseMatrix], depths: list[se.Basic],
                 unknowns: set[se.Symbol], camera: set[se.Symbol],
                 translation: set[se.Symbol], camera_names: dict[str, str]) -> Parameterization:
    """Derive Θ and N, Zd from numerators Ā m̄_i (2×1 each) and depths z_i."""
    n = len(depths)
    rows: list[tuple[int, str, se.Basic]] = []
    for i in range(n):
        rows += [(i, "u", numerators[i][0]), (i, "v", numerators[i][1]), (i, "z", depths[i])]
    columns: dict[se.Basic, dict[int, se.Basic]] = {}
    for r, (i, kind, expr) in enumerate(rows):
        for mono, coeff in split_monomials(expr, unknowns, f"{kind}-row of point {i + 1}").items():
            columns.setdefault(mono, {})[r] = coeff
    merged: dict[tuple[tuple[int, str], ...], list[se.Basic]] = {}
    for mono, col in columns.items():
        key = tuple(sorted((r, str(c)) for r, c in col.items()))
        merged.setdefault(key, []).append(mono)

    drafts = []
    for monos in merged.values():
        monos = sorted(monos, key=str)
        col = columns[monos[0]]
        row_ids = sorted(col)
        points = {rows[r][0] for r in row_ids}
        kinds = {rows[r][1] for r in row_ids}
        if len(kinds) != 1:
            raise DerivationError(f"parameter {monos} enters rows of different kinds {kinds}")
        kind = kinds.pop()
        first = col[row_ids[0]]
        entry = ThetaEntry(
            name=_entry_name(monos, camera, camera_names),
            expr=sum(monos, se.Integer(0)),
            monomials=tuple(monos),
            point=points.pop() if len(points) == 1 and n > 1 else None,
            row_kind=kind,
            coeff_kind=_coeff_kind(first, translation),
        )
        drafts.append((entry, str(first), col))

    def order(d: tuple[Any, str, Any]) -> tuple[int, int, int, str, str]:
        e, coeff, _ = d
        return (-1 if e.point is None else e.point, ROW_KINDS.index(e.row_kind),
                COEFF_KINDS.index(e.coeff_kind), coeff, e.name)

    drafts.sort(key=order)
    entries = [d[0] for d in drafts]
    p = len(entries)
    N = se.zeros(2 * n, p)
    Zd = se.zeros(n, p)
    for j, (_, _, col) in enumerate(drafts):
        for r, c in col.items():
            i, kind, _ = rows[r]
            if kind == "z":
                Zd[i, j] = c
            else:
                N[2 * i + ROW_KINDS.index(kind), j] = c
    theta1 = [[j for j in range(p) if N[2 * i, j] != 0] + [j for j in range(p) if N[2 * i + 1, j] != 0]
              for i in range(n)]
    theta2 = [[j for j in range(p) if Zd[i, j] != 0] for i in range(n)]
    mono_index = {str(m): j for j, e in enumerate(entries) for m in e.monomials}
    return Parameterization(entries, N, Zd, theta1, theta2, mono_index)
