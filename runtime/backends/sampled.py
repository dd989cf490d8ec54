"""The camera-rate closed loop: the controller, Θ̂ and Γ update once per frame, u is held between
frames, the plant integrates q̇ = u at ``integrator.dt`` (exactly: u is constant over a step)
and stops at its joint limits. Frames, latency, noise: :mod:`~vsgen.runtime.backends.sampling`.

Discrete estimator over a frame of hold h (the continuous law is (44)–(49)):
  * Γ exactly: (49) is d/dt Γ⁻¹ = 2W̄ᵀW̄, so with W̄ held over the frame Γ⁻¹ grows by 2h W̄ᵀW̄ and
    the matrix-inversion lemma gives Γ⁺ = Γ − Y ᵀ(I/(2h) + Y W̄ᵀ)⁻¹ Y with Y = W̄Γ: a 2N×2N
    solve, Γ⁺ stays symmetric positive definite for any h (an Euler step Γ − 2hYᵀY does not).
  * Θ̂ by one explicit Euler step of the projected (44): Θ̂⁺ = Θ̂ + h·Proj{Γ g}.
  * s = Θ̃ᵀΓ⁻¹Θ̃ (for V) exactly from the two: s⁺ = s − 2h cᵀΘ̃ + h cᵀδ + 2h|W̄Θ̃⁺|², with
    δ = Θ̂⁺ − Θ̂ = hΓc and c = g − Σ σ_i a_i (the projection's multipliers), no inverse needed.
A feature outside the image (``on_fov_exit = "continue"``) drops out: its e rows are zero (p is
replaced by p_d in (27)), its rows of W3 and W̄ are zero, and p̃ is zero there.

Rows logged per step: the kernel's (q, Θ̂, s, u, p, z, p̂, ẑ, scale, projections) plus
``p_meas`` (the pixels the controller holds: the last frame's, held between frames),
``n_visible`` and ``limit_hits`` (joints newly stopped at a limit in that step).
"""
from __future__ import annotations

import math
from typing import Any, Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

from .base import ClosedLoopState
from .closed_loop import project
from .sampling import (
    SamplingPlan,
    SensingLayout,
    advance_joints,
    limit_rates,
    measure,
    visible,
)

__all__ = ["SAMPLED_ROW_KEYS", "HeldLoopDriver", "PythonSampledLoop", "SampledState", "exact_gamma_update",
           "record_frame"]

COMMANDS = ("transpose", "pseudo_inverse")
SAMPLED_ROW_KEYS = ("q", "theta_hat", "v_theta", "u", "p", "z", "p_hat", "z_hat", "scale",
                    "proj_active", "p_meas", "n_visible", "limit_hits")


class SampledState(ClosedLoopState):
    """The kernel's state x = [q, Θ̂, Γ, s] plus the loop's extra state ``aux``
    (:class:`~vsgen.runtime.backends.sampling.SensingLayout`)."""

    def __init__(self, x: NDArray[np.float64], n_params: int, aux: NDArray[np.float64]) -> None:
        super().__init__(x, n_params)
        self.aux = aux

    def copy(self) -> SampledState:
        return SampledState(self.x.copy(), self.n_params, self.aux.copy())


def exact_gamma_update(Gamma: NDArray[np.float64], Wbar: NDArray[np.float64], h: float
                       ) -> NDArray[np.float64]:
    """Γ⁺ = (Γ⁻¹ + 2h W̄ᵀW̄)⁻¹ by the matrix-inversion lemma, upper triangle mirrored."""
    Y = Wbar @ Gamma
    M = np.eye(len(Wbar)) / (2.0 * h) + Y @ Wbar.T
    G = Gamma - Y.T @ np.linalg.solve(M, Y)
    return np.triu(G) + np.triu(G, 1).T


def initial_aux(plan: SamplingPlan, layout: SensingLayout) -> NDArray[np.float64]:
    aux = np.zeros(layout.aux_size(plan.latency_steps))
    aux[layout.aux["scale"]] = 1.0
    return aux



def record_frame(aux: NDArray[np.float64], off: dict[str, int], u: NDArray[np.float64],
                 scale: float, n_proj: int, vis: NDArray[Any], p_meas: NDArray[np.float64],
                 p_hat: NDArray[np.float64], z_hat: NDArray[np.float64], frame: int) -> None:
    """Write one frame's held command and its record into the camera-rate loop's aux block."""
    NR, n = p_meas.size, vis.size
    aux[off["u"]:off["u"] + u.size] = u
    aux[off["scale"]], aux[off["n_proj"]] = scale, n_proj
    aux[off["n_visible"]] = int(np.sum(vis))
    aux[off["p_meas"]:off["p_meas"] + NR] = p_meas
    aux[off["p_hat"]:off["p_hat"] + NR] = p_hat
    aux[off["z_hat"]:off["z_hat"] + n] = z_hat
    aux[off["visible"]:off["visible"] + n] = vis
    aux[off["frame"]] = frame + 1

