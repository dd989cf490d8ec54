"""The per-sample monitor checks of :class:`~vsgen.runtime.sim.monitors.HealthMonitor`,
evaluated on a chunk of logged rows at once (numpy over the rows, no Python loop per sample).

The rules are those of the monitors' module docstring, in its order. A sample's checks depend
on the samples before it (the chatter window, the stall clock, the previous V): each is written
as a scan over the chunk that starts from the monitor's state after the previous chunk. The
first row where a stopping check fires ends the chunk: the rows before it are checked in full,
that row only up to the check that fired (as a sample-by-sample loop would), and the state is
carried on for the next chunk. Events come out in the order of a sample-by-sample loop: by row,
and within a row in the order of the checks.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from vsgen.runtime.sim.monitors import HealthMonitor

__all__ = ["Rows", "check_rows"]

EPS = float(np.finfo(float).eps)
# order of a row's events (a sample-by-sample loop emits them in this order)
_SLOT = {"fov_exit": 0, "stalled": 1, "v_increase": 2, "projection": 3, "joint_limit": 4}


@dataclass
class Rows:
    """One chunk of samples, row j at time ``t[j]``: pixels ``p`` (n×2N), true depths ``z``
    (n×N), RMS error ``rms``, applied rates ``u`` (n×6) and ``uinf`` = |u|∞, ``V`` (None when V
    is not watched), ``finite`` (the state is finite), ``proj_active``; with a sensing model
    ``n_visible``, ``limit_hits`` and the joint angles ``q`` (for the joint-limit message)."""
    t: NDArray[np.float64]
    p: NDArray[np.float64]
    z: NDArray[np.float64]
    rms: NDArray[np.float64]
    u: NDArray[np.float64]
    uinf: NDArray[np.float64]
    V: NDArray[np.float64] | None
    finite: NDArray[np.bool_]
    proj_active: NDArray[Any]
    n_visible: NDArray[Any] | None = None
    limit_hits: NDArray[Any] | None = None
    q: NDArray[np.float64] | None = None


def _first(mask: NDArray[np.bool_]) -> int:
    """Index of the first True (len(mask) if none)."""
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else mask.size


def _reversals(mon: HealthMonitor, r: Rows) -> tuple[NDArray[np.bool_], NDArray[np.int64],
                                                      NDArray[np.int64]]:
    """Per row: u reversed against the previous sample's u, reversals in the window ending at
    the row, and the window's length."""
    su = mon.th.stall_u
    n = r.t.size
    rev = np.zeros(n, dtype=bool)
    moving = r.uinf > su
    if n > 1:
        dots = np.einsum("ij,ij->i", r.u[1:], r.u[:-1])
        rev[1:] = moving[1:] & moving[:-1] & (dots < 0.0)
    up = mon._u_prev
    if up is not None:
        rev[0] = bool(moving[0] and mon._u_prev_inf > su and float(r.u[0] @ up) < 0.0)
    old = np.fromiter(mon._reversals, dtype=bool, count=len(mon._reversals))
    seq = np.concatenate([old, rev]).astype(np.int64)
    csum = np.concatenate([[0], np.cumsum(seq)])
    W = int(mon._reversals.maxlen or 1)
    end = old.size + np.arange(1, n + 1)
    start = np.maximum(0, end - W)
    return rev, csum[end] - csum[start], end - start


def _stop_kinds(mon: HealthMonitor, r: Rows, n_rev: NDArray[np.int64]
                ) -> tuple[int, str | None]:
    """The first row where a stopping check of the sample fires, and which (checks in order)."""
    th = mon.th
    V_ok = np.ones(r.t.size, dtype=bool) if r.V is None else np.isfinite(r.V)
    limit = th.diverge_factor * max(mon.rms0, th.tol_px)    # type: ignore[type-var]
    ps = r.p * mon._inv_hi
    outside = (ps.min(axis=1) < 0.0) | (ps.max(axis=1) > 1.0)
    pix = outside & (np.max(np.abs(r.p), axis=1) > th.pixel_limit)
    depth = (r.z.min(axis=1) <= 0.0) & ~pix
    checks = [
        ("nonfinite", ~(r.finite & np.isfinite(r.rms) & np.isfinite(r.uinf) & V_ok)),
        ("rms", r.rms > limit),
        ("chatter", (n_rev >= th.chatter_reversals) if mon.chatter else np.zeros_like(outside)),
        ("pixel", pix), ("depth", depth),
        ("fov", outside & ~pix & ~depth & (not mon.fov_continue)),
    ]
    rows = [_first(m) for _, m in checks]
    j = min(rows)
    if j == r.t.size:
        return j, None
    return j, checks[rows.index(j)][0]


