"""The camera-rate loop in the generated C entry point ``<prefix>_sensing_run`` (one C call per
chunk of steps), with the same interface, state and rows as the Python reference
:class:`~vsgen.runtime.backends.sampled.PythonSampledLoop`."""
from __future__ import annotations

import ctypes as ct
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .base import BackendError, ClosedLoopState
from .c_backend import STATE_ORDER, CClosedLoop
from .sampled import SampledState, initial_aux
from .sampling import SamplingPlan, SensingLayout, plan_arrays

__all__ = ["CSampledLoop", "measured_rows"]

ERR_GAMMA_UPDATE = 7   # <prefix>_ERR_GAMMA_UPDATE of the sensing header


def measured_rows(lay: Any, info: NDArray[Any], meas: NDArray[Any]) -> dict[str, NDArray[Any]]:
    """The rows both C camera-rate loops log alike: the info block's outputs (``lay``: its
    layout) and the MEAS_ rows (p_meas, visible features, new limit hits)."""
    NR = meas.shape[1] - 2
    logs = {name: lay.view("info", info, name) for name in ("u", "p", "z", "p_hat", "z_hat")}
    logs["scale"] = lay.view("info", info, "scale")[:, 0]
    logs["proj_active"] = lay.view("info", info, "projections")[:, 0].astype(np.int64)
    logs["p_meas"] = meas[:, :NR]
    logs["n_visible"] = meas[:, NR].astype(np.int64)
    logs["limit_hits"] = meas[:, NR + 1].astype(np.int64)
    return logs


class CSampledLoop:
    """The adaptive law's camera-rate loop on the C backend."""

    def __init__(self, be: Any, scenario: Any, plan: SamplingPlan, *, k: float, alpha: float,
                 epsilon: float, u_max: float, adapt: bool = True,
                 theta: NDArray[np.float64] | None = None) -> None:
        s = scenario
        self.kernel = CClosedLoop(be, s.A_bar, s.R_c, s.p_c, s.x_p, s.dh, s.p_d, k, alpha,
                                  epsilon, u_max, adapt, theta)
        self.plan, self.n_params, self.n, self.theta = plan, be.n_params, s.n_points, self.kernel.theta
        lib, pre = be.lib, be.prefix
        self._run = getattr(lib, f"{pre}_sensing_run")
        VP = ct.c_void_p
        self._run.restype = ct.c_int
        self._run.argtypes = [VP, VP, VP, ct.c_int, VP, VP, VP, VP, VP, VP, VP, VP, ct.c_int,
                              ct.c_double, VP, VP, VP, VP, VP]
        for fn in ("sensing_work_size", "sensing_iwork_size"):
            getattr(lib, f"{pre}_{fn}").restype = ct.c_int
        self.work = np.zeros(getattr(lib, f"{pre}_sensing_work_size")())
        self.iwork = np.zeros(getattr(lib, f"{pre}_sensing_iwork_size")(), dtype=np.int64)
        self.layout = SensingLayout(be.spec)
        self.arrays = plan_arrays(plan, self.layout)

    def initial_state(self, q0: Any, theta_hat0: Any, Gamma0: Any) -> SampledState:
        base = ClosedLoopState.initial(q0, theta_hat0, Gamma0, self.theta)
        return SampledState(base.x, base.n_params, initial_aux(self.plan, self.layout))

    def _ptr(self, a: NDArray[Any] | None) -> int | None:
        return None if a is None else a.ctypes.data

    def run(self, state: SampledState, dt: float, n_steps: int, method: str = "rk4"
            ) -> tuple[SampledState, dict[str, NDArray[Any]]]:
        """``n_steps`` steps in one C call; rows as the Python reference's."""
        kern, lay, k = self.kernel, self.kernel.layout, int(n_steps)
        x = np.array(kern._kernel_x(state), dtype=float)
        aux = state.aux.copy()
        NR = 2 * self.n
        small = np.empty((k, lay.size("small")))
        info = np.empty((k, kern.n_info))
        meas = np.empty((k, NR + 2))
        a = self.arrays
        lo, hi, qd = (self._ptr(v) for v in a["limits"])
        status = self._run(kern._pp, a["sensing"].ctypes.data, a["frames"].ctypes.data,
                           int(a["frames"].size), a["hold"].ctypes.data, a["pix"].ctypes.data,
                           a["jnt"].ctypes.data, lo, hi, qd, x.ctypes.data, aux.ctypes.data, k,
                           float(dt), small.ctypes.data, info.ctypes.data, meas.ctypes.data,
                           self.work.ctypes.data, self.iwork.ctypes.data)
        if status == ERR_GAMMA_UPDATE:
            raise BackendError("kernel sensing_run failed (code 7): the frame's Γ update met a "
                               "matrix that is not positive definite")
        kern._check("sensing_run", status)
        logs = {name: lay.view("small", small, name) for name in ("q", "theta_hat")}
        logs["v_theta"] = lay.view("small", small, "s")[:, 0]
        logs.update(measured_rows(lay, info, meas))
        end = kern._state(x)
        return SampledState(end.x, end.n_params, aux), logs

    def step(self, state: SampledState, dt: float, method: str = "rk4"
             ) -> tuple[SampledState, dict[str, Any]]:
        end, logs = self.run(state, dt, 1, method)
        info = {key: v[0] for key, v in logs.items()}
        info["scale"], info["proj_active"] = float(info["scale"]), int(info["proj_active"])
        info["e"] = info["p"] - self.kernel._p_d
        return end, info

    def evaluate(self, state: SampledState) -> dict[str, Any]:
        return self.step(state, 1e-300)[1]


assert STATE_ORDER[0] == "q"   # the state's canonical order starts with q (as SampledState)
