"""The closed loop of the paper in numpy on top of a backend's functions (the CasADi and
numpy routes). The C route runs the same algorithm in the generated kernel."""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from .base import Arm, Array, BackendError, ClosedLoopState, chain_inputs, run_by_steps

if TYPE_CHECKING:
    from .base import Backend

METHODS = ("rk4", "euler")


def update_terms(Gamma: Array, W3: Array, Wbar: Array, e: Array, p_tilde: Array,
                 alpha: float) -> tuple[Array, Array, Array]:
    """Θ̂̇ before projection (44), Γ̇ (49), and g = αW̄ᵀp̃ + W3ᵀe (so Θ̂̇ = Γg)."""
    g: Array = alpha * Wbar.T @ p_tilde + W3.T @ e
    Y = Wbar @ Gamma
    return Gamma @ g, symmetric_from_upper(-2.0 * Y.T @ Y), g


def symmetric_from_upper(M: Array) -> Array:
    """M's upper triangle mirrored below: exactly symmetric (BLAS products such as YᵀY are not,
    their blocking decides the rounding of each entry separately)."""
    upper: Array = np.triu(M)
    return upper + np.triu(M, 1).T


def project(Gamma: Array, Zd: Array, z_hat: Array, eps: float, theta_dot: Array,
            scales: Array | None = None) -> int:
    """Γ-weighted projection keeping W2Θ̂2i ≥ ε (in place): Θ̂̇ −= scales_i Γ a_i with a_i the
    row i of Zd; returns how many acted (and fills ``scales`` when given)."""
    count = 0
    for i in range(len(z_hat)):
        if z_hat[i] > eps:
            continue
        a = Zd[i]
        slope = a @ theta_dot
        if slope >= 0.0:
            continue
        Ga = Gamma @ a
        denom = a @ Ga
        if denom <= 0.0:
            continue
        theta_dot -= (slope / denom) * Ga
        if scales is not None:
            scales[i] = slope / denom
        count += 1
    return count


class PythonClosedLoop:
    """q̇ = u, u = −kΠ̂ᵀe (27) saturated, projected (44), (48), (49)."""

    def __init__(self, be: Backend, A_bar: ArrayLike, R_c: ArrayLike, p_c: ArrayLike,
                 x_p: ArrayLike, arm: Arm, p_d: ArrayLike, k: float, alpha: float,
                 epsilon: float, u_max: float, adapt: bool = True,
                 theta: ArrayLike | None = None) -> None:
        self.be = be
        self.truth = (np.asarray(A_bar, float), np.asarray(R_c, float), np.asarray(p_c, float),
                      np.asarray(x_p, float))
        self.arm, self.p_d = arm, np.asarray(p_d, float)
        self._chain = chain_inputs(arm, be.n_joints)      # converted once, not at every stage
        self._fkine, self._jacob0 = be._robot("fkine"), be._robot("jacob0")
        self.k, self.alpha, self.eps, self.u_max = float(k), float(alpha), float(epsilon), float(u_max)
        self.adapt = bool(adapt)
        self.n_params = be.n_params
        self.theta = None if theta is None else np.asarray(theta, float)

    def initial_state(self, q0: ArrayLike, theta_hat0: ArrayLike,
                      Gamma0: ArrayLike) -> ClosedLoopState:
        return ClosedLoopState.initial(q0, theta_hat0, Gamma0, self.theta)

    def _rhs(self, x: Array) -> tuple[Array, dict[str, Any]]:
        be, p = self.be, self.n_params
        st = ClosedLoopState(x, p)
        q = np.array(st.q)
        R, xr = self._fkine(q, *self._chain)
        J = self._jacob0(q, *self._chain)[0]
        pix, z = be.pixels(*self.truth, R, xr)
        th = st.theta_hat
        u = be.control(R, xr, J, pix, self.p_d, th, self.k)
        p_hat, z_hat = be.predict(R, xr, th)
        umax = np.max(np.abs(u))
        scale = self.u_max / umax if self.u_max > 0 and umax > self.u_max else 1.0
        u = u * scale
        dx = np.zeros_like(x)
        n = st.n_joints
        dx[:n] = u
        n_proj = 0
        if self.adapt:
            W3, Wbar = be.regressors(R, xr, J, u, pix, self.p_d, p_hat)
            e = pix - self.p_d
            td, Gd, g = update_terms(st.Gamma, W3, Wbar, e, pix - p_hat, self.alpha)
            Zd = be.depth_regressor(R, xr)
            scales = np.zeros(len(z_hat))
            n_proj = project(st.Gamma, Zd, z_hat, self.eps, td, scales)
            dx[n:n + p] = td
            dx[n + p:n + p + p * p] = Gd.ravel(order="F")
            if self.theta is not None:   # ds/dt, s = Θ̃ᵀΓ⁻¹Θ̃: 2|W̄Θ̃|² − 2Θ̃ᵀ(g − Σ scales_i a_i)
                tt = self.theta - th
                dx[-1] = 2.0 * np.sum((Wbar @ tt) ** 2) - 2.0 * tt @ (g - Zd.T @ scales)
        info = {"u": u, "p": pix, "z": z, "p_hat": p_hat, "z_hat": z_hat, "e": pix - self.p_d,
                "scale": scale, "proj_active": n_proj}
        return dx, info

    def evaluate(self, state: ClosedLoopState) -> dict[str, Any]:
        return self._rhs(state.x)[1]

    def step(self, state: ClosedLoopState, dt: float,
             method: str = "rk4") -> tuple[ClosedLoopState, dict[str, Any]]:
        if method not in METHODS:
            raise BackendError(f"integration method '{method}' is not known; allowed: "
                               f"{', '.join(METHODS)}")
        x = state.x
        k1, info = self._rhs(x)
        if method == "euler":
            return ClosedLoopState(x + dt * k1, self.n_params), info
        k2, _ = self._rhs(x + 0.5 * dt * k1)
        k3, _ = self._rhs(x + 0.5 * dt * k2)
        k4, _ = self._rhs(x + dt * k3)
        return ClosedLoopState(x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4), self.n_params), info

    def run(self, state: ClosedLoopState, dt: float, n_steps: int,
            method: str = "rk4") -> tuple[ClosedLoopState, dict[str, Any]]:
        """``n_steps`` steps; see ``base.run_by_steps``."""
        return run_by_steps(self, state, dt, n_steps, method)
