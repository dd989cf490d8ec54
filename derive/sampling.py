"""Random states for numeric checks: physical unknowns, measured signals, and an estimate.

The measured pixels are the true projection of the sampled geometry and p̂ follows from the
sampled Θ̂ by eq. (36), so every identity that needs consistency gets it.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import symengine as se

from .layout import symbol_inputs, symbol_values
from .model import Model


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def random_A_bar(rng: np.random.Generator) -> np.ndarray:
    fku, fkv = rng.uniform(500, 1200, 2)
    phi = rng.uniform(np.radians(80), np.radians(100))
    u0, v0 = rng.uniform(200, 400, 2)
    return np.array([[fku, fku / np.tan(phi), u0], [0.0, fkv / np.sin(phi), v0]])


class Evaluator:
    """Evaluates lists of expressions at numeric states (SymEngine Lambdify, cached)."""

    def __init__(self, model: Model):
        m = model
        syms = (list(m.x.all()) + list(m.s.R_r) + list(m.s.x_r) + list(m.s.nu) + list(m.s.p)
                + list(m.s.p_d) + list(m.s.p_hat) + list(m.theta_hat))
        self.model = m
        self.symbols = syms
        self.names = [str(sym) for sym in syms]
        self.table = symbol_inputs(m.n_points, m.p)
        self._cache: dict[int, tuple[object, se.Lambdify]] = {}
        th = se.DenseMatrix(m.p, 1, list(m.theta_hat))
        n = m.n_points
        self.z = se.DenseMatrix(n, 1, m.z)
        self.numerators = se.DenseMatrix(2 * n, 1, [v for blk in m.numerators for v in blk])
        self.theta = m.param.theta()
        self.n_hat = m.param.N * th
        self.z_hat = m.param.Zd * th

    def vector(self, arrays: Mapping[str, Any]) -> np.ndarray:
        """The symbol values from input arrays by name (symbols of absent inputs are 0)."""
        return symbol_values(self.names, arrays, self.table)

    def __call__(self, exprs: Any, state: Mapping[str, Any]) -> np.ndarray:
        key = id(exprs)
        if key not in self._cache:
            flat = list(exprs) if not isinstance(exprs, se.DenseMatrix) else list(exprs)
            self._cache[key] = (exprs, se.Lambdify(self.symbols, flat, real=True, cse=True))
        f = self._cache[key][1]
        return np.asarray(f(state["vector"]), dtype=float).ravel()


def sample_state(model: Model, ev: Evaluator, rng: np.random.Generator,
                 physical: dict[str, Any] | None = None,
                 R_r: np.ndarray | None = None, x_r: np.ndarray | None = None,
                 nu: np.ndarray | None = None) -> dict[str, Any]:
    """A random consistent state; fixed pieces may be given (used by the FD check)."""
    m = model
    n = m.n_points
    for _ in range(1000):
        phys = physical or {
            "A_bar": random_A_bar(rng), "R_c": random_rotation(rng),
            "p_c": rng.uniform(-0.3, 0.3, 3), "x_p": rng.uniform(-1, 1, (3, n)),
        }
        Rr = random_rotation(rng) if R_r is None else R_r
        xr = rng.uniform(-1, 1, 3) if x_r is None else x_r
        vals: dict[str, Any] = {"phys": phys, "R_r": Rr, "x_r": xr,
                "nu": rng.normal(size=6) if nu is None else nu,
                "p_d": rng.uniform(0, 640, 2 * n)}
        arrays: dict[str, Any] = {**phys, "R_r": Rr, "x_r": xr, "nu": vals["nu"]}
        state: dict[str, Any] = {"vector": ev.vector(arrays)}
        z = ev(ev.z, state)
        if np.min(np.abs(z)) < 0.1 and physical is None:
            continue
        num = ev(ev.numerators, state)
        p = num / np.repeat(z, 2)
        theta = ev(ev.theta, state)
        theta_hat = theta * (1 + 0.2 * rng.normal(size=theta.size))
        arrays.update(p=p, p_d=vals["p_d"], Theta=theta_hat)
        estimate = {"vector": ev.vector(arrays)}
        nh, zh = ev(ev.n_hat, estimate), ev(ev.z_hat, estimate)
        if np.min(np.abs(zh)) < 0.1 and physical is None:
            continue
        arrays["p_hat"] = nh / np.repeat(zh, 2)
        state["vector"] = ev.vector(arrays)
        state.update(z=z, p=p, theta=theta, theta_hat=theta_hat, z_hat=zh, **vals)
        return state
    raise RuntimeError("could not sample a state with depths away from zero")