def _stop_event(mon: HealthMonitor, r: Rows, j: int, kind: str, n_rev: int, win: int) -> str:
    """Log the stop of row j (the details of the sample-by-sample monitor)."""
    th, t = mon.th, float(r.t[j])
    if kind == "nonfinite":
        return mon._stop(t, "diverged", "non-finite state or output")
    if kind == "rms":
        return mon._stop(t, "diverged", f"RMS error {float(r.rms[j]):.4g} px grew above "
                         f"{th.diverge_factor:g} x its initial {mon.rms0:.4g} px")
    if kind == "chatter":
        return mon._stop(t, "diverged", f"numerical instability: the joint rates u reversed "
                         f"direction in {n_rev} of the last {win} steps (chatter: the gain is "
                         "too high for this step; see gain_above_stability_limit)")
    p = r.p[j]
    if kind == "pixel":
        return mon._stop(t, "diverged", f"a pixel coordinate reached {float(np.max(np.abs(p))):.3g} "
                         f"(limit {th.pixel_limit:g})")
    if kind == "depth":
        return mon._depth_lost(t, r.z[j])
    out = (p * mon._inv_hi < 0.0) | (p * mon._inv_hi > 1.0)
    i = int(np.argmax(out)) // 2
    return mon._stop(t, "fov_exit", f"point {i + 1} left the {mon.W:g}x{mon.H:g} image at "
                     f"(u, v) = ({p[2 * i]:.1f}, {p[2 * i + 1]:.1f})", point=i + 1)


def _carry_chatter(mon: HealthMonitor, r: Rows, rev: NDArray[np.bool_], k: int) -> None:
    """The chatter state after rows 0 .. k-1."""
    if k == 0:
        return
    win = mon._reversals
    win.extend(bool(x) for x in rev[max(0, k - (win.maxlen or k)):k])
    mon._n_reversals = int(sum(win))
    mon._u_prev, mon._u_prev_inf = r.u[k - 1], float(r.uinf[k - 1])


Event = tuple[int, int, str, Any]   # (row, slot, kind, (detail, point, extra) maker)


def _fov_continue(mon: HealthMonitor, r: Rows, m: int, ev: list[Event]) -> None:
    """on_fov_exit = "continue": an event for each point that has just left the image."""
    if not mon.fov_continue or m == 0:
        return
    ps = r.p[:m] * mon._inv_hi
    out = (ps < 0.0) | (ps > 1.0)
    now = out[:, 0::2] | out[:, 1::2]
    before = np.vstack([mon._outside[None], now[:-1]])
    for j, i in zip(*np.nonzero(now & ~before), strict=True):
        p = r.p[j]
        ev.append((int(j), _SLOT["fov_exit"], "fov_exit", (
            f"point {i + 1} left the {mon.W:g}x{mon.H:g} image at (u, v) = "
            f"({p[2 * i]:.1f}, {p[2 * i + 1]:.1f}); it drops out of the control until it "
            "returns", int(i) + 1, {})))
    mon._outside[:] = now[-1]


def _stall(mon: HealthMonitor, r: Rows, m: int, ev: list[Event]) -> None:
    """|u|∞ below stall_u for more than stall_time with the error above tol_px (once)."""
    if m == 0:
        return
    th = mon.th
    t = r.t[:m]
    still = (r.uinf[:m] < th.stall_u) & (r.rms[:m] > th.tol_px)
    idx = np.arange(m)
    run0 = np.maximum.accumulate(np.where(still, -1, idx)) + 1   # first row of each still run
    carried = (run0 == 0) & (mon._still_since is not None)
    since = np.where(carried, mon._still_since if mon._still_since is not None else 0.0,
                     t[np.minimum(run0, m - 1)])
    armed = still & (carried | (run0 < idx))
    fire = armed & (t - since > th.stall_time)
    j = _first(fire)
    if j < m and not mon.stalled:
        mon.stalled, mon.stall_time = True, float(t[j])
        ev.append((j, _SLOT["stalled"], "stalled", (
            f"|u|inf = {float(r.uinf[j]):.3g} rad/s < {th.stall_u:g} for more than "
            f"{th.stall_time:g} s with RMS error {float(r.rms[j]):.4g} px > {th.tol_px:g} px "
            "(false equilibrium)", None, {})))
    mon._still_since = float(since[-1]) if still[-1] else None


