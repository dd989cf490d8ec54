"""One run of a comparison: one law on one draw of one case, reduced to the compared figures.

:func:`run_pair_member` is the task a Dask worker executes (a pure function of its task dict,
like the sweep's :func:`~vsgen.studies.sweep_run.run_one`); it never raises for a failing run:
the record then has status ``error`` and the message, and the run counts as a failure.

Figures of a record (null when the run never produced them):

* ``status``, ``t_1px``, ``t_01px`` (first time below 1 / 0.1 px RMS; null: never), ``rms_T``
  (RMS pixel error at the end), ``rms_5s`` (at 5 s), ``pose_error_m``/``pose_error_deg`` (camera
  pose at the end against the goal), ``max_abs_u`` (largest applied joint rate),
* ``scale_residual``: min_c ‖Θ̂(T) − cΘ‖/‖Θ‖ with the minimising ``scale_c`` (and
  ``scale_residual_0`` at t = 0): how far the estimate is from the true ray,
* ``depth_error``: max_i |ẑ_i − z_i|/z_i at the end.
"""
from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from vsgen.runtime import scenario as sc
from vsgen.runtime.sim.simulation import Simulation
from vsgen.studies.report_theory import best_scale_residual
from vsgen.studies.sweep_run import _backend, _num, _tune_malloc

__all__ = ["run_pair_member", "FIGURES", "LOG_EVERY"]

FIGURES = ("t_1px", "t_01px", "rms_T", "rms_5s", "pose_error_m", "pose_error_deg", "max_abs_u",
           "scale_residual", "scale_c", "scale_residual_0", "depth_error")
LOG_EVERY = 100     # only the last sample of the log is used; the summary sees every sample


def _figures(sim: Simulation, res: Any) -> dict[str, Any]:
    summ = res.summary
    th_end = np.asarray(res.trajectory["theta_hat"][-1], float)
    r, c = best_scale_residual(np.vstack([sim.theta_hat0, th_end]), sim.theta)
    depth = [abs(v) for v in (summ.get("depth_rel_error_final") or []) if v is not None]
    return {"status": str(summ["status"]), "t_1px": _num(summ.get("t_1px")),
            "t_01px": _num(summ.get("t_01px")), "rms_T": _num(summ.get("rms_final")),
            "rms_5s": _num((summ.get("rms_at") or {}).get("5")),
            "pose_error_m": _num(summ.get("pose_error_m")),
            "pose_error_deg": _num(summ.get("pose_error_deg")),
            "max_abs_u": _num(summ.get("max_abs_u")), "scale_residual": _num(r[1]),
            "scale_c": _num(c[1]), "scale_residual_0": _num(r[0]),
            "depth_error": _num(max(depth)) if depth else None, "T": _num(summ.get("T")),
            "n_events": len(summ.get("events") or []), "error": ""}


def run_pair_member(task: Mapping[str, Any]) -> dict[str, Any]:
    """Run law ``task['law']`` on draw ``task['draw']`` of case ``task['case']``; the record."""
    out: dict[str, Any] = {k: task[k] for k in ("index", "case", "law", "draw", "seed")}
    out["values"] = dict(task["values"])
    _tune_malloc()
    t0 = time.perf_counter()
    try:
        s = sc.with_overrides(task["scenario"], task["values"])
        be = _backend(s.configuration, str(task.get("backend", "c")))
        sim = Simulation(s, backend=be, controller=str(task["law"]), log_every=LOG_EVERY)
        out.update(_figures(sim, sim.run(progress=False, interruptible=False)))
    except Exception as e:  # a failing run is a result and counts as a failure
        out.update({k: None for k in FIGURES}, status="error", T=None, n_events=0,
                   error=f"{type(e).__name__}: {e}".replace("\n", " ")[:2000])
    out["wall_s"] = time.perf_counter() - t0
    return out
