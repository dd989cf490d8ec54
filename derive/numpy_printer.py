"""A plain-numpy module of a configuration's functions, printed from the symbolic model
(common subexpressions as counter-named temporaries ``_t0, _t1, ...``). It is the "numpy"
route of the runtime: no CasADi, no compiler."""
from __future__ import annotations

from typing import Any

import symengine as se

from .layout import symbol_inputs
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
    table = {name: f"{inp}[{', '.join(map(str, idx))}]"
             for name, (inp, idx) in symbol_inputs(m.n_points, m.p).items()}
    return [f"    {name} = {table[name]}" for name in sorted(names)]


def _function(m: Model, name: str, outputs: list[tuple[str, list[Any], tuple[int, ...]]],
              pre: str = "") -> str:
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
