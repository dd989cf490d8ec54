"""The camera-rate loop of the laws beyond the paper's (:mod:`vsgen.runtime.laws.dls`), on a
backend's functions: the CasADi and numpy routes run it, and it is the reference of the C
backend's generated ``<prefix>_law_sensing_run``
(:class:`~vsgen.runtime.backends.c_law_sampled.CLawSampledLoop`, the same steps in C, held to
this to 1e-9 by tests/runtime/test_c_law_sampled.py). The command and the estimator update
once per frame, u is held between frames, the plant integrates q̇ = u at ``integrator.dt``
(exactly: u is constant over a step) and stops at its joint limits. Frames, latency, noise, the field of view and the
limits are :mod:`~vsgen.runtime.backends.sampling`'s, as for the paper's law
(:mod:`~vsgen.runtime.backends.sampled`); the mathematics of the command and of Θ̂̇ are the
ideal loop's (:func:`~vsgen.runtime.backends.law_loop.law_command`,
:func:`~vsgen.runtime.backends.law_loop.theta_rate`).

Discretisation over a frame of hold h at time t (the continuous laws: docs/laws.md):
  * command: the DLS step (or the transpose law above ``switch_px``) at the frame's measured
    pixels and joint reading, saturated, then scaled into the joint-rate limits. The transpose
    law is held as its flow over the hold on the model ė = L̂u (L̂ the interaction matrix at
    Θ̂; :func:`transpose_hold_step`): the held −k_TMᵀe is
    unstable at 30 Hz on S1/S2 (k_T·h·max|eig(LMᵀ)| = 37 and 50 against 2); the DLS step is
    held as it is (k·h·max|eig(LM⁺_μ)| = 0.2);
  * excitation (t < T_e): u = (q_e(min(t + h, T_e)) − q_e(t))/h with q_e(t) = a sin(2πjt/T_e):
    the designed motion is followed exactly at the frames, and the arm is back at q(0) at the
    first frame at or after T_e;
  * Θ̂ (paper, prediction, history): one explicit Euler step Θ̂⁺ = Θ̂ + h·Θ̂̇ of the projected
    rate; with the norm gauge the step is on the tangent and Θ̂⁺ is then scaled back to |Θ̂|
    (the retraction onto the sphere: the gauge holds exactly, not to O(h²));
  * Γ exactly: Γ⁺ = (Γ⁻¹ + 2hW̄ᵀW̄)⁻¹ by the matrix-inversion lemma
    (:func:`~vsgen.runtime.backends.sampled.exact_gamma_update`), W̄ held over the frame;
  * H (history): H⁺ = H + h_r W̄(p_m)ᵀW̄(p_m), the recorded rows of the frame weighted by its
    recorded time h_r = min(h, t_s − t) (h with ``history_s = "all"``); at the frame whose hold
    contains t_s (t < t_s ≤ t + h) Θ̂⁺ is replaced by the recorded-data estimate of H⁺
    (:func:`~vsgen.runtime.backends.law_loop.recorded_estimate`), as the ideal loop does at
    the step that crosses t_s.
The identification terms (p̂ and W̄ of the prediction error, the recorded W̄(p_m), the depth
projection) pair the frame's pixels with the joint reading taken when the image was (the step
max(k − L, 0) of the latency, a ring of past q): W̄(p)Θ = 0 holds for pixels and pose of one
instant. The command, W3 and the logged p̂, ẑ use the current joint reading. A feature outside
the image (``on_fov_exit = "continue"``) drops out: its rows of M, e, W3, W̄, p̃ and of the
recorded data are zero. Rows logged: :data:`~vsgen.runtime.backends.sampled.SAMPLED_ROW_KEYS`
(v_theta NaN: these laws have no Lyapunov function). A step that cannot be taken (a singular
DLS step, a Γ update without a Cholesky factor: :func:`checked_gamma_update`) raises
:class:`~vsgen.runtime.laws.base.LoopFailure` with the rows before it, as the C loop does.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vsgen.runtime.laws.base import LoopFailure  # type: ignore[import-not-found, unused-ignore]  # (mypy does not follow the import hook)

from .base import BackendError
from .law_loop import LawOptions, LawState, law_command, recorded_estimate, theta_rate
from .sampled import SAMPLED_ROW_KEYS, HeldLoopDriver, exact_gamma_update, initial_aux, record_frame
from .sampling import SamplingPlan, SensingLayout, advance_joints, limit_rates, measure, visible

__all__ = ["GAMMA_UPDATE_FAILED", "LawSampledState", "PythonLawSampledLoop",
           "checked_gamma_update", "excitation_command", "expm", "transpose_hold_step"]

Array = NDArray[np.float64]
GAMMA_UPDATE_FAILED = ("the frame's Gamma update: I/(2h) + Wbar Gamma Wbar' not positive "
                       "definite (a non-finite or indefinite Gamma)")


class LawSampledState(LawState):
    """The laws' state x = [q, t, Θ̂, Γ, H] plus the camera loop's ``aux``
    (:class:`~vsgen.runtime.backends.sampling.SensingLayout`) and ``q_hist``, the joint positions of the
    last L + 1 steps (the ring of the pixel history)."""

    def __init__(self, x: Array, n_joints: int, n_params: int, aux: Array, q_hist: Array) -> None:
        super().__init__(x, n_joints, n_params)
        self.aux, self.q_hist = aux, q_hist

    def copy(self) -> LawSampledState:
        return LawSampledState(self.x.copy(), self.n_joints, self.n_params, self.aux.copy(),
                               self.q_hist.copy())


def checked_gamma_update(Gamma: Array, Wbar: Array, h: float) -> Array:
    """:func:`~vsgen.runtime.backends.sampled.exact_gamma_update`, refused (BackendError) as the
    C refuses it: when I/(2h) + W̄ΓW̄ᵀ has no Cholesky factor (indefinite or not finite)."""
    M = np.eye(len(Wbar)) / (2.0 * h) + (Wbar @ Gamma) @ Wbar.T
    try:
        ok = bool(np.isfinite(M).all()) and bool(np.isfinite(np.linalg.cholesky(M)).all())
    except np.linalg.LinAlgError:
        ok = False
    if not ok:
        raise BackendError(GAMMA_UPDATE_FAILED)
    return exact_gamma_update(Gamma, Wbar, h)


def excitation_command(o: LawOptions, t: float, h: float, n_joints: int) -> Array:
    """The held rate that moves the arm from q_e(t) to q_e(min(t + h, T_e)) over h."""
    w = 2 * np.pi * np.arange(1, n_joints + 1) / o.excitation_s
    end = min(t + h, o.excitation_s)
    out: Array = o.excitation_amplitude * (np.sin(w * end) - np.sin(w * t)) / h
    return out


def expm(X: Array) -> Array:
    """exp(X) by scaling and squaring of an 18-term Taylor series (small dense matrices)."""
    n_sq = max(0, int(np.ceil(np.log2(max(float(np.max(np.sum(np.abs(X), axis=1))), 1e-300)))) + 1)
    Y = X / 2.0 ** n_sq
    out, term = np.eye(len(X)), np.eye(len(X))
    for j in range(1, 19):
        term = term @ Y / j
        out = out + term
    for _ in range(n_sq):
        out = out @ out
    return out


def transpose_hold_step(M: Array, L_hat: Array, e: Array, k: float, hold: float) -> Array:
    """The held rate of the transpose law u = −kMᵀe over a hold h on the model ė = L̂u:
    u = −kMᵀē, ē = (1/h)∫₀ʰ exp(−skL̂Mᵀ)e ds the model's mean error over the hold (the top
    right of exp([[−hkL̂Mᵀ, e], [0, 0]])). Then e + hL̂u = exp(−hkL̂Mᵀ)e: every mode the
    continuous flow contracts (Re eig(L̂Mᵀ) > 0) contracts over the hold for any kh, where the
    held −kMᵀe overshoots once kh·|eig(L̂Mᵀ)| > 2; it is −kMᵀe + O(h) for small kh."""
    n = e.size
    X = np.zeros((n + 1, n + 1))
    X[:n, :n] = -hold * k * (L_hat @ M.T)
    X[:n, n] = e
    out: Array = -k * M.T @ expm(X)[:n, n]
    return out


class PythonLawSampledLoop(HeldLoopDriver[LawSampledState]):
    """The laws' camera-rate loop (module docstring) on the backend ``be``."""

    inverse_iterations = 200

    def __init__(self, be: Any, scenario: Any, plan: SamplingPlan, opts: LawOptions) -> None:
        s = scenario
        self.be, self.plan, self.opts = be, plan, opts
        self.truth = (s.A_bar, s.R_c, s.p_c, s.x_p)
        self.dh, self.p_d, self.n = s.dh, np.asarray(s.p_d, float), s.n_points
        self.n_params, self.nj = be.n_params, plan.n_joints
        self.layout = SensingLayout(be.spec)
        self.off = self.layout.aux

    def initial_state(self, q0: ArrayLike, theta_hat0: ArrayLike, Gamma0: ArrayLike
                      ) -> LawSampledState:
        base = LawState.initial(q0, theta_hat0, Gamma0)
        q_hist = np.tile(base.q, (self.plan.latency_steps + 1, 1))
        return LawSampledState(base.x, self.nj, base.n_params, initial_aux(self.plan, self.layout),
                               q_hist)

    def step(self, state: LawSampledState, dt: float, method: str = "rk4"
             ) -> tuple[LawSampledState, dict[str, Any]]:
        """One integrator step; a step that cannot be taken raises :class:`LoopFailure`."""
        try:
            return super().step(state, dt, method)
        except BackendError as exc:
            raise LoopFailure(str(exc)) from None

    def run(self, state: LawSampledState, dt: float, n_steps: int, method: str = "rk4"
            ) -> tuple[LawSampledState, dict[str, NDArray[Any]]]:
        """``n_steps`` steps; a failure at step j raises :class:`LoopFailure` with the j rows
        before it (as the C loop does)."""
        rows: dict[str, list[Any]] = {k: [] for k in SAMPLED_ROW_KEYS}
        for j in range(n_steps):
            try:
                state, info = self.step(state, dt, method)
            except LoopFailure as f:
                raise LoopFailure(f.detail, j, {k: np.array(v) for k, v in rows.items()}) from None
            for key in SAMPLED_ROW_KEYS:
                rows[key].append(info[key])
        return state, {k: np.array(v) for k, v in rows.items()}

    # ------------------------------------------------------------ one frame
    def _frame(self, st: LawSampledState, q: Array, frame: int) -> None:
        """Process frame ``frame``: measure, command, update the estimate (in place)."""
        be, plan, o, off, aux = self.be, self.plan, self.opts, self.off, st.aux
        k, L, NR = int(aux[off["k"]]), plan.latency_steps, 2 * self.n
        src = max(k - L, 0) % (L + 1)
        pm = measure(aux[off["hist"] + src * NR:off["hist"] + (src + 1) * NR], plan, frame)
        vis = visible(pm, plan)
        rows = np.repeat(vis, 2)
        p_use = np.where(rows, pm, self.p_d)
        noise = plan.joint_noise[frame]
        R, xr = be.fkine(q + noise, self.dh)
        J = be.jacob0(q + noise, self.dh)
        th, t, h = st.theta_hat.copy(), st.t, float(plan.hold_s[frame])
        u, scale = self._command(R, xr, J, p_use, rows, th, t, h)
        p_hat, z_hat = be.predict(R, xr, th)
        n_proj = 0
        if o.estimator != "frozen":
            capture = (R, xr, J) if L == 0 else self._pose(st.q_hist[src] + noise)
            n_proj = self._estimate(st, (R, xr, J), capture, u, p_use, rows, th, t, h)
        record_frame(aux, off, u, scale, n_proj, vis, pm, p_hat, z_hat, frame)

    def _pose(self, q: Array) -> tuple[Array, Array, Array]:
        R, xr = self.be.fkine(q, self.dh)
        return R, xr, self.be.jacob0(q, self.dh)

    def _command(self, R: Array, xr: Array, J: Array, p_use: Array, rows: NDArray[np.bool_],
                 th: Array, t: float, h: float) -> tuple[Array, float]:
        """The frame's u (excitation, or the law's command on the visible rows), then scaled
        into the joint-rate limits."""
        o, be = self.opts, self.be
        if o.excitation_s > 0 and t < o.excitation_s:
            u, scale = excitation_command(o, t, h, self.nj), 1.0
        else:
            Lh = np.asarray(be.interaction(R, xr, J, p_use, th), float) * rows[:, None]
            M = Lh if o.matrix == "L" else \
                np.asarray(be.Pi(R, xr, J, p_use, self.p_d, th), float) * rows[:, None]
            u, scale = law_command(M, p_use - self.p_d, o, int(np.sum(rows)) // 2,
                                   lambda M_, e_: transpose_hold_step(M_, Lh, e_, o.k_transpose, h))
        s2 = limit_rates(u, self.plan)
        return u * s2, scale * s2

    def _estimate(self, st: LawSampledState, now: tuple[Array, Array, Array],
                  capture: tuple[Array, Array, Array], u: Array, p_use: Array,
                  rows: NDArray[np.bool_], th: Array, t: float, h: float) -> int:
        """Θ̂, Γ and H over one frame (module docstring); returns the projections that acted."""
        be, o, p, n = self.be, self.opts, self.n_params, self.nj + 1
        Rc, xc, Jc = capture
        p_hat, z_hat = be.predict(Rc, xc, th)
        W3 = np.asarray(be.regressors(*now, u, p_use, self.p_d, p_hat)[0], float) * rows[:, None]
        Wb = np.asarray(be.regressors(Rc, xc, Jc, u, p_use, self.p_d, p_hat)[1], float) \
            * rows[:, None]
        G, H = st.Gamma.copy(), st.H.copy()
        td, n_proj = theta_rate(o, W3, Wb, p_use - self.p_d, np.where(rows, p_use - p_hat, 0.0),
                                th, G, H, np.asarray(be.depth_regressor(Rc, xc), float), z_hat)
        new = th + h * td
        if o.gauge == "norm":
            new *= np.linalg.norm(th) / np.linalg.norm(new)
        x = st.x
        x[n + p:n + p + p * p] = checked_gamma_update(G, Wb, h).ravel(order="F")
        hs = o.history_s
        if o.estimator == "history" and (hs < 0 or t < hs):
            Wm = np.asarray(be.regressors(Rc, xc, Jc, u, p_use, self.p_d, p_use)[1], float) \
                * rows[:, None]
            H = H + (h if hs < 0 else min(h, hs - t)) * (Wm.T @ Wm)
            x[n + p + p * p:] = H.ravel(order="F")
            if 0 < hs <= t + h:
                new = recorded_estimate(H, o.theta_scale, new, self.inverse_iterations)
        x[n:n + p] = new
        return int(n_proj)

    # ------------------------------------------------------------ one step
    def _step(self, state: LawSampledState, dt: float) -> tuple[LawSampledState, dict[str, Any]]:
        st = state.copy()
        be, plan, off, NR, aux = self.be, self.plan, self.off, 2 * self.n, st.aux
        q = st.q.copy()
        k, frame, L = int(aux[off["k"]]), int(aux[off["frame"]]), plan.latency_steps
        R, xr = be.fkine(q, self.dh)
        pix, z = be.pixels(*self.truth, R, xr)
        slot = k % (L + 1)
        aux[off["hist"] + slot * NR:off["hist"] + (slot + 1) * NR] = pix
        st.q_hist[slot] = q
        if frame < plan.n_frames and k == int(plan.frame_steps[frame]):
            self._frame(st, q, frame)
        nj, at = self.nj, self.off["at_limit"]
        u = aux[off["u"]:off["u"] + nj].copy()
        qn, hits = advance_joints(q, u, dt, plan, aux[at:at + nj])
        aux[off["hits"]] += hits
        aux[off["k"]] = k + 1
        info = {"q": q, "theta_hat": state.theta_hat.copy(), "v_theta": math.nan,
                "u": u, "p": np.asarray(pix, float), "z": np.asarray(z, float),
                "p_hat": aux[off["p_hat"]:off["p_hat"] + NR].copy(),
                "z_hat": aux[off["z_hat"]:off["z_hat"] + self.n].copy(),
                "scale": float(aux[off["scale"]]), "proj_active": int(aux[off["n_proj"]]),
                "p_meas": aux[off["p_meas"]:off["p_meas"] + NR].copy(),
                "n_visible": int(aux[off["n_visible"]]), "limit_hits": hits}
        info["e"] = info["p"] - self.p_d
        st.x[:nj] = qn
        st.x[nj] += dt * 1.0
        return st, info

