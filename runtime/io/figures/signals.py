"""Figures of the logged signals: image plane, pixel errors (RMS and per coordinate), depths,
joint rates and the Lyapunov function split into its two terms.

Each ``*_figure(d, info)`` takes the unpacked trajectory of :func:`vsgen.runtime.io.plots.unpack`
and returns a Figure, or None when its data is missing.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon, Rectangle

from vsgen.runtime.io.figures.base import colours, events, log_y, new_figure, thresholds, time_axes, titled
from vsgen.runtime.sim.metrics import rms_per_point

__all__ = ["image_figure", "image_plane", "errors_figure", "feature_errors_figure", "depths_figure",
           "joint_rates_figure", "lyapunov_figure", "lyapunov_terms"]


def _uv(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return a[..., 0::2], a[..., 1::2]


def _axis_limits(lo: float, hi: float, data: np.ndarray) -> tuple[float, float]:
    span = hi - lo
    fin = data[np.isfinite(data)]
    a, b = (min(lo, fin.min()), max(hi, fin.max())) if fin.size else (lo, hi)
    a, b = max(a, lo - 0.5 * span), min(b, hi + 0.5 * span)
    m = 0.03 * (b - a)
    return a - m, b + m


def _image_keys(d: Mapping[str, Any]) -> list[Line2D]:
    keys = [Line2D([], [], color="0.45", ls="--", lw=1.0, label="start quadrilateral"),
            Line2D([], [], color="k", ls="-", lw=1.0, label="goal quadrilateral $p^*$"),
            Line2D([], [], color="0.3", marker="o", ls="", mfc="0.6", mec="k", label="start"),
            Line2D([], [], color="0.3", marker="x", ls="", mew=2, label="goal $p^*$")]
    if d["p_hat"] is not None:
        keys += [Line2D([], [], color="0.3", marker="s", ls="", mfc="none", label=r"$\hat p$ start"),
                 Line2D([], [], color="0.3", ls="--", lw=0.7, label=r"$\hat p$ path")]
    return keys


def image_figure() -> Figure:
    """An empty figure for the image plane, with room for its legend on the right."""
    return new_figure(9.4, 6.0, right=0.76)


def image_plane(d: Mapping[str, Any], info: Mapping[str, Any], ax: Axes) -> Axes:
    """Draw the image plane (v pointing down, equal aspect) into ``ax``."""
    W, H = float(info["width"]), float(info["height"])
    N, idx, cols = d["n_points"], d["idx"], colours(d["n_points"])
    ax.add_patch(Rectangle((0, 0), W, H, fill=False, edgecolor="0.3", lw=1.2, zorder=0))
    closed = dict(closed=True, fill=False, lw=1.0, zorder=1)
    if d["p_d"] is not None:
        ud, vd = _uv(d["p_d"])
        ax.add_patch(Polygon(np.c_[ud, vd], edgecolor="k", ls="-", **closed))
        ax.scatter(ud, vd, marker="x", s=60, c=cols, linewidths=2, zorder=4)
    if d["p"] is not None:
        u, v = _uv(d["p"][idx])
        ax.add_patch(Polygon(np.c_[u[0], v[0]], edgecolor="0.45", ls="--", **closed))
        for i in range(N):
            ax.plot(u[:, i], v[:, i], color=cols[i], lw=1.4, label=f"point {i + 1}", zorder=2)
        ax.scatter(u[0], v[0], marker="o", s=45, c=cols, edgecolors="k", zorder=4)
        ax.scatter(u[-1], v[-1], marker=".", s=30, c=cols, zorder=4)
    if d["p_hat"] is not None:
        uh, vh = _uv(d["p_hat"][idx])
        for i in range(N):
            ax.plot(uh[:, i], vh[:, i], color=cols[i], lw=0.7, ls="--", alpha=0.8, zorder=2)
        ax.scatter(uh[0], vh[0], marker="s", s=55, facecolors="none", edgecolors=cols,
                   linewidths=1.3, zorder=4)
    handles, _ = ax.get_legend_handles_labels()
    ax.legend(handles=handles + _image_keys(d), loc="upper left", bbox_to_anchor=(1.02, 1.0),
              fontsize=8, frameon=False)
    data = [x for x in (d["p"], d["p_hat"]) if x is not None]
    us = np.concatenate([_uv(x)[0].ravel() for x in data]) if data else np.empty(0)
    vs = np.concatenate([_uv(x)[1].ravel() for x in data]) if data else np.empty(0)
    ax.set_xlim(*_axis_limits(0.0, W, us))
    lo, hi = _axis_limits(0.0, H, vs)
    ax.set_ylim(hi, lo)
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.set_title(titled(info, "image plane"))
    return ax


def errors_figure(d: Mapping[str, Any], info: Mapping[str, Any]) -> Figure | None:
    """RMS pixel error per point of e and of the prediction p − p̂, log scale."""
    if d["e"] is None and (d["p"] is None or d["p_hat"] is None):
        return None
    fig = new_figure()
    ax = time_axes(fig.add_subplot(), titled(info, "pixel errors"), "RMS error per point [px]")
    idx, ts, series = d["idx"], d["t"][d["idx"]], []
    if d["e"] is not None:
        series.append(rms_per_point(d["e"][idx]))
        ax.plot(ts, series[-1], color="C0", lw=1.5, label=r"$e$: RMS $\|p_i - p^*_i\|$")
    if d["p"] is not None and d["p_hat"] is not None:
        series.append(rms_per_point(d["p"][idx] - d["p_hat"][idx]))
        ax.plot(ts, series[-1], color="C3", lw=1.2, label=r"prediction: RMS $\|p_i - \hat p_i\|$")
    thresholds(ax)
    events(ax, info.get("events"))
    log_y(ax, *series)
    ax.legend(fontsize=8, loc="best")
    return fig


def feature_errors_figure(d: Mapping[str, Any], info: Mapping[str, Any]) -> Figure | None:
    """Every image coordinate's error e_u,i and e_v,i against time (two panels)."""
    if d["e"] is None:
        return None
    idx, N, cols = d["idx"], d["n_points"], colours(d["n_points"])
    ts = d["t"][idx]
    eu, ev = _uv(d["e"][idx])
    fig = new_figure(7.6, 5.6)
    axes = fig.subplots(2, 1, sharex=True)
    for ax, comp, name in ((axes[0], eu, "u"), (axes[1], ev, "v")):
        for i in range(N):
            ax.plot(ts, comp[:, i], color=cols[i], lw=1.3, label=f"point {i + 1}")
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.set_ylabel(rf"$e_{{{name},i}} = {name}_i - {name}^*_i$ [px]")
        ax.grid(True, alpha=0.3)
        events(ax, info.get("events"))
    axes[0].set_title(titled(info, "feature errors per image coordinate"))
    axes[1].set_xlabel("t [s]")
    axes[0].legend(fontsize=8, ncol=min(N, 4), loc="best")
    return fig


