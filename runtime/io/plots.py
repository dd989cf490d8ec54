"""Corke-style figures of a visual-servo run (image plane, pixel errors, depths, joint rates, V).

Rendering uses the Agg backend, so no screen is needed. Curves are decimated to at most
``MAX_POINTS`` samples; each PNG is written atomically and its figure closed.
"""
from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Polygon, Rectangle  # noqa: E402

import numpy as np  # noqa: E402

from vsgen.runtime.sim.metrics import rms_per_point  # noqa: E402
from vsgen.runtime.io.output import atomic_target  # noqa: E402

__all__ = ["write_figures", "compare_figure", "image_plane_axes", "rms_pixel_error",
           "decimate_indices", "MAX_POINTS", "DPI"]

MAX_POINTS = 4000
DPI = 110
_THRESHOLDS = ((1.0, "1 px"), (0.5, "0.5 px"))


rms_pixel_error = rms_per_point     # per row of e (T, 2N): sqrt(Σ_i |e_i|² / N)


def decimate_indices(n: int, max_points: int = MAX_POINTS) -> np.ndarray:
    """At most ``max_points`` evenly spread indices into ``range(n)``, first and last included."""
    if n <= max_points:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_points).round().astype(int))


def _colours(n: int) -> list[Any]:
    cmap = plt.get_cmap("tab10" if n <= 10 else "tab20")
    return [cmap(i % cmap.N) for i in range(n)]


def _arr(traj: Mapping[str, Any], key: str, cols: int | None, T: int) -> np.ndarray | None:
    if key not in traj or traj[key] is None:
        return None
    a = np.asarray(traj[key], dtype=float)
    want = (T,) if cols is None else (T, cols)
    if a.shape != want:
        raise ValueError(f"traj[{key!r}] has shape {a.shape}, expected {want}")
    return a


def _unpack(traj: Mapping[str, Any], info: Mapping[str, Any]) -> dict[str, Any]:
    if "t" not in traj:
        raise ValueError("traj has no 't'")
    t = np.asarray(traj["t"], dtype=float).reshape(-1)
    T = t.size
    if T == 0:
        raise ValueError("traj['t'] is empty")
    n2 = None
    for k in ("p", "e", "p_hat"):
        if traj.get(k) is not None:
            n2 = np.asarray(traj[k]).shape[-1]
            break
    if n2 is None and info.get("p_d") is not None:
        n2 = np.asarray(info["p_d"]).size
    if n2 is None or n2 % 2:
        raise ValueError("cannot tell the number of points: need p, e, p_hat or info['p_d'] "
                         "with 2N columns")
    N = n2 // 2
    d: dict[str, Any] = {"t": t, "N": N, "idx": decimate_indices(T), "traj": traj}
    for k in ("p", "e", "p_hat"):
        d[k] = _arr(traj, k, n2, T)
    for k in ("z", "z_hat"):
        d[k] = _arr(traj, k, N, T)
    u = traj.get("u")
    d["u"] = None if u is None else _arr(traj, "u", np.asarray(u).shape[-1] if np.ndim(u) == 2 else 6, T)
    d["V"] = _arr(traj, "V", None, T)
    p_d = info.get("p_d")
    d["p_d"] = None if p_d is None else np.asarray(p_d, dtype=float).reshape(-1)
    if d["p_d"] is not None and d["p_d"].size != n2:
        raise ValueError(f"info['p_d'] has {d['p_d'].size} entries, expected {n2}")
    if d["e"] is None and d["p"] is not None and d["p_d"] is not None:
        d["e"] = d["p"] - d["p_d"]
    return d


