"""The estimated-interaction law and its estimators (docs/laws.md): a damped least-squares
(Gauss–Newton) step on the estimated model,

    u = −k (MᵀM + μI)⁻¹ Mᵀ e,   M = Π̂ = Π(Θ̂) (eq. 57) or L(Θ̂) J_r (the image Jacobian),

with Θ̂ frozen, moved by the paper's update law (44), (48)–(49), by its prediction-error term
alone, or by that term plus recorded data (the history estimator); optionally |Θ̂| fixed (the
scale gauge), an excitation phase at the start, and the transpose law far from the goal.
Each registered name is one set of defaults; every option can be changed in ``[controller]``
(see :mod:`.options`). The ideal loop runs in the generated C on the C backend; with a sensing
model (a camera rate, latency, noise) the camera-rate loop of
:mod:`vsgen.runtime.backends.law_sampled` runs on the backend's functions.
"""
from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from vsgen.runtime.backends.law_loop import LawOptions, LawState, law_loop
from vsgen.runtime.laws.adaptive import AdaptiveLaw
from vsgen.runtime.laws.base import Start, kernel_u_max
from vsgen.runtime.laws.options import ALL_RECORDED, LAW_FIELDS, check_excitation
from vsgen.runtime.laws.registry import register
from vsgen.runtime.laws.sampled import sampled_loop
from vsgen.runtime.scenario import Scenario

__all__ = ["DampedLeastSquares", "GaugeFixed", "HistoryLaw", "ExcitedHistory", "HybridLaw"]


