"""Corke-style figures of a visual-servo run; :func:`write_figures` is the entry point.

Figures (file names): ``image_plane.png`` (pixel paths with the start and goal
quadrilaterals), ``errors.png`` (RMS error), ``feature_errors.png`` (every image coordinate's
error), ``depths.png``, ``joint_rates.png``, ``lyapunov.png`` (V, ½eᵀZe and ½Θ̃ᵀΓ⁻¹Θ̃ apart;
skipped when V is NaN, as for IBVS), and, when the scenario is known, ``camera_velocity.png``,
``camera_path_3d.png`` and ``conditioning.png``.

Nothing here selects a matplotlib backend: figures are made without pyplot and rendered by
Agg when saved, so importing this module in a notebook changes nothing. Curves are decimated
to at most ``MAX_POINTS`` samples; each PNG is written atomically.
"""
from __future__ import annotations

import json
import os
from collections.abc import Callable, Collection, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from vsgen.runtime.io.figure_jobs import run_info
from vsgen.runtime.io.figures import geometry, signals
from vsgen.runtime.io.figures.base import (
    DPI,
    MAX_POINTS,
    decimate_indices,
    log_y,
    new_figure,
    save,
    thresholds,
    time_axes,
)
from vsgen.runtime.sim.metrics import rms_per_point

__all__ = ["write_figures", "build_figures", "result_figures", "run_info", "compare_figure",
           "image_plane_axes", "rms_pixel_error", "decimate_indices", "unpack", "MAX_POINTS",
           "DPI", "FIGURES"]

rms_pixel_error = rms_per_point     # per row of e (T, 2N): sqrt(Σ_i |e_i|² / N)

_SIGNALS: dict[str, Callable[[Mapping[str, Any], Mapping[str, Any]], Figure | None]] = {
    "errors": signals.errors_figure, "feature_errors": signals.feature_errors_figure,
    "depths": signals.depths_figure, "joint_rates": signals.joint_rates_figure,
    "lyapunov": signals.lyapunov_figure}
_GEOMETRY = {"camera_velocity": geometry.camera_velocity_figure,
             "camera_path_3d": geometry.camera_path_figure,
             "conditioning": geometry.conditioning_figure}
FIGURES = ("image_plane", *_SIGNALS, *_GEOMETRY)


def _arr(traj: Mapping[str, Any], key: str, cols: int | None, T: int) -> np.ndarray | None:
    if key not in traj or traj[key] is None:
        return None
    a = np.asarray(traj[key], dtype=float)
    want = (T,) if cols is None else (T, cols)
    if a.shape != want:
        raise ValueError(f"traj[{key!r}] has shape {a.shape}, expected {want}")
    return a


