"""The paper's adaptive law: u = −kΠ̂ᵀe (27), Θ̂̇ = Proj{αΓW̄ᵀp̃ + ΓW3ᵀe} (44), Γ by (48)/(49),
all inside the backend's ``closed_loop`` (the C route runs it in the generated kernel).

Gains: α is the given number or ``"auto"`` = 1 + max_i z_i(0)²/ε (eq. (45)-(47) with ρ_i the true
depth at t = 0); Γ(0) is γI or the group rule of :func:`~vsgen.runtime.sim.gains.group_gamma0`.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsgen.runtime.laws.base import Controller, Start, kernel_u_max
from vsgen.runtime.laws.registry import register
from vsgen.runtime.laws.sampled import sampled_loop
from vsgen.runtime.scenario import Scenario
from vsgen.runtime.sim.gains import auto_alpha, group_gamma0, lam_max_sym

__all__ = ["AdaptiveLaw", "with_theta"]


def with_theta(state: Any, theta_hat: NDArray[np.float64],
               theta: NDArray[np.float64] | None = None) -> Any:
    """A copy of ``state`` with Θ̂ replaced; v_theta = Θ̃ᵀΓ⁻¹Θ̃ recomputed for the new Θ̂ (the only
    place outside the integrator that needs a solve with Γ)."""
    new = state.copy()
    new.x[new.n_joints:new.n_joints + new.n_params] = theta_hat
    if theta is not None:
        tt = np.asarray(theta, float) - new.theta_hat
        new.x[-1] = float(tt @ np.linalg.solve(new.Gamma, tt))
    return new


@register
class AdaptiveLaw(Controller):
    """u = −kΠ̂ᵀe with Θ̂ and Γ adapted by (44)-(49); V is a Lyapunov function."""

    name = "adaptive"
    title = "adaptive law (27), (44)"
    watch_v = True
    guards_sign_in_run = True
    adapt = True

    def __init__(self, scenario: Scenario, backend: Any, start: Start, dt: float) -> None:
        super().__init__(scenario, backend, start, dt)
        ctl, be, st = scenario.controller, backend, start
        self.alpha = auto_alpha(st.z0, ctl.epsilon) if ctl.alpha == "auto" else float(ctl.alpha)
        if ctl.gamma0 == "group":
            p_hat0, _ = be.predict(st.R_r, st.x_r, st.theta_hat0)
            _, Wbar = be.regressors(st.R_r, st.x_r, st.J, np.zeros(st.J.shape[1]), st.p0,
                                    scenario.p_d, p_hat0)
            self.gamma0_diag, self.gamma0_scale, _ = group_gamma0(
                st.theta_hat0, list(be.layout.groups), np.asarray(Wbar, float), st.z_hat0,
                self.alpha, self.period, ctl.gamma0_target, ctl.epsilon)
        else:
            self.gamma0_diag = np.full(st.theta_hat0.size, float(ctl.gamma0))
            self.gamma0_scale = float(ctl.gamma0)

    def loop(self) -> Any:
        s, ctl = self.scenario, self.scenario.controller
        if s.sensing.active:
            return sampled_loop(self, "transpose", k=ctl.k, alpha=self.alpha,
                                epsilon=ctl.epsilon, u_max=kernel_u_max(ctl.u_max),
                                adapt=self.adapt, theta=self.start.theta)
        loop = self.be.closed_loop(s.A_bar, s.R_c, s.p_c, s.x_p, s.dh, s.p_d, ctl.k, self.alpha,
                                   ctl.epsilon, kernel_u_max(ctl.u_max), adapt=self.adapt,
                                   theta=self.start.theta)
        return loop

    def initial_state(self, loop: Any) -> Any:
        assert self.gamma0_diag is not None
        return loop.initial_state(np.array(self.scenario.q0, dtype=float),
                                  self.start.theta_hat0.copy(), np.diag(self.gamma0_diag))

    def stability(self) -> tuple[float, str]:
        s, st = self.scenario, self.start
        Pi = np.asarray(self.be.Pi(st.R_r, st.x_r, st.J, st.p0, s.p_d, st.theta_hat0), float)
        number = s.controller.k * lam_max_sym(Pi, np.repeat(st.z0, 2)) * self.period
        return number, "k·λmax(Z⁻¹Π̂Π̂ᵀ)·dt" if self.period == self.dt else "k·λmax(Z⁻¹Π̂Π̂ᵀ)·h (frame)"

    def goal_stability(self) -> float | None:
        """k·λmax(Z⁻¹Π̂Π̂ᵀ)·dt at the goal pose (e = 0) with Θ̂(0), if q_d is known."""
        s, be = self.scenario, self.be
        if s.q_d is None:
            return None
        R_r, x_r = be.fkine(s.q_d, s.dh)
        J = be.jacob0(s.q_d, s.dh)
        p, z = be.pixels(s.A_bar, s.R_c, s.p_c, s.x_p, R_r, x_r)
        Pi = np.asarray(be.Pi(R_r, x_r, J, p, s.p_d, self.start.theta_hat0), float)
        return s.controller.k * lam_max_sym(Pi, np.repeat(np.asarray(z, float), 2)) * self.dt

    def periodic_matrix(self, R_r: NDArray[np.float64], x_r: NDArray[np.float64],
                        J: NDArray[np.float64], p: NDArray[np.float64],
                        theta_hat: NDArray[np.float64]) -> tuple[NDArray[np.float64], str]:
        return self.be.Pi(R_r, x_r, J, p, self.scenario.p_d, theta_hat), "Pi_hat"

    def pre_run_args(self) -> dict[str, Any]:
        return {"alpha": self.alpha, "z_hat0": self.start.z_hat0,
                "epsilon": self.scenario.controller.epsilon}

    def flip_sign(self, state: Any) -> Any:
        return with_theta(state, -state.theta_hat, self.start.theta)

    def state_problem(self, state: Any) -> str | None:
        return None if np.isfinite(float(state.Gamma.sum())) else "non-finite Γ"

    def summary_fields(self) -> dict[str, Any]:
        ctl = self.scenario.controller
        return {**super().summary_fields(), "alpha": self.alpha,
                "alpha_rule": "auto: 1 + max z(0)^2/epsilon" if ctl.alpha == "auto" else "given",
                "gamma0": ctl.gamma0, "gamma0_scale": self.gamma0_scale,
                "gamma0_target": ctl.gamma0_target if ctl.gamma0 == "group" else None}