def _lyapunov(mon: HealthMonitor, r: Rows, m: int, ev: list[Event]) -> None:
    """Counted one-step increases of V (tolerance in the monitors' docstring)."""
    if not mon.watch_v or r.V is None or m == 0:
        return
    th, V = mon.th, r.V[:m]
    s = 0 if mon._V_prev is not None else 1          # row 0 has no previous V after a reset
    if s < m:
        prev = np.concatenate([[mon._V_prev if s == 0 else V[0]], V[s:m - 1]])
        d = V[s:] - prev
        dprev = np.concatenate([[mon._dV_prev], d[:-1]])
        tol = th.v_step_rel * np.abs(dprev) + th.v_ulps * EPS * np.abs(prev)
        mon.v_max_increase = max(mon.v_max_increase, float(d.max()))
        counted = np.flatnonzero(d > tol)
        if counted.size:
            with np.errstate(divide="ignore", invalid="ignore"):
                rel = np.where(prev[counted] != 0, d[counted] / np.abs(prev[counted]), math.inf)
            mon.v_increases += int(counted.size)
            mon.v_max_rel_increase = max(mon.v_max_rel_increase, float(rel.max()))
            if mon.v_first_increase is None:
                mon.v_first_increase = float(r.t[s + counted[0]])
            ev += [(s + int(c), _SLOT["v_increase"], "v_increase",
                    (f"V rose by {float(x):.3g} (relative) in one step", None, {}))
                   for c, x in zip(counted, rel, strict=True)]
        mon._dV_prev = float(d[-1])
    mon._V_prev = float(V[-1])


def _projection(mon: HealthMonitor, r: Rows, m: int, ev: list[Event]) -> None:
    """Steps with the depth projection active (counted; an event where it starts)."""
    if m == 0:
        return
    pa = np.asarray(r.proj_active[:m])
    on = pa > 0
    mon.projection_steps += int(on.sum())
    starts = on & ~np.concatenate([[mon._proj_prev], on[:-1]])
    for j in np.flatnonzero(starts):
        ev.append((int(j), _SLOT["projection"], "projection", (
            f"depth projection active on {int(pa[j])} constraint(s)", None,
            {"constraints": int(pa[j])})))
    mon._proj_prev = bool(on[-1])


def _joint_limits(mon: HealthMonitor, r: Rows, m: int, ev: list[Event]) -> None:
    """Joints newly stopped at a position limit (sensing model)."""
    if r.limit_hits is None or m == 0:
        return
    hits = np.asarray(r.limit_hits[:m])
    for j in np.flatnonzero(hits):
        mon.joint_limit_hits += int(hits[j])
        q = r.q[j] if r.q is not None else np.zeros(0)
        ev.append((int(j), _SLOT["joint_limit"], "joint_limit",
                   (mon.joint_limit_detail(int(hits[j]), q), None, {})))


def _emit(mon: HealthMonitor, r: Rows, ev: list[Event]) -> None:
    """Log the events in the order of a sample-by-sample loop (by row, then by check)."""
    for j, _slot, kind, (detail, point, extra) in sorted(ev, key=lambda e: (e[0], e[1])):
        mon.event(float(r.t[j]), kind, detail, point, **extra)


def check_rows(mon: HealthMonitor, r: Rows) -> tuple[int, str | None]:
    """Check rows 0, 1, ... of ``r`` in order: (rows checked, the stopping status or None)."""
    n = r.t.size
    if n == 0:
        return 0, None
    if mon.rms0 is None:
        mon.rms0 = float(r.rms[0])
    rev, n_rev, win = _reversals(mon, r)
    j, kind = _stop_kinds(mon, r, n_rev)
    lost = n if r.n_visible is None else _first(np.asarray(r.n_visible) < mon.th.min_features)
    if kind is not None and j <= lost:        # the sample check of row j stops the run
        full, chattered = j, j + (kind not in ("nonfinite", "rms"))
    else:                                     # every check of rows 0 .. lost (or all) ran
        full = chattered = min(lost + 1, n)
    _carry_chatter(mon, r, rev, chattered)
    ev: list[Event] = []
    for check in (_fov_continue, _stall, _lyapunov, _projection, _joint_limits):
        check(mon, r, full, ev)
    _emit(mon, r, ev)
    if kind is not None and j <= lost:
        return j + 1, _stop_event(mon, r, j, kind, int(n_rev[j]), int(win[j]))
    if lost < n:
        assert r.n_visible is not None
        return lost + 1, mon.features_lost(float(r.t[lost]), int(r.n_visible[lost]))
    return n, None