def _uv(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return a[..., 0::2], a[..., 1::2]


def _axis_limits(lo: float, hi: float, data: np.ndarray) -> tuple[float, float]:
    span = hi - lo
    fin = data[np.isfinite(data)]
    a, b = (min(lo, fin.min()), max(hi, fin.max())) if fin.size else (lo, hi)
    a, b = max(a, lo - 0.5 * span), min(b, hi + 0.5 * span)
    m = 0.03 * (b - a)
    return a - m, b + m


def image_plane_axes(traj: Mapping[str, Any], info: Mapping[str, Any],
                     ax: Axes | None = None) -> Axes:
    """Draw the image-plane view (v pointing down, equal aspect) into ``ax`` and return it."""
    d = _unpack(traj, info)
    if ax is None:
        ax = plt.figure(figsize=(7.6, 6.0), layout="constrained").add_subplot()
    W, H = float(info["width"]), float(info["height"])
    N, idx, cols = d["N"], d["idx"], _colours(d["N"])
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
    keys = [Line2D([], [], color="0.3", marker="o", ls="", mfc="0.6", mec="k", label="start"),
            Line2D([], [], color="0.3", marker="x", ls="", mew=2, label="goal $p^*$")]
    if d["p_hat"] is not None:
        keys += [Line2D([], [], color="0.3", marker="s", ls="", mfc="none", label=r"$\hat p$ start"),
                 Line2D([], [], color="0.3", ls="--", lw=0.7, label=r"$\hat p$ path")]
    handles, _ = ax.get_legend_handles_labels()
    ax.legend(handles=handles + keys, loc="upper left", bbox_to_anchor=(1.02, 1.0),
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
    ax.set_title(_titled(info, "image plane"))
    return ax


def _events(ax: Axes, events: Sequence[Mapping[str, Any]] | None) -> None:
    if not events:
        return
    by_kind: dict[str, list[float]] = {}
    for ev in events:
        by_kind.setdefault(str(ev.get("kind", "event")), []).append(float(ev["time"]))
    cmap = plt.get_cmap("Dark2")
    for k, (kind, times) in enumerate(sorted(by_kind.items())):
        ax.vlines(times, 0, 1, transform=ax.get_xaxis_transform(), colors=[cmap(k % 8)],
                  linestyles=":", lw=1.0, label=kind, zorder=1)


def _log_y(ax: Axes, *series: np.ndarray) -> None:
    vals = np.concatenate([s[np.isfinite(s) & (s > 0)] for s in series]) if series else []
    if len(vals):
        ax.set_yscale("log")


def _thresholds(ax: Axes) -> None:
    for y, lab in _THRESHOLDS:
        ax.axhline(y, color="0.4", lw=0.9, ls="--" if y == 1.0 else "-.", label=lab, zorder=1)


def _time_fig(title: str, ylabel: str) -> tuple[Figure, Axes]:
    fig = plt.figure(figsize=(7.6, 4.4), layout="constrained")
    ax = fig.add_subplot()
    ax.set_title(title)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="major", alpha=0.3)
    return fig, ax


def _save(fig: Figure, path: Path) -> Path:
    try:
        with atomic_target(path) as fh:
            fig.savefig(fh, format="png", dpi=DPI, bbox_inches="tight", pad_inches=0.08)
    finally:
        plt.close(fig)
    return path


def _titled(info: Mapping[str, Any], what: str) -> str:
    t = str(info.get("title", "")).strip()
    return f"{t} — {what}" if t else what


def write_figures(traj: Mapping[str, np.ndarray], info: Mapping[str, Any],
                  out_dir: os.PathLike[str] | str) -> list[Path]:
    """Write the run's PNGs into ``out_dir`` (figures whose data is missing are skipped)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    d = _unpack(traj, info)
    written: list[Path] = []
    before = set(plt.get_fignums())
    try:
        _draw_all(d, info, out, written)
    finally:
        for num in set(plt.get_fignums()) - before:
            plt.close(num)
    return written


def _draw_all(d: dict[str, Any], info: Mapping[str, Any], out: Path, written: list[Path]) -> None:
    t, idx, N, cols = d["t"], d["idx"], d["N"], _colours(d["N"])
    ts, events = t[idx], info.get("events")

    if d["p"] is not None and "width" in info and "height" in info:
        ax = image_plane_axes(d["traj"], info)
        written.append(_save(ax.figure, out / "image_plane.png"))

    if d["e"] is not None or (d["p"] is not None and d["p_hat"] is not None):
        fig, ax = _time_fig(_titled(info, "pixel errors"), "RMS error [px]")
        series = []
        if d["e"] is not None:
            series.append(rms_pixel_error(d["e"][idx]))
            ax.plot(ts, series[-1], color="C0", lw=1.5, label=r"$e$: RMS $\|p_i - p^*_i\|$")
        if d["p"] is not None and d["p_hat"] is not None:
            series.append(rms_pixel_error(d["p"][idx] - d["p_hat"][idx]))
            ax.plot(ts, series[-1], color="C3", lw=1.2,
                    label=r"prediction: RMS $\|p_i - \hat p_i\|$")
        _thresholds(ax)
        _events(ax, events)
        _log_y(ax, *series)
        ax.legend(fontsize=8, loc="best")
        written.append(_save(fig, out / "errors.png"))

    if d["z"] is not None or d["z_hat"] is not None:
        fig, ax = _time_fig(_titled(info, "feature depths"), "depth [m]")
        for i in range(N):
            if d["z"] is not None:
                ax.plot(ts, d["z"][idx, i], color=cols[i], lw=1.4, label=f"$z_{i + 1}$")
            if d["z_hat"] is not None:
                ax.plot(ts, d["z_hat"][idx, i], color=cols[i], lw=1.2, ls="--",
                        label=rf"$\hat z_{i + 1}$")
        _events(ax, events)
        ax.legend(fontsize=8, ncol=2, loc="best")
        written.append(_save(fig, out / "depths.png"))

    if d["u"] is not None:
        fig, ax = _time_fig(_titled(info, "joint rates"), "joint rate [rad/s]")
        for j in range(d["u"].shape[1]):
            ax.plot(ts, d["u"][idx, j], lw=1.2, label=rf"$\dot q_{j + 1}$")
        ax.axhline(0.0, color="0.5", lw=0.6)
        _events(ax, events)
        ax.legend(fontsize=8, ncol=3, loc="best")
        written.append(_save(fig, out / "joint_rates.png"))

    if d["V"] is not None:
        fig, ax = _time_fig(_titled(info, "Lyapunov function"), "V")
        ax.plot(ts, d["V"][idx], color="C4", lw=1.5, label="V")
        _events(ax, events)
        _log_y(ax, d["V"][idx])
        if events:
            ax.legend(fontsize=8, loc="best")
        written.append(_save(fig, out / "lyapunov.png"))


def compare_figure(runs: Mapping[str, Mapping[str, np.ndarray]],
                   out_path: os.PathLike[str] | str, title: str) -> Path:
    """RMS pixel error against t (log y) of several runs on one axis; keys are legend labels."""
    if not runs:
        raise ValueError("compare_figure needs at least one run")
    fig, ax = _time_fig(title, "RMS pixel error [px]")
    series = []
    try:
        for label, tr in runs.items():
            if "t" not in tr or "e" not in tr:
                raise ValueError(f"run {label!r} needs 't' and 'e'")
            t = np.asarray(tr["t"], dtype=float).reshape(-1)
            e = np.asarray(tr["e"], dtype=float)
            if e.ndim != 2 or e.shape[0] != t.size or e.shape[1] % 2:
                raise ValueError(f"run {label!r}: e has shape {e.shape}, expected ({t.size}, 2N)")
            idx = decimate_indices(t.size)
            series.append(rms_pixel_error(e[idx]))
            ax.plot(t[idx], series[-1], lw=1.4, label=str(label))
        _thresholds(ax)
        _log_y(ax, *series)
        ax.legend(fontsize=8, loc="best")
    except BaseException:
        plt.close(fig)
        raise
    return _save(fig, Path(out_path))
