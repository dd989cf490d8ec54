"""The interface every control law implements, and what the driver hands it.

A law is set up once from the scenario and the loaded backend (:class:`Start`: the plant at
t = 0, Θ and Θ̂(0)); it then builds its *loop*, the object the driver integrates:

* ``controller.initial_state(loop)``: the state at t = 0 (with ``q``, ``theta_hat`` and ``s``
  attributes, ``s`` the parameter part of V or NaN);
* ``loop.run(state, dt, n, method)``: ``n`` fixed steps; the final state and, per step, the
  state at its start and its outputs (:data:`ROW_KEYS`, one row a step);
* ``loop.step(state, dt, method)``: one step, ``(state, info)``; ``loop.evaluate(state)``: the
  outputs at ``state`` without a step.

A loop that cannot continue raises :class:`LoopFailure` (the rows computed until then kept).
Everything a law reports (gains, stability numbers, its summary fields) comes from its class,
so the driver never asks which law it runs. A sensing model (a camera rate, latency, noise)
wraps the loop, not the driver: the driver only sees rows.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from vsgen.runtime.scenario import Scenario

__all__ = ["Controller", "Start", "LoopFailure", "ROW_KEYS", "INFO_KEYS", "kernel_u_max"]

INFO_KEYS = ("u", "p", "z", "p_hat", "z_hat")
ROW_KEYS = ("q", "theta_hat", "v_theta", *INFO_KEYS, "scale", "proj_active")


def kernel_u_max(u_max: float | None) -> float:
    """The closed loops' convention for the |u|∞ limit: a positive number, or 0 for none."""
    return 0.0 if u_max is None else float(u_max)


class LoopFailure(Exception):
    """The loop cannot go on at step ``at`` (relative to the call); ``logs`` holds the rows
    computed before (including row ``at`` when its outputs were already known)."""

    def __init__(self, detail: str, at: int = 0, logs: dict[str, NDArray[Any]] | None = None):
        super().__init__(detail)
        self.detail, self.at, self.logs = detail, at, logs


@dataclass(frozen=True)
class Start:
    """The plant at t = 0 on the backend: pose, Jacobian, true pixels and depths, Θ and Θ̂(0)
    (after the sign-branch guard) with its predicted depths."""
    R_r: NDArray[np.float64]
    x_r: NDArray[np.float64]
    J: NDArray[np.float64]
    p0: NDArray[np.float64]
    z0: NDArray[np.float64]
    theta: NDArray[np.float64]
    theta_hat0: NDArray[np.float64]
    z_hat0: NDArray[np.float64]


class Controller(ABC):
    """One control law. Subclasses set ``name`` (the registry key, ``controller.law``), a one-line
    ``title``, and implement :meth:`loop`, :meth:`initial_state`, :meth:`stability` and :meth:`periodic_matrix`."""

    name: ClassVar[str]
    title: ClassVar[str]
    watch_v: ClassVar[bool] = False          # V = ½eᵀZe + ½Θ̃ᵀΓ⁻¹Θ̃ is a Lyapunov function
    guards_sign_in_run: ClassVar[bool] = False  # flip Θ̂ → −Θ̂ when every ẑ < 0 during the run

    def __init__(self, scenario: Scenario, backend: Any, start: Start, dt: float) -> None:
        self.scenario, self.be, self.start, self.dt = scenario, backend, start, dt
        rate = scenario.sensing.rate_hz
        # the controller's sample period: a frame with a camera rate, else the integrator step
        self.period = dt if rate is None else max(dt, round(1.0 / (rate * dt)) * dt)
        self.alpha: float | None = None
        self.gamma0_diag: NDArray[np.float64] | None = None
        self.gamma0_scale: float | None = None

    @abstractmethod
    def loop(self) -> Any:
        """A fresh loop object (see the module docstring)."""

    @abstractmethod
    def initial_state(self, loop: Any) -> Any:
        """The loop's state at t = 0."""

    @abstractmethod
    def stability(self) -> tuple[float, str]:
        """The step's stability number at t = 0 and what it is (compared with the method's limit)."""

    @abstractmethod
    def periodic_matrix(self, R_r: NDArray[np.float64], x_r: NDArray[np.float64],
                        J: NDArray[np.float64], p: NDArray[np.float64],
                        theta_hat: NDArray[np.float64]) -> tuple[NDArray[np.float64], str]:
        """The matrix whose smallest singular value the monitors watch, and its name."""

    def pre_run_args(self) -> dict[str, Any]:
        """Extra arguments of ``HealthMonitor.pre_run`` (α, predicted depths against ε)."""
        return {"alpha": self.alpha, "z_hat0": None, "epsilon": None}

    def goal_stability(self) -> float | None:
        """The stability number at the goal pose, where the law has one."""
        return None

    def flip_sign(self, state: Any) -> Any:
        """The state with Θ̂ → −Θ̂ (laws with ``guards_sign_in_run`` only)."""
        raise NotImplementedError(f"{self.name} does not flip Θ̂")

    def state_problem(self, state: Any) -> str | None:
        """Why ``state`` cannot be continued (e.g. a non-finite Γ), or None."""
        return None

    def summary_fields(self) -> dict[str, Any]:
        """The law's own entries of summary.json (the same keys for every law; null if unused)."""
        ctl = self.scenario.controller
        return {"k": ctl.k, "alpha": None, "alpha_rule": None, "epsilon": ctl.epsilon,
                "u_max": ctl.u_max, "ibvs_gain": None, "gamma0": None, "gamma0_scale": None,
                "gamma0_target": None, "stability_number_goal": self.goal_stability(),
                "law_options": None, "excitation": None}   # the laws of dls.py fill these