def unpack(traj: Mapping[str, Any], info: Mapping[str, Any]) -> dict[str, Any]:
    """Checked arrays of a trajectory (None where missing) plus ``N``, decimated ``idx``."""
    if "t" not in traj:
        raise ValueError("traj has no 't'")
    t = np.asarray(traj["t"], dtype=float).reshape(-1)
    T = t.size
    if T == 0:
        raise ValueError("traj['t'] is empty")
    n2 = next((np.asarray(traj[k]).shape[-1] for k in ("p", "e", "p_hat")
               if traj.get(k) is not None), None)
    if n2 is None and info.get("p_d") is not None:
        n2 = np.asarray(info["p_d"]).size
    if n2 is None or n2 % 2:
        raise ValueError("cannot tell the number of points: need p, e, p_hat or info['p_d'] "
                         "with 2N columns")
    d: dict[str, Any] = {"t": t, "n_points": n2 // 2, "idx": decimate_indices(T)}
    for k in ("p", "e", "p_hat"):
        d[k] = _arr(traj, k, n2, T)
    for k in ("z", "z_hat"):
        d[k] = _arr(traj, k, n2 // 2, T)
    for k in ("q", "u", "theta_hat"):
        v = traj.get(k)
        d[k] = None if v is None else _arr(traj, k, np.asarray(v).shape[-1] if np.ndim(v) == 2
                                           else 6, T)
    d["V"] = _arr(traj, "V", None, T)
    if d["V"] is not None and not np.isfinite(d["V"]).any():
        d["V"] = None                                   # IBVS: no Lyapunov function
    p_d = info.get("p_d")
    d["p_d"] = None if p_d is None else np.asarray(p_d, dtype=float).reshape(-1)
    if d["p_d"] is not None and d["p_d"].size != n2:
        raise ValueError(f"info['p_d'] has {d['p_d'].size} entries, expected {n2}")
    if d["e"] is None and d["p"] is not None and d["p_d"] is not None:
        d["e"] = d["p"] - d["p_d"]
    return d


def image_plane_axes(traj: Mapping[str, Any], info: Mapping[str, Any],
                     ax: Axes | None = None) -> Axes:
    """Draw the image-plane view (v pointing down, equal aspect) into ``ax`` and return it."""
    if ax is None:
        ax = signals.image_figure().add_subplot()
    return signals.image_plane(unpack(traj, info), info, ax)


def _scenario_of(info: Mapping[str, Any], out_dir: Path | None) -> Any:
    """``info["scenario"]``, else the run folder's scenario.json when it is there."""
    if info.get("scenario") is not None:
        return info["scenario"]
    path = None if out_dir is None else out_dir / "scenario.json"
    if path is None or not path.is_file():
        return None
    from vsgen.runtime import scenario as sc
    data = json.loads(path.read_text(encoding="utf-8"))
    data.pop("run", None)
    return sc.load(data)


def build_figures(traj: Mapping[str, Any], info: Mapping[str, Any],
                  scenario: Any = None, names: Collection[str] = FIGURES) -> dict[str, Figure]:
    """Every figure whose data is there, by file stem (see the module docstring); only those
    in ``names``.

    ``info``: ``p_d`` (goal pixels), ``width``/``height`` (image size, for the image plane),
    ``events``, ``title``; ``scenario`` (or ``info["scenario"]``) adds the geometry figures.
    """
    d = unpack(traj, info)
    figs: dict[str, Figure] = {}
    if "image_plane" in names and d["p"] is not None and "width" in info and "height" in info:
        figs["image_plane"] = signals.image_plane(d, info, signals.image_figure().add_subplot()).figure
    for name, draw in _SIGNALS.items():
        fig = draw(d, info) if name in names else None
        if fig is not None:
            figs[name] = fig
    scenario = scenario if scenario is not None else info.get("scenario")
    if scenario is not None:
        for name, gdraw in _GEOMETRY.items():
            fig = gdraw(d, info, scenario) if name in names else None
            if fig is not None:
                figs[name] = fig
    return figs


def write_figures(traj: Mapping[str, np.ndarray], info: Mapping[str, Any],
                  out_dir: os.PathLike[str] | str, names: Collection[str] = FIGURES) -> list[Path]:
    """Write the run's PNGs into ``out_dir`` (figures whose data is missing are skipped; only
    those in ``names``).

    The geometry figures need the scenario: ``info["scenario"]``, or else ``scenario.json`` in
    ``out_dir`` (a run folder)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figs = build_figures(traj, info, _scenario_of(info, out), names)
    return [save(fig, out / f"{name}.png") for name, fig in figs.items()]


def result_figures(result: Any) -> dict[str, Figure]:
    """Every figure of a SimResult, by file stem."""
    return build_figures(*run_info(result))


def compare_figure(runs: Mapping[str, Mapping[str, np.ndarray]],
                   out_path: os.PathLike[str] | str, title: str) -> Path:
    """RMS pixel error against t (log y) of several runs on one axis; keys are legend labels."""
    if not runs:
        raise ValueError("compare_figure needs at least one run")
    fig = new_figure()
    ax = time_axes(fig.add_subplot(), title, "RMS pixel error [px]")
    series = []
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
    thresholds(ax)
    log_y(ax, *series)
    ax.legend(fontsize=8, loc="best")
    return save(fig, Path(out_path))
