"""The laws' camera-rate loop in the generated C entry point ``<prefix>_law_sensing_run`` (one C
call per chunk of steps), with the same interface, state and rows as the Python reference
:class:`~vsgen.runtime.backends.law_sampled.PythonLawSampledLoop` (its module docstring states
the discretisation; the C mirrors it operation by operation)."""
from __future__ import annotations

import ctypes as ct
import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vsgen.runtime.laws.base import LoopFailure  # type: ignore[import-not-found, unused-ignore]  # (mypy does not follow the import hook)

from .base import BackendError
from .c_backend import layout_hash
from .c_sampled import measured_rows
from .law_loop import CLawLoop, LawOptions, LawState
from .law_sampled import GAMMA_UPDATE_FAILED, LawSampledState
from .sampled import initial_aux
from .sampling import SamplingPlan, SensingLayout, plan_arrays

__all__ = ["CLawSampledLoop"]

# the C's return codes whose failure the Python reference reports in its own words
PYTHON_WORDS = {7: "damped normal equations not positive definite", 10: GAMMA_UPDATE_FAILED}


def _ptr(a: NDArray[Any] | None) -> int | None:
    return None if a is None else int(a.ctypes.data)


class CLawSampledLoop:
    """The camera-rate loop of the laws of :mod:`vsgen.runtime.laws.dls` on the C backend."""

    def __init__(self, be: Any, scenario: Any, plan: SamplingPlan, opts: LawOptions) -> None:
        s = scenario
        self.ideal = CLawLoop(be, (s.A_bar, s.R_c, s.p_c, s.x_p), s.dh, s.p_d, opts)
        spec = be.spec.get("law_sensing")
        lib, pre = be.lib, be.prefix
        fn = getattr(lib, f"{pre}_law_sensing_layout_hash")
        fn.restype = ct.c_char_p
        if spec is None or fn().decode() != layout_hash({"work": spec["work"]}):
            raise BackendError(f"{be.library_path}: the laws' camera loop was built for another "
                               f"layout than the manifest describes; run `vsgen derive`")
        self.plan, self.opts, self.n = plan, opts, s.n_points
        self.n_params, self.p_d = be.n_params, np.asarray(s.p_d, float)
        self.work = np.zeros(spec["work_size"])
        self.iwork = np.zeros(spec["iwork_size"], dtype=np.int64)
        self.layout = SensingLayout(be.spec)
        self.arrays = plan_arrays(plan, self.layout)
        VP = ct.c_void_p
        self._run = getattr(lib, f"{pre}_law_sensing_run")
        self._run.restype = ct.c_int
        self._run.argtypes = [VP, VP, VP, ct.c_int, VP, VP, VP, VP, VP, VP, VP, VP, VP,
                              ct.c_int, ct.c_double, VP, VP, VP, VP, VP]

    def initial_state(self, q0: ArrayLike, theta_hat0: ArrayLike, Gamma0: ArrayLike
                      ) -> LawSampledState:
        base = LawState.initial(q0, theta_hat0, Gamma0)
        q_hist = np.tile(base.q, (self.plan.latency_steps + 1, 1))
        return LawSampledState(base.x, self.plan.n_joints, base.n_params, initial_aux(self.plan, self.layout),
                               q_hist)

    def _detail(self, status: int) -> str:
        if status in PYTHON_WORDS:
            return PYTHON_WORDS[status]
        what = self.ideal.errors.get(str(status), f"unknown return code {status}")
        return f"laws law_sensing_run failed (code {status}): {what}"

    def run(self, state: LawSampledState, dt: float, n_steps: int, method: str = "rk4"
            ) -> tuple[LawSampledState, dict[str, NDArray[Any]]]:
        """``n_steps`` steps in one C call; rows as the Python reference's."""
        k, a, NR = int(n_steps), self.arrays, 2 * self.n
        x = np.array(state.x, dtype=float)
        aux, q_hist = state.aux.copy(), np.ascontiguousarray(state.q_hist, dtype=float).copy()
        n_small = self.ideal.n_small
        # NaN until written: rows after a failed step are never read (and say so if they were)
        small, info = np.full((k, n_small), math.nan), np.full((k, self.ideal.n_info), math.nan)
        meas = np.full((k, NR + 2), math.nan)
        lo, hi, qd = (_ptr(v) for v in a["limits"])
        status = self._run(
            self.ideal.params.ctypes.data, a["sensing"].ctypes.data, a["frames"].ctypes.data,
            int(a["frames"].size), a["hold"].ctypes.data, a["pix"].ctypes.data,
            a["jnt"].ctypes.data, lo, hi, qd, x.ctypes.data, aux.ctypes.data,
            q_hist.ctypes.data, k, float(dt), small.ctypes.data, info.ctypes.data,
            meas.ctypes.data, self.work.ctypes.data, self.iwork.ctypes.data)
        if status != 0:      # AUX_K counts the steps done: the failed step's rows are not kept
            kk = self.layout.aux["k"]
            at = int(aux[kk] - state.aux[kk])      # (the rows after it were never written)
            raise LoopFailure(self._detail(status), at, self._logs(small[:at], info[:at], meas[:at]))
        return (LawSampledState(x, self.plan.n_joints, self.n_params, aux, q_hist),
                self._logs(small, info, meas))

    def _logs(self, small: NDArray[Any], info: NDArray[Any], meas: NDArray[Any]
              ) -> dict[str, NDArray[Any]]:
        """The rows (SAMPLED_ROW_KEYS) of the C's log blocks."""
        nj, p, k = self.plan.n_joints, self.n_params, len(small)
        logs: dict[str, NDArray[Any]] = {"q": small[:, :nj], "theta_hat": small[:, nj + 1:nj + 1 + p],
                                         "v_theta": np.full(k, math.nan)}
        logs.update(measured_rows(self.ideal.lay, info, meas))
        return logs

    def step(self, state: LawSampledState, dt: float, method: str = "rk4"
             ) -> tuple[LawSampledState, dict[str, Any]]:
        end, logs = self.run(state, dt, 1, method)
        info: dict[str, Any] = {key: v[0] for key, v in logs.items()}
        info["scale"], info["proj_active"] = float(info["scale"]), int(info["proj_active"])
        info["n_visible"], info["limit_hits"] = int(info["n_visible"]), int(info["limit_hits"])
        info["e"] = info["p"] - self.p_d
        return end, info

    def evaluate(self, state: LawSampledState) -> dict[str, Any]:
        return self.step(state, 1e-300)[1]