class DampedLeastSquares(AdaptiveLaw):
    """u = −k(MᵀM + μI)⁻¹Mᵀe on the estimated model; no Lyapunov function is claimed."""

    name: ClassVar[str] = "dls"
    title: ClassVar[str] = "damped least squares on Π̂, paper's update law"
    watch_v = False
    guards_sign_in_run = True
    defaults: ClassVar[dict[str, Any]] = {
        "dls_gain": 2.0, "mu": 1.0, "matrix": "Pi", "estimator": "paper", "gauge": "none",
        "history_gain": 0.0, "history_s": 1.0, "excitation_amplitude": 0.0,
        "excitation_s": 0.0, "switch_px": 0.0}

    def __init__(self, scenario: Scenario, backend: Any, start: Start, dt: float) -> None:
        check_excitation({**self.defaults, **scenario.controller.options}, scenario.integrator.T)
        super().__init__(scenario, backend, start, dt)

    def options(self) -> dict[str, Any]:
        """The law's fields: its defaults, replaced by those the scenario gives."""
        return {**self.defaults, **self.scenario.controller.options}

    def law_options(self) -> LawOptions:
        o, ctl = self.options(), self.scenario.controller
        assert self.alpha is not None
        hs = o["history_s"]
        return LawOptions(
            k=float(o["dls_gain"]), mu=float(o["mu"]), alpha=self.alpha, epsilon=ctl.epsilon,
            u_max=kernel_u_max(ctl.u_max), matrix=o["matrix"], estimator=o["estimator"],
            gauge=o["gauge"], history_gain=float(o["history_gain"]),
            history_s=-1.0 if hs == ALL_RECORDED else float(hs),
            excitation_amplitude=float(o["excitation_amplitude"]),
            excitation_s=float(o["excitation_s"]) if o["excitation_amplitude"] > 0 else 0.0,
            switch_px=float(o["switch_px"]), k_transpose=ctl.k, theta_scale=self.theta_scale())

    def theta_scale(self) -> NDArray[np.float64]:
        """S of the recorded-data estimate: the magnitudes of Θ̂(0) (a priori knowledge of the
        entries' sizes), floored at 1e-9 of the largest so that S is invertible."""
        mag = np.abs(self.start.theta_hat0)
        return np.maximum(mag, 1e-9 * float(np.max(mag)))

    def loop(self) -> Any:
        s = self.scenario
        if s.sensing.active:
            return sampled_loop(self, "dls", opts=self.law_options())
        return law_loop(self.be, (s.A_bar, s.R_c, s.p_c, s.x_p), s.dh, s.p_d, self.law_options())

    def initial_state(self, loop: Any) -> Any:
        assert self.gamma0_diag is not None
        return loop.initial_state(np.array(self.scenario.q0, dtype=float),
                                  self.start.theta_hat0.copy(), np.diag(self.gamma0_diag))

    def _matrix(self, R_r: NDArray[np.float64], x_r: NDArray[np.float64], J: NDArray[np.float64],
                p: NDArray[np.float64], theta_hat: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.options()["matrix"] == "L":
            return np.asarray(self.be.interaction(R_r, x_r, J, p, theta_hat), float)
        return np.asarray(self.be.Pi(R_r, x_r, J, p, self.scenario.p_d, theta_hat), float)

    def stability(self) -> tuple[float, str]:
        """k·max|eig(L M⁺_μ)|·h at t = 0, with L the true image Jacobian (ė = L u), h the
        integrator step (or the frame period with a camera rate)."""
        st, o = self.start, self.options()
        L = np.asarray(self.be.interaction(st.R_r, st.x_r, st.J, st.p0, st.theta), float)
        M = self._matrix(st.R_r, st.x_r, st.J, st.p0, st.theta_hat0)
        step = np.linalg.solve(M.T @ M + o["mu"] * np.eye(M.shape[1]), M.T)
        number = float(o["dls_gain"]) * float(np.max(np.abs(np.linalg.eigvals(L @ step)))) \
            * self.period
        what = "k·max|eig(L (MᵀM+μI)⁻¹Mᵀ)|·"
        return number, what + ("dt" if self.period == self.dt else "h (frame)")

    def goal_stability(self) -> float | None:
        return None

    def periodic_matrix(self, R_r: NDArray[np.float64], x_r: NDArray[np.float64],
                        J: NDArray[np.float64], p: NDArray[np.float64],
                        theta_hat: NDArray[np.float64]) -> tuple[NDArray[np.float64], str]:
        return self._matrix(R_r, x_r, J, p, theta_hat), "L_hat" if self.options()["matrix"] == "L" else "Pi_hat"

    def pre_run_args(self) -> dict[str, Any]:
        if self.options()["estimator"] == "frozen":
            return {"alpha": self.alpha, "z_hat0": None, "epsilon": None}
        return super().pre_run_args()

    def flip_sign(self, state: Any) -> Any:
        assert isinstance(state, LawState)
        return state.with_theta(-state.theta_hat)

    def state_problem(self, state: Any) -> str | None:
        return None if np.isfinite(float(state.x.sum())) else "non-finite state"

    def summary_fields(self) -> dict[str, Any]:
        o = self.options()
        law = {name: o[name] for name in LAW_FIELDS if not name.startswith("excitation")}
        excited = o["excitation_amplitude"] > 0
        return {**super().summary_fields(), "law_options": law,
                "excitation": {"amplitude_rad": o["excitation_amplitude"],
                               "duration_s": o["excitation_s"]} if excited else None}


@register
class Dls(DampedLeastSquares):
    """Item 1: the DLS step on Π̂ with the paper's update law."""
    name = "dls"


@register
class DlsFrozen(DampedLeastSquares):
    """The DLS step with Θ̂ frozen at Θ̂(0) (what adaptation adds is its difference to dls)."""
    name = "dls_frozen"
    title = "damped least squares on Π̂, Θ̂ frozen"
    defaults = {**DampedLeastSquares.defaults, "estimator": "frozen"}


@register
class GaugeFixed(DampedLeastSquares):
    """The DLS step with the prediction-error estimator and |Θ̂| fixed (the scale gauge)."""
    name = "dls_gauge"
    title = "damped least squares, scale-fixed prediction-error estimator"
    defaults = {**DampedLeastSquares.defaults, "estimator": "prediction", "gauge": "norm"}


@register
class HistoryLaw(DampedLeastSquares):
    """The DLS step with the history estimator (recorded regressor data), gauge fixed."""
    name = "dls_history"
    title = "damped least squares, history (recorded-data) estimator"
    defaults = {**DampedLeastSquares.defaults, "estimator": "history", "gauge": "norm"}


@register
class ExcitedHistory(HistoryLaw):
    """The history estimator after a short excitation phase."""
    name = "dls_excite"
    title = "damped least squares, history estimator after an excitation phase"
    defaults = {**HistoryLaw.defaults, "excitation_amplitude": 0.02, "excitation_s": 1.0}


@register
class HybridLaw(DampedLeastSquares):
    """The transpose law −kΠ̂ᵀe while the RMS error exceeds switch_px, the DLS step below."""
    name = "hybrid"
    title = "transpose law far from the goal, damped least squares near it"
    defaults = {**DampedLeastSquares.defaults, "switch_px": 20.0}
