"""The logged trajectory: preallocated arrays, optionally decimated (every K-th sample and the
last one), and the size estimate used to refuse a run that would not fit."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["TRAJECTORY_KEYS", "TrajectoryLog", "LogSize", "log_size"]

TRAJECTORY_KEYS = ("t", "q", "u", "p", "p_meas", "e", "p_hat", "z", "z_hat", "theta_hat", "V", "scale",
                   "proj_active", "rms", "pred_rms")


def _widths(n_points: int, n_params: int, n_joints: int) -> dict[str, int]:
    """Values per sample of every logged array (all 8-byte numbers)."""
    N = n_points
    return {"t": 1, "q": n_joints, "u": n_joints, "p": 2 * N, "p_meas": 2 * N, "e": 2 * N, "p_hat": 2 * N,
            "z": N, "z_hat": N,
            "theta_hat": n_params, "V": 1, "scale": 1, "proj_active": 1, "rms": 1,
            "pred_rms": 1}


@dataclass(frozen=True)
class LogSize:
    """Rows kept and bytes: ``memory`` while running (the arrays and the derived columns),
    ``disk`` an upper bound of trajectory.npz (uncompressed)."""
    rows: int
    bytes_per_row: int
    memory: int
    disk: int


def log_size(n_steps: int, every: int, n_points: int, n_params: int, n_joints: int = 6) -> LogSize:
    """The size of the log of ``n_steps`` steps keeping every ``every``-th sample (and the last)."""
    rows = n_steps // every + 2
    per_row = 8 * sum(_widths(n_points, n_params, n_joints).values())
    # the arrays, plus the per-chunk work arrays and the npz writer's buffers (a small share)
    return LogSize(rows, per_row, memory=int(rows * per_row * 1.25) + (1 << 20),
                   disk=rows * per_row)


class TrajectoryLog:
    """Rows kept: the samples whose index is a multiple of ``every``, plus the last one."""

    def __init__(self, n_steps: int, every: int, n_points: int, n_params: int,
                 n_joints: int) -> None:
        self.every = every
        rows = n_steps // every + 2
        w = _widths(n_points, n_params, n_joints)
        self.arrays: dict[str, NDArray[Any]] = {
            k: np.zeros((rows, w[k]) if k in ("q", "u", "p", "p_meas", "e", "p_hat", "z", "z_hat",
                                               "theta_hat") else rows,
                        dtype=np.int64 if k == "proj_active" else float)
            for k in TRAJECTORY_KEYS}
        self.n = 0               # rows filled
        self.last_index = -1     # sample index of the last row filled

    def store(self, i0: int, rows: dict[str, NDArray[Any]], count: int) -> None:
        """Keep the samples i0 .. i0+count-1 of ``rows`` that fall on the grid."""
        if count <= 0:
            return
        K = self.every
        first = (-i0) % K
        sel = np.arange(first, count, K)
        self._put(rows, sel, i0)
        self._pending = (i0, rows, count)

    def _put(self, rows: dict[str, NDArray[Any]], sel: NDArray[Any], i0: int) -> None:
        if sel.size == 0:
            return
        a, n, m = self.arrays, self.n, sel.size
        for k in TRAJECTORY_KEYS:
            a[k][n:n + m] = rows[k][sel]
        self.n += m
        self.last_index = i0 + int(sel[-1])

    def finish(self) -> dict[str, NDArray[Any]]:
        """Add the last checked sample if it is off the grid; the filled rows (views)."""
        pending = getattr(self, "_pending", None)
        if pending is not None:
            i0, rows, count = pending
            if i0 + count - 1 != self.last_index:
                self._put(rows, np.array([count - 1]), i0)
        return {k: v[:self.n] for k, v in self.arrays.items()}
