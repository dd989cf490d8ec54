"""A plain-numpy module of a configuration's functions, printed from the symbolic model
(common subexpressions as counter-named temporaries ``_t0, _t1, ...``). It is the "numpy"
route of the runtime: no CasADi, no compiler."""
from __future__ import annotations

import symengine as se

from .model import Model

ARGS = {
    "theta": "A_bar, R_c, p_c, x_p",
    "pixels": "A_bar, R_c, p_c, x_p, R_r, x_r",
    "predict": "R_r, x_r, Theta",
    "depth_regressor": "R_r, x_r",
    "regressors": "R_r, x_r, J_r, u, p, p_d, p_hat",
    "Pi_nu": "R_r, x_r, p, p_d, Theta",
    "interaction_nu": "R_r, x_r, p, Theta",
}


def _locals(m: Model, names: set[str]) -> list[str]:
    """Unpacking lines for the symbols used, in sorted order."""
    table: dict[str, str] = {}
    for j in range(3):
        table[f"xr{j + 1}"] = f"x_r[{j}]"
        table[f"pc{j + 1}"] = f"p_c[{j}]"
        for k in range(3):
            table[f"Rr{j + 1}{k + 1}"] = f"R_r[{j}, {k}]"
            table[f"Rc{j + 1}{k + 1}"] = f"R_c[{j}, {k}]"
    for a in range(2):
        for j in range(3):
            table[f"a{a + 1}{j + 1}"] = f"A_bar[{a}, {j}]"
    for i in range(m.n_points):
        for k in range(3):
            table[f"x{k + 1}_{i + 1}"] = f"x_p[{k}, {i}]"
        for a, c in enumerate(("u", "v")):
            table[f"{c}_{i + 1}"] = f"p[{2 * i + a}]"
            table[f"{c}d_{i + 1}"] = f"p_d[{2 * i + a}]"
            table[f"{c}h_{i + 1}"] = f"p_hat[{2 * i + a}]"
    for l in range(6):
        table[f"nu{l + 1}"] = f"nu[{l}]"
    for j in range(m.p):
        table[f"thh{j}"] = f"Theta[{j}]"
    return [f"    {name} = {table[name]}" for name in sorted(names)]


def _function(m: Model, name: str, outputs: list[tuple[str, list, tuple[int, int]]], pre: str = "") -> str:
    exprs = [e for _, vals, _ in outputs for e in vals]
    reps, reduced = se.cse(exprs)
    rename = {sym: se.Symbol(f"_t{k}") for k, (sym, _) in enumerate(reps)}
    used = set()
    for e in exprs:
        used |= {s.name for s in e.free_symbols}
    lines = [f"def {name}({ARGS[name]}):"]
    lines += [pre] if pre else []
    lines += _locals(m, used)
    for sym, val in reps:
        lines.append(f"    {rename[sym]} = {val.subs(rename)}")
    k = 0
    for out, vals, shape in outputs:
        lines.append(f"    {out} = np.zeros({len(vals)})")
        for idx in range(len(vals)):
            v = reduced[k + idx].subs(rename)
            if v != 0:
                lines.append(f"    {out}[{idx}] = {v}")
        k += len(vals)
        if len(shape) > 1:
            lines.append(f"    {out} = {out}.reshape({shape})")
    lines.append("    return " + ", ".join(o for o, _, _ in outputs))
    return "\n".join(lines) + "\n"


def module(m: Model, preamble: str) -> str:
    n, p = m.n_points, m.p
    th = se.DenseMatrix(p, 1, list(m.theta_hat))
    num = [v for blk in m.numerators for v in blk]
    pix = [num[r] / m.z[r // 2] for r in range(2 * n)]
    n_hat = m.param.N * th
    z_hat = m.param.Zd * th
    G, depths = m.interaction_nu(th)
    parts = [f'"""{preamble}: {m.config.title}, N = {n}, p = {p} (plain numpy)."""',
             "import numpy as np", "", f"N_POINTS = {n}", f"P = {p}", ""]
    parts.append(_function(m, "theta", [("Theta", list(m.param.theta()), (p,))]))
    parts.append(_function(m, "pixels", [("p", pix, (2 * n,)), ("z", list(m.z), (n,))]))
    parts.append(_function(m, "predict", [("p_hat", [n_hat[r] / z_hat[r // 2] for r in range(2 * n)], (2 * n,)),
                                          ("z_hat", list(z_hat), (n,))]))
    parts.append(_function(m, "depth_regressor", [("Zd", list(m.param.Zd), (n, p))]))
    parts.append(_function(m, "regressors", [("W3", list(m.W3), (2 * n, p)), ("Wbar", list(m.Wbar), (2 * n, p))],
                           pre="    nu = J_r @ u"))
    parts.append(_function(m, "Pi_nu", [("Pi_nu", list(m.Pi_nu_of(th)), (2 * n, 6))]))
    parts.append(_function(m, "interaction_nu", [("G", list(G), (2 * n, 6)), ("depths", depths, (2 * n,))]))
    return "\n\n".join(parts)
