"""Classic IBVS: u = −λ L⁺ e = −λ J_r⁺ L_img⁺ e with the joint-space image Jacobian L of a fixed
Θ (the true one: ``ibvs_true``; the wrong initial estimate Θ̂(0): ``ibvs_wrong``), saturated,
and q̇ = u integrated with the scenario's fixed-step method. No Lyapunov function: V is NaN.

The ideal loop runs in numpy (:class:`IbvsLoop`, L⁺e by least squares) and, on the C backend,
in the laws' generated C loop (:class:`CIbvsLoop`): Θ̂ frozen at the Θ used, the matrix L, no
damping (μ = 0), no transpose phase and no excitation, so that its step −λ(LᵀL)⁻¹Lᵀe is
−λL⁺e while L has full column rank. A step where LᵀL is numerically singular (its Cholesky
factor fails) is taken by least squares as in the numpy loop."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsgen.runtime.backends.base import BackendError
from vsgen.runtime.backends.law_loop import CLawLoop, LawOptions, LawState
from vsgen.runtime.laws.base import INFO_KEYS, ROW_KEYS, Controller, LoopFailure, kernel_u_max
from vsgen.runtime.laws.registry import register
from vsgen.runtime.laws.sampled import sampled_loop
from vsgen.runtime.sim.gains import saturate

__all__ = ["IbvsTrue", "IbvsWrong", "IbvsLoop", "IbvsState", "CIbvsLoop", "ibvs_options"]

_LSQ_FAILED = "image Jacobian not finite (least squares failed)"


@dataclass
class IbvsState:
    """The IBVS loop's state: the joints; Θ is fixed, v_theta (of V) undefined."""
    q: NDArray[np.float64]
    theta_hat: NDArray[np.float64]
    v_theta: float = math.nan


class IbvsLoop:
    """q̇ = u(q) with u = −λ L(q, Θ)⁺ e, saturated (the same loop interface as the closed loop)."""

    def __init__(self, be: Any, scenario: Any, theta: NDArray[np.float64], gain: float,
                 u_max: float | None) -> None:
        s = scenario
        self.be, self.theta, self.gain, self.u_max = be, theta, float(gain), u_max
        self.truth, self.dh, self.p_d = (s.A_bar, s.R_c, s.p_c, s.x_p), s.dh, s.p_d

    def _f(self, q: NDArray[np.float64], full: bool = False
           ) -> tuple[NDArray[np.float64], dict[str, Any] | None]:
        be = self.be
        R_r, x_r = be.fkine(q, self.dh)
        J = be.jacob0(q, self.dh)
        p, z = be.pixels(*self.truth, R_r, x_r)
        e = p - self.p_d
        L = be.interaction(R_r, x_r, J, p, self.theta)
        if not (np.all(np.isfinite(L)) and np.all(np.isfinite(e))):
            raise LoopFailure(_LSQ_FAILED)      # LAPACK would print to stdout, then fail
        try:
            u = -self.gain * np.linalg.lstsq(L, e, rcond=None)[0]
        except np.linalg.LinAlgError:
            raise LoopFailure(_LSQ_FAILED) from None
        u, scale = saturate(u, self.u_max)
        if not full:
            return u, None
        p_hat, z_hat = be.predict(R_r, x_r, self.theta)
        return u, {"u": u, "p": p, "z": z, "e": e, "p_hat": p_hat, "z_hat": z_hat,
                   "scale": scale, "proj_active": 0}

    def evaluate(self, state: IbvsState) -> dict[str, Any]:
        with np.errstate(all="ignore"):
            info = self._f(state.q, full=True)[1]
        assert info is not None
        return info

    def _advance(self, q: NDArray[np.float64], k1: NDArray[np.float64], dt: float,
                 method: str) -> NDArray[np.float64]:
        if method != "rk4":
            return q + dt * k1
        f = self._f
        k2 = f(q + 0.5 * dt * k1)[0]
        k3 = f(q + 0.5 * dt * k2)[0]
        k4 = f(q + dt * k3)[0]
        return q + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def step(self, state: IbvsState, dt: float, method: str = "rk4"
             ) -> tuple[IbvsState, dict[str, Any]]:
        with np.errstate(all="ignore"):
            k1, info = self._f(state.q, full=True)
            assert info is not None
            return IbvsState(self._advance(state.q, k1, dt, method), state.theta_hat), info

    def run(self, state: IbvsState, dt: float, n_steps: int, method: str = "rk4"
            ) -> tuple[IbvsState, dict[str, NDArray[Any]]]:
        """``n_steps`` steps; the rows are the state at each step's start and its outputs."""
        rows: dict[str, list[Any]] = {k: [] for k in ROW_KEYS}
        q, th = state.q, state.theta_hat
        for j in range(n_steps):
            try:
                with np.errstate(all="ignore"):
                    k1, info = self._f(q, full=True)
                    assert info is not None
                    rows["q"].append(q)
                    rows["theta_hat"].append(th)
                    rows["v_theta"].append(math.nan)
                    for k in (*INFO_KEYS, "scale", "proj_active"):
                        rows[k].append(info[k])
                    q = self._advance(q, k1, dt, method)
            except LoopFailure as f:
                raise LoopFailure(f.detail, j, {k: np.array(v) for k, v in rows.items()}) from None
        return IbvsState(q, th), {k: np.array(v) for k, v in rows.items()}


