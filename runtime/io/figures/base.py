"""Shared pieces of the run figures: Agg figures outside pyplot, colours, decimation, saving.

Figures are ``matplotlib.figure.Figure`` objects made without pyplot, so drawing never picks or
changes a matplotlib backend and never registers a window: a notebook keeps its own backend.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from vsgen.runtime.io.output import atomic_target

__all__ = ["MAX_POINTS", "DPI", "new_figure", "colours", "decimate_indices", "save", "time_axes",
           "events", "log_y", "thresholds", "titled"]

MAX_POINTS = 1500
DPI = 110
_THRESHOLDS = ((1.0, "1 px"), (0.5, "0.5 px"))


def new_figure(width: float = 7.6, height: float = 4.4, right: float = 0.97) -> Figure:
    """A figure not attached to pyplot (rendered by Agg on save), with fixed margins.

    Fixed margins instead of a layout engine: constrained layout measures every tick label
    and doubled the drawing time; ``right`` leaves room for a legend outside the axes."""
    fig = Figure(figsize=(width, height))
    fig.subplots_adjust(left=0.68 / width + 0.02, right=right, bottom=0.5 / height + 0.02,
                        top=1.0 - 0.42 / height, hspace=0.12)
    return fig


def colours(n: int) -> list[Any]:
    """``n`` distinct colours (tab10, tab20 beyond ten)."""
    cmap = matplotlib.colormaps["tab10" if n <= 10 else "tab20"]
    return [cmap(i % cmap.N) for i in range(n)]


def decimate_indices(n: int, max_points: int = MAX_POINTS) -> np.ndarray:
    """At most ``max_points`` evenly spread indices into ``range(n)``, first and last included."""
    if n <= max_points:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_points).round().astype(int))


def save(fig: Figure, path: Path) -> Path:
    """Write ``fig`` as a PNG atomically (a crash leaves no half-written file).

    zlib level 1: the same pixels as the default level 6 in a third of the encoding time."""
    with atomic_target(path) as fh:
        fig.savefig(fh, format="png", dpi=DPI, pil_kwargs={"compress_level": 1})
    return path


def time_axes(ax: Axes, title: str, ylabel: str) -> Axes:
    """Title, ``t [s]`` x label, y label and a light grid."""
    ax.set_title(title)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="major", alpha=0.3)
    return ax


def events(ax: Axes, evs: Sequence[Mapping[str, Any]] | None) -> None:
    """Dotted vertical lines at the monitor events, one colour and legend entry per kind."""
    if not evs:
        return
    by_kind: dict[str, list[float]] = {}
    for ev in evs:
        by_kind.setdefault(str(ev.get("kind", "event")), []).append(float(ev["time"]))
    cmap = matplotlib.colormaps["Dark2"]
    for k, (kind, times) in enumerate(sorted(by_kind.items())):
        ax.vlines(times, 0, 1, transform=ax.get_xaxis_transform(), colors=[cmap(k % 8)],
                  linestyles=":", lw=1.0, label=kind, zorder=1)


def log_y(ax: Axes, *series: np.ndarray) -> None:
    """A log y axis when some value is positive and finite."""
    vals = [s[np.isfinite(s) & (s > 0)] for s in series]
    if any(v.size for v in vals):
        ax.set_yscale("log")


def thresholds(ax: Axes) -> None:
    """The 1 px and 0.5 px levels as horizontal lines."""
    for y, lab in _THRESHOLDS:
        ax.axhline(y, color="0.4", lw=0.9, ls="--" if y == 1.0 else "-.", label=lab, zorder=1)


def titled(info: Mapping[str, Any], what: str) -> str:
    """``"<run title> — what"`` (just ``what`` without a title)."""
    t = str(info.get("title", "")).strip()
    return f"{t} — {what}" if t else what
