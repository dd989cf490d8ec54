"""Full-resolution figures of a run (times to 1/0.5/0.1 px, RMS at fixed times, extrema),
accumulated chunk by chunk over every checked sample, so that they do not depend on how
sparsely the trajectory is logged."""
from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["RunStats", "RMS_TIMES", "LEVELS"]

RMS_TIMES = (0.5, 1.0, 2.0, 5.0, 10.0)
LEVELS = {"t_1px": 1.0, "t_05px": 0.5, "t_01px": 0.1}


def _fin(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


class RunStats:
    """Accumulates over rows (dicts of arrays with ``t``, ``rms``, ``pred_rms``, ``u``, ...)."""

    def __init__(self, dt: float, T: float, grid_stride: int = 1) -> None:
        self.dt = dt
        # the verdicts' samples (t, q, rms every grid_stride-th sample: independent of log_every)
        self.grid_stride = max(1, int(grid_stride))
        self.grid: dict[str, list[NDArray[Any]]] = {"t": [], "q": [], "rms": []}
        self.saturated = 0      # samples with |u| limited (scale < 1)
        self.want = {f"{tau:g}": int(round(tau / dt)) for tau in RMS_TIMES if tau <= T + 1e-9}
        self.rms_at: dict[str, float | None] = {k: None for k in self.want}
        self.first: dict[str, float | None] = {k: None for k in LEVELS}
        self.samples = 0
        self.head: dict[str, Any] | None = None   # values of the first sample
        self.tail: dict[str, Any] | None = None   # values of the last sample
        self.ext = {"max_abs_u": -math.inf, "min_scale": math.inf, "min_z_hat": math.inf,
                    "min_z": math.inf, "max_z": -math.inf}

    def add(self, i0: int, rows: dict[str, NDArray[Any]], count: int) -> None:
        """Samples i0 .. i0+count-1 (rows 0 .. count-1 of ``rows``)."""
        if count <= 0:
            return
        r = {k: v[:count] for k, v in rows.items()}
        rms = r["rms"]
        for key, level in LEVELS.items():
            if self.first[key] is None:
                idx = np.flatnonzero(rms < level)
                if idx.size:
                    self.first[key] = float(r["t"][idx[0]])
        for key, j in self.want.items():
            if i0 <= j < i0 + count:
                self.rms_at[key] = _fin(float(rms[j - i0]))
        e = self.ext
        with np.errstate(invalid="ignore"):  # NaN propagates (np.max), as over the whole log
            for key, fn, col in (("max_abs_u", np.max, np.abs(r["u"])),
                                 ("min_scale", np.min, r["scale"]), ("min_z_hat", np.min, r["z_hat"]),
                                 ("min_z", np.min, r["z"]), ("max_z", np.max, r["z"])):
                e[key] = float(fn((e[key], float(fn(col)))))
        self.saturated += int(np.count_nonzero(r["scale"] < 1.0))
        sel = np.flatnonzero((i0 + np.arange(count)) % self.grid_stride == 0)
        for key in self.grid:
            self.grid[key].append(r[key][sel])
        pick = ("t", "q", "rms", "pred_rms", "V", "theta_hat", "z", "z_hat")
        if self.head is None:
            self.head = {k: r[k][0] for k in pick}
        self.tail = {k: r[k][-1] for k in pick}
        self.samples = i0 + count

    def summary(self) -> dict[str, Any]:
        """The summary.json entries these figures make (null where there is no sample)."""
        h, t, m = self.head, self.tail, self.samples
        if h is None or t is None:
            return {"t_end": 0.0, "steps": 0, "samples": 0, "rms_initial": None,
                    "rms_final": None, "rms_at": self.rms_at, **self.first,
                    "pred_rms_initial": None, "pred_rms_final": None,
                    **{k: None for k in self.ext}, "V_initial": None, "V_final": None,
                    "theta_hat_rel_change": None, "depth_rel_error_final": None}
        dth = float(np.linalg.norm(t["theta_hat"] - h["theta_hat"]) /
                    max(np.linalg.norm(h["theta_hat"]), 1e-300))
        return {
            "t_end": float(t["t"]), "steps": max(m - 1, 0), "samples": m,
            "rms_initial": _fin(float(h["rms"])), "rms_final": _fin(float(t["rms"])),
            "rms_at": self.rms_at, **self.first,
            "pred_rms_initial": _fin(float(h["pred_rms"])),
            "pred_rms_final": _fin(float(t["pred_rms"])),
            **{k: _fin(v) for k, v in self.ext.items()},
            "V_initial": _fin(float(h["V"])), "V_final": _fin(float(t["V"])),
            "theta_hat_rel_change": _fin(dth),
            "depth_rel_error_final": [_fin(float(v)) for v in (t["z_hat"] - t["z"]) / t["z"]],
        }

    def verdict_samples(self) -> dict[str, NDArray[Any]]:
        """t, q, rms on the grid plus the last sample (the input of the verdicts)."""
        if self.tail is None:
            return {"t": np.zeros(0), "q": np.zeros((0, 6)), "rms": np.zeros(0)}
        out = {k: np.concatenate(v) if v else np.zeros(0) for k, v in self.grid.items()}
        if out["t"].size == 0 or out["t"][-1] != self.tail["t"]:
            out = {k: np.concatenate([out[k].reshape(-1, *np.shape(self.tail[k])),
                                      [self.tail[k]]]) for k in out}
        return out

    @property
    def saturated_fraction(self) -> float | None:
        return self.saturated / self.samples if self.samples else None

    @property
    def rms_final(self) -> float:
        return math.nan if self.tail is None else float(self.tail["rms"])