def ibvs_options(gain: float, u_max: float | None, epsilon: float, n_params: int) -> LawOptions:
    """The laws' loop options that make its step IBVS's: Θ̂ frozen, the matrix L, μ = 0, no
    transpose phase, no excitation (α, ε, the history and S are then unused)."""
    return LawOptions(k=float(gain), mu=0.0, alpha=1.0, epsilon=float(epsilon),
                      u_max=kernel_u_max(u_max), matrix="L", estimator="frozen", gauge="none",
                      history_gain=0.0, history_s=-1.0, excitation_amplitude=0.0,
                      excitation_s=0.0, switch_px=0.0, k_transpose=0.0,
                      theta_scale=np.ones(n_params))


class CIbvsLoop:
    """IBVS's ideal loop in the laws' generated C (see the module docstring). A step the C
    cannot take (LᵀL numerically singular: L rank deficient to working precision, e.g. at a
    kinematic singularity of the arm) is taken by :class:`IbvsLoop` (least squares, the
    minimum-norm step) from the same state, so the motion is IbvsLoop's there too."""

    def __init__(self, be: Any, scenario: Any, theta: NDArray[np.float64], gain: float,
                 u_max: float | None) -> None:
        s = scenario
        self.theta = theta
        self.c = CLawLoop(be, (s.A_bar, s.R_c, s.p_c, s.x_p), s.dh, s.p_d,
                          ibvs_options(gain, u_max, s.controller.epsilon, be.n_params))
        self.lsq = IbvsLoop(be, s, theta, gain, u_max)

    def initial_state(self, q0: NDArray[np.float64]) -> LawState:
        p = self.theta.size
        return self.c.initial_state(q0, self.theta, np.zeros((p, p)))

    def evaluate(self, state: LawState) -> dict[str, Any]:
        try:
            return self.c.evaluate(state)
        except BackendError:
            return self.lsq.evaluate(IbvsState(state.q.copy(), self.theta))

    def step(self, state: LawState, dt: float, method: str = "rk4"
             ) -> tuple[LawState, dict[str, Any]]:
        try:
            return self.c.step(state, dt, method)
        except BackendError:
            q, info = self.lsq.step(IbvsState(state.q.copy(), self.theta), dt, method)
        new = state.copy()
        new.x[:q.q.size] = q.q
        new.x[q.q.size] = state.t + dt
        return new, info

    def run(self, state: LawState, dt: float, n_steps: int, method: str = "rk4"
            ) -> tuple[LawState, dict[str, NDArray[Any]]]:
        """``n_steps`` steps in one C call; if one of them fails there, the chunk again step by
        step (each failing step by least squares)."""
        try:
            return self.c.run(state, dt, n_steps, method)
        except BackendError:
            pass
        rows: dict[str, list[Any]] = {k: [] for k in ROW_KEYS}
        for j in range(n_steps):
            try:
                new, info = self.step(state, dt, method)
            except LoopFailure as f:
                raise LoopFailure(f.detail, j, {k: np.array(v) for k, v in rows.items()}) from None
            rows["q"].append(state.q.copy())
            rows["theta_hat"].append(state.theta_hat.copy())
            rows["v_theta"].append(math.nan)
            for k in (*INFO_KEYS, "scale", "proj_active"):
                rows[k].append(info[k])
            state = new
        return state, {k: np.array(v) for k, v in rows.items()}


class _Ibvs(Controller):
    """IBVS with a fixed Θ; subclasses choose which."""

    def _theta_used(self) -> NDArray[np.float64]:
        raise NotImplementedError

    def loop(self) -> Any:
        ctl = self.scenario.controller
        if self.scenario.sensing.active:
            return sampled_loop(self, "pseudo_inverse", k=ctl.ibvs_gain, u_max=kernel_u_max(ctl.u_max),
                                theta_used=self._theta_used())
        args = (self.be, self.scenario, self._theta_used(), ctl.ibvs_gain, ctl.u_max)
        return CIbvsLoop(*args) if getattr(self.be, "name", "") == "c" else IbvsLoop(*args)

    def initial_state(self, loop: Any) -> Any:
        q0 = np.array(self.scenario.q0, dtype=float)
        if self.scenario.sensing.active:
            return loop.initial_state(q0, self._theta_used().copy(), np.eye(self.be.n_params))
        if isinstance(loop, CIbvsLoop):
            return loop.initial_state(q0)
        return IbvsState(q0, self._theta_used())

    def stability(self) -> tuple[float, str]:
        st, be = self.start, self.be
        L = np.asarray(be.interaction(st.R_r, st.x_r, st.J, st.p0, st.theta), float)
        Lh = np.asarray(be.interaction(st.R_r, st.x_r, st.J, st.p0, self._theta_used()), float)
        ev = np.linalg.eigvals(L @ np.linalg.pinv(Lh))
        number = self.scenario.controller.ibvs_gain * float(np.max(np.abs(ev))) * self.period
        return number, "λ·max|eig(L L̂⁺)|·dt"

    def periodic_matrix(self, R_r: NDArray[np.float64], x_r: NDArray[np.float64],
                        J: NDArray[np.float64], p: NDArray[np.float64],
                        theta_hat: NDArray[np.float64]) -> tuple[NDArray[np.float64], str]:
        return self.be.interaction(R_r, x_r, J, p, theta_hat), "L_hat"

    def summary_fields(self) -> dict[str, Any]:
        return {**super().summary_fields(), "ibvs_gain": self.scenario.controller.ibvs_gain}


@register
class IbvsTrue(_Ibvs):
    """IBVS with the image Jacobian of the true calibration and depths."""

    name = "ibvs_true"
    title = "IBVS, true calibration"

    def _theta_used(self) -> NDArray[np.float64]:
        return self.start.theta


@register
class IbvsWrong(_Ibvs):
    """IBVS with the image Jacobian of the wrong initial estimate Θ̂(0)."""

    name = "ibvs_wrong"
    title = "IBVS, wrong calibration"

    def _theta_used(self) -> NDArray[np.float64]:
        return self.start.theta_hat0