def depths_figure(d: Mapping[str, Any], info: Mapping[str, Any]) -> Figure | None:
    """True depths z_i (solid) and predicted ẑ_i (dashed)."""
    if d["z"] is None and d["z_hat"] is None:
        return None
    fig = new_figure()
    ax = time_axes(fig.add_subplot(), titled(info, "feature depths"), "depth [m]")
    idx, ts, cols = d["idx"], d["t"][d["idx"]], colours(d["n_points"])
    for i in range(d["n_points"]):
        if d["z"] is not None:
            ax.plot(ts, d["z"][idx, i], color=cols[i], lw=1.4, label=f"$z_{i + 1}$")
        if d["z_hat"] is not None:
            ax.plot(ts, d["z_hat"][idx, i], color=cols[i], lw=1.2, ls="--",
                    label=rf"$\hat z_{i + 1}$")
    events(ax, info.get("events"))
    ax.legend(fontsize=8, ncol=2, loc="best")
    return fig


def joint_rates_figure(d: Mapping[str, Any], info: Mapping[str, Any]) -> Figure | None:
    """The applied joint rates q̇ = u."""
    if d["u"] is None:
        return None
    fig = new_figure()
    ax = time_axes(fig.add_subplot(), titled(info, "joint rates (applied u)"), "joint rate [rad/s]")
    idx, ts = d["idx"], d["t"][d["idx"]]
    for j in range(d["u"].shape[1]):
        ax.plot(ts, d["u"][idx, j], lw=1.2, label=rf"$\dot q_{j + 1}$")
    ax.axhline(0.0, color="0.5", lw=0.6)
    events(ax, info.get("events"))
    ax.legend(fontsize=8, ncol=3, loc="best")
    return fig


def lyapunov_terms(d: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray] | None:
    """(½eᵀZe, ½Θ̃ᵀΓ⁻¹Θ̃) per sample, the second as V − ½eᵀZe (None without V, e, z)."""
    if d["V"] is None or d["e"] is None or d["z"] is None:
        return None
    e2 = d["e"] ** 2
    pixel = 0.5 * np.sum(d["z"] * (e2[:, 0::2] + e2[:, 1::2]), axis=1)
    return pixel, d["V"] - pixel


def lyapunov_figure(d: Mapping[str, Any], info: Mapping[str, Any]) -> Figure | None:
    """V's two terms apart: ½eᵀZe (log scale) above, ½Θ̃ᵀΓ⁻¹Θ̃ and V below (their own
    scale: the estimate term is often orders of magnitude larger). None without V (IBVS)."""
    if d["V"] is None or not np.isfinite(d["V"]).any():
        return None
    idx, ts = d["idx"], d["t"][d["idx"]]
    V = d["V"][idx]
    terms = lyapunov_terms(d)
    fig = new_figure(7.6, 5.6)
    top, bottom = fig.subplots(2, 1, sharex=True)
    top.set_title(titled(info, r"Lyapunov function $V = \frac{1}{2}e^TZe + "
                               r"\frac{1}{2}\tilde\Theta^T\Gamma^{-1}\tilde\Theta$"))
    if terms is not None:
        pix, par = terms[0][idx], terms[1][idx]
        top.plot(ts, pix, color="C0", lw=1.4, label=r"$\frac{1}{2}e^TZe$ (pixel term)")
        log_y(top, pix)
        bottom.plot(ts, par, color="C2", lw=1.4,
                    label=r"$\frac{1}{2}\tilde\Theta^T\Gamma^{-1}\tilde\Theta$ (estimate term)")
    bottom.plot(ts, V, color="C4", lw=1.2, ls="--", label="$V$ (logged)")
    top.set_ylabel(r"[px$^2$ m]")
    bottom.set_ylabel(r"[px$^2$ m]")
    bottom.set_xlabel("t [s]")
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
        events(ax, info.get("events"))
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="best")
    return fig