S = TypeVar("S")


class HeldLoopDriver(Generic[S]):
    """The loop interface of the camera-rate loops over their ``_step``: q̇ = u is constant over
    an integration step, so the step method is irrelevant."""

    def _step(self, state: S, dt: float) -> tuple[S, dict[str, Any]]:
        raise NotImplementedError

    def step(self, state: S, dt: float, method: str = "rk4") -> tuple[S, dict[str, Any]]:
        """One integrator step."""
        with np.errstate(all="ignore"):
            return self._step(state, dt)

    def evaluate(self, state: S) -> dict[str, Any]:
        return self.step(state, 1e-300)[1]

    def run(self, state: S, dt: float, n_steps: int, method: str = "rk4"
            ) -> tuple[S, dict[str, NDArray[Any]]]:
        rows: dict[str, list[Any]] = {k: [] for k in SAMPLED_ROW_KEYS}
        for _ in range(n_steps):
            state, info = self.step(state, dt, method)
            for key in SAMPLED_ROW_KEYS:
                rows[key].append(info[key])
        return state, {k: np.array(v) for k, v in rows.items()}


class PythonSampledLoop(HeldLoopDriver[SampledState]):
    """The camera-rate loop on a backend's functions (every route; the reference of C).

    ``command`` is "transpose" (the paper's u = −kΠ̂ᵀe, Θ̂ and Γ adapted unless ``adapt`` is
    False) or "pseudo_inverse" (classical IBVS u = −λL⁺e with the fixed ``theta_used``)."""

    def __init__(self, be: Any, scenario: Any, plan: SamplingPlan, command: str, *, k: float,
                 alpha: float = 0.0, epsilon: float = 0.0, u_max: float = 0.0,
                 adapt: bool = True, theta: NDArray[np.float64] | None = None,
                 theta_used: NDArray[np.float64] | None = None) -> None:
        s = scenario
        if command not in COMMANDS:
            raise ValueError(f"command must be one of {COMMANDS}, got {command!r}")
        self.be, self.plan, self.transpose = be, plan, command == "transpose"
        self.truth = (s.A_bar, s.R_c, s.p_c, s.x_p)
        self.dh, self.p_d, self.n = s.dh, np.asarray(s.p_d, float), s.n_points
        self.k, self.alpha, self.eps, self.u_max = float(k), float(alpha), float(epsilon), float(u_max)
        self.adapt, self.n_params = bool(adapt), be.n_params
        self.theta = None if theta is None else np.asarray(theta, float)
        self.theta_used = theta_used
        self.nj = plan.n_joints
        self.layout = SensingLayout(be.spec)
        self.off = self.layout.aux

    def initial_state(self, q0: Any, theta_hat0: Any, Gamma0: Any) -> SampledState:
        base = ClosedLoopState.initial(q0, theta_hat0, Gamma0, self.theta)
        return SampledState(base.x, base.n_params, initial_aux(self.plan, self.layout))

    # ------------------------------------------------------------ one frame
    def _frame(self, x: NDArray[np.float64], aux: NDArray[np.float64], q: NDArray[np.float64],
               frame: int) -> None:
        """Process frame ``frame``: measure, control, update the estimate (in place)."""
        be, plan, o, p = self.be, self.plan, self.off, self.n_params
        k, L, NR = int(aux[o["k"]]), plan.latency_steps, 2 * self.n
        src = max(k - L, 0) % (L + 1)
        pm = measure(aux[o["hist"] + src * NR:o["hist"] + (src + 1) * NR], plan, frame)
        vis = visible(pm, plan)
        rows = np.repeat(vis, 2)
        p_use = np.where(rows, pm, self.p_d)
        qm = q + plan.joint_noise[frame]
        R, xr = be.fkine(qm, self.dh)
        J = be.jacob0(qm, self.dh)
        th = x[self.nj:self.nj + p]
        u, scale = self._control(R, xr, J, p_use, rows, th)
        p_hat, z_hat = be.predict(R, xr, th) if self.transpose or self.theta_used is None \
            else be.predict(R, xr, self.theta_used)
        n_proj = 0
        if self.transpose and self.adapt:
            n_proj = self._estimate(x, R, xr, J, u, p_use, pm, rows, p_hat, z_hat,
                                    float(plan.hold_s[frame]))
        record_frame(aux, o, u, scale, n_proj, vis, pm, p_hat, z_hat, frame)

    def _control(self, R: Any, xr: Any, J: Any, p_use: NDArray[np.float64],
                 rows: NDArray[np.bool_], th: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
        """u of the law, saturated (|u|∞ ≤ u_max), then scaled into the joint-rate limits."""
        be = self.be
        if self.transpose:
            u = np.asarray(be.control(R, xr, J, p_use, self.p_d, th, self.k), float)
        else:
            L = np.asarray(be.interaction(R, xr, J, p_use, self.theta_used), float)[rows]
            if not np.all(np.isfinite(L)):     # before LAPACK, which would print, then fail
                raise np.linalg.LinAlgError("image Jacobian not finite (least squares failed)")
            u = -self.k * np.linalg.lstsq(L, (p_use - self.p_d)[rows], rcond=None)[0]
        umax = float(np.max(np.abs(u)))
        scale = self.u_max / umax if self.u_max > 0 and umax > self.u_max else 1.0
        u = u * scale
        s2 = limit_rates(u, self.plan)
        return u * s2, scale * s2

    def _estimate(self, x: NDArray[np.float64], R: Any, xr: Any, J: Any, u: Any, p_use: Any,
                  pm: Any, rows: NDArray[np.bool_], p_hat: Any, z_hat: Any, h: float) -> int:
        """Θ̂, Γ and s over one frame (module docstring); returns the projections that acted."""
        be, p, nj = self.be, self.n_params, self.nj
        W3, Wb = (np.asarray(a, float) for a in be.regressors(R, xr, J, u, p_use, self.p_d, p_hat))
        W3, Wb = W3 * rows[:, None], Wb * rows[:, None]
        e = p_use - self.p_d
        pt = np.where(rows, pm - p_hat, 0.0)
        G = x[nj + p:nj + p + p * p].reshape(p, p, order="F")
        th = x[nj:nj + p].copy()
        g = self.alpha * Wb.T @ pt + W3.T @ e
        td = G @ g
        Zd = np.asarray(be.depth_regressor(R, xr), float)
        sigma = np.zeros(self.n)
        n_proj = project(G, Zd, z_hat, self.eps, td, sigma)
        delta = h * td
        x[nj:nj + p] = th + delta
        x[nj + p:nj + p + p * p] = exact_gamma_update(G, Wb, h).ravel(order="F")
        if self.theta is not None and math.isfinite(x[-1]):
            c = g - Zd.T @ sigma
            tt = self.theta - th
            wt = Wb @ (tt - delta)
            x[-1] = x[-1] - 2.0 * h * (c @ tt) + h * (c @ delta) + 2.0 * h * (wt @ wt)
        return int(n_proj)

    # ------------------------------------------------------------ one step
    def _step(self, state: SampledState, dt: float) -> tuple[SampledState, dict[str, Any]]:
        x, aux = state.x.copy(), state.aux.copy()
        be, plan, o, NR = self.be, self.plan, self.off, 2 * self.n
        nj = self.nj
        q = x[:nj].copy()
        k, frame, L = int(aux[o["k"]]), int(aux[o["frame"]]), plan.latency_steps
        R, xr = be.fkine(q, self.dh)
        pix, z = be.pixels(*self.truth, R, xr)
        slot = k % (L + 1)
        aux[o["hist"] + slot * NR:o["hist"] + (slot + 1) * NR] = pix
        if frame < plan.n_frames and k == int(plan.frame_steps[frame]):
            self._frame(x, aux, q, frame)
        u = aux[o["u"]:o["u"] + nj].copy()
        at = aux[o["at_limit"]:o["at_limit"] + nj]
        qn, hits = advance_joints(q, u, dt, plan, at)
        aux[o["hits"]] += hits
        aux[o["k"]] = k + 1
        info = {"q": q, "theta_hat": state.x[nj:nj + self.n_params].copy(), "v_theta": float(state.x[-1]),
                "u": u, "p": np.asarray(pix, float), "z": np.asarray(z, float),
                "p_hat": aux[o["p_hat"]:o["p_hat"] + NR].copy(),
                "z_hat": aux[o["z_hat"]:o["z_hat"] + self.n].copy(),
                "scale": float(aux[o["scale"]]), "proj_active": int(aux[o["n_proj"]]),
                "p_meas": aux[o["p_meas"]:o["p_meas"] + NR].copy(),
                "n_visible": int(aux[o["n_visible"]]), "limit_hits": hits}
        info["e"] = info["p"] - self.p_d
        x[:nj] = qn
        return SampledState(x, self.n_params, aux), info

