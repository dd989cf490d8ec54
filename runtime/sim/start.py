"""What a run starts from: the backend for the scenario, and the plant at t = 0 (Θ, Θ̂(0) after
the sign-branch guard)."""
from __future__ import annotations

from typing import Any

import numpy as np

from vsgen.runtime.backends import BACKENDS
from vsgen.runtime.laws.base import Start
from vsgen.runtime.scenario import Scenario, ScenarioError
from vsgen.runtime.sim.monitors import HealthMonitor

__all__ = ["BACKENDS", "load_backend_for", "plant_start"]


def load_backend_for(s: Scenario, backend: Any) -> Any:
    """The backend ``backend`` (a name, loaded for the scenario's size; or a loaded backend,
    checked against the scenario's configuration and number of points)."""
    if isinstance(backend, str):
        if backend not in BACKENDS:
            raise ScenarioError("backend", f"must be one of {', '.join(map(repr, BACKENDS))}, "
                                           f"got {backend!r}")
        from vsgen.runtime.backends import load_backend  # lazy: compiled on demand
        be = load_backend(s.configuration, backend=backend, n_points=s.n_points,
                          n_joints=len(s.q0))
    else:
        be = backend
    if getattr(be, "configuration", s.configuration) != s.configuration:
        raise ScenarioError("configuration", f"backend is for {be.configuration!r}, the "
                                             f"scenario is {s.configuration!r}")
    if int(be.n_points) != s.n_points:
        raise ScenarioError("points.x_p", f"the generated code is for {be.n_points} points, "
                                          f"the scenario has {s.n_points}")
    return be


def plant_start(s: Scenario, be: Any, mon: HealthMonitor) -> tuple[Start, bool]:
    """The plant at t = 0, Θ and Θ̂(0) after the sign-branch guard; True if Θ̂(0) was flipped."""
    theta = np.asarray(be.theta(s.A_bar, s.R_c, s.p_c, s.x_p), dtype=float)
    th0 = np.asarray(be.theta(s.A_bar_hat, s.R_c_hat, s.p_c_hat, s.x_p_hat), dtype=float)
    R_r, x_r = be.fkine(s.q0, s.dh)
    J = be.jacob0(s.q0, s.dh)
    p0, z0 = be.pixels(s.A_bar, s.R_c, s.p_c, s.x_p, R_r, x_r)
    for name, field, value in (("Θ", "camera", theta), ("Θ̂(0)", "estimate", th0)):
        if not np.all(np.isfinite(value)):
            raise ScenarioError(field, f"the parameter vector {name} is not finite (an entry "
                                       "overflows): the values are out of any usable range")
    _, zh0 = be.predict(R_r, x_r, th0)
    flipped = False
    if s.controller.sign_guard and np.all(zh0 < 0):
        th0 = -th0
        _, zh0 = be.predict(R_r, x_r, th0)
        flipped = True
        mon.sign_flip(0.0, "all predicted depths negative at t = 0: Θ̂(0) → −Θ̂(0) "
                           "(sign-branch guard)")
    elif np.all(zh0 < 0):
        mon.event(0.0, "wrong_sign_branch", "all predicted depths are negative at t = 0 and "
                  "sign_guard is off: expect divergence")
    start = Start(R_r=R_r, x_r=x_r, J=np.asarray(J, float), p0=np.asarray(p0, float),
                  z0=np.asarray(z0, float), theta=theta, theta_hat0=th0,
                  z_hat0=np.asarray(zh0, float))
    return start, flipped
