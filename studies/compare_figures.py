"""Figures of a comparison, one per case (``compare_<case>.png``): the success rate of each law
with its Wilson interval, the fraction of draws below 1 px against time (every draw counted:
a failure never gets there), and the per-draw RMS at T of each law against the baseline's."""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from vsgen.runtime.io.output import atomic_target
from vsgen.studies.compare_stats import time_to

__all__ = ["write_figures", "figure_name"]

DPI = 110


def figure_name(case: str) -> str:
    return f"compare_{case}.png"


def _save(fig: Any, path: Path) -> Path:
    with atomic_target(path) as fh:
        fig.savefig(fh, format="png", dpi=DPI)
    plt.close(fig)
    return path


def _success_panel(ax: Any, laws: list[str], per: Mapping[str, Any],
                   color: Mapping[str, str]) -> None:
    """Success rate with its Wilson interval; under each bar, the law's median max|u| (the
    effort it spent against the common u_max budget)."""
    x = np.arange(len(laws))
    rate = np.array([per[law]["success_rate"] or 0.0 for law in laws])
    lo = np.array([per[law]["success_ci"][0] for law in laws])
    hi = np.array([per[law]["success_ci"][1] for law in laws])
    err = [np.maximum(rate - lo, 0), np.maximum(hi - rate, 0)]
    ax.bar(x, rate, yerr=err, capsize=4, color=[color[law] for law in laws], alpha=0.7)
    effort = [per[law]["max_abs_u"]["median"] for law in laws]
    ax.set_xticks(x, [law if u is None else f"{law}\nmax|u| {u:.2g} rad/s"
                      for law, u in zip(laws, effort, strict=True)], rotation=30, ha="right")
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate (95 % Wilson)")


def _time_panel(ax: Any, laws: list[str], aligned: Mapping[str, Sequence[Mapping[str, Any] | None]],
                T: float, color: Mapping[str, str]) -> None:
    grid = np.linspace(0, T, 400)
    for law in laws:
        t = np.array([time_to(r, "t_1px") if r else math.inf for r in aligned[law]])
        ax.step(grid, [(t <= g).mean() if t.size else 0 for g in grid], where="post", label=law,
                color=color[law])
    ax.set_xlabel("t (s)")
    ax.set_ylabel("fraction of draws below 1 px")
    ax.legend(fontsize=8)


def _paired_panel(ax: Any, laws: list[str], base: str,
                  aligned: Mapping[str, Sequence[Mapping[str, Any] | None]],
                  color: Mapping[str, str]) -> None:
    b = [r.get("rms_T") if r else None for r in aligned[base]]
    everything: list[float] = []
    for law in laws:
        if law == base:
            continue
        a = [r.get("rms_T") if r else None for r in aligned[law]]
        pts = [(y, z) for y, z in zip(b, a, strict=True) if y and z and y > 0 and z > 0]
        if pts:
            ax.scatter(*zip(*pts, strict=True), s=10, label=law, color=color[law])
            everything += [v for pt in pts for v in pt]
    ax.set_xscale("log")
    ax.set_yscale("log")
    if everything:       # the same decades on both axes, so the diagonal is y = x
        lim = (min(everything) / 3, max(everything) * 3)
        ax.set_xlim(lim)
        ax.set_ylim(lim)
        ax.plot(lim, lim, "k--", lw=0.8)
        ax.legend(fontsize=8)
    else:                # e.g. an interrupted comparison: no draw finished by two laws
        ax.text(0.5, 0.5, f"no draw with a positive RMS\nfor {base} and another law",
                ha="center", va="center", transform=ax.transAxes)
    ax.minorticks_off()
    ax.set_xlabel(f"RMS at T of {base} (px)")
    ax.set_ylabel("RMS at T of the other law, same draw (px)")


def _case_figure(case: str, summary: Mapping[str, Any],
                 aligned: Mapping[str, Sequence[Mapping[str, Any] | None]], T: float) -> Any:
    laws = list(summary["laws"])
    color = {law: f"C{i}" for i, law in enumerate(laws)}    # one colour per law in every panel
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.6))
    _success_panel(ax[0], laws, summary["per"][case], color)
    _time_panel(ax[1], laws, aligned, T, color)
    _paired_panel(ax[2], laws, summary["baseline"], aligned, color)
    fig.suptitle(f"{case}: {summary['runs']} paired draws, one u_max budget "
                 f"({_budget(summary.get('u_max'))} rad/s)")
    fig.tight_layout()
    return fig


def _budget(x: Any) -> str:
    return "none" if x is None else f"{float(x):g}"


def write_figures(records: Sequence[Mapping[str, Any]], summary: Mapping[str, Any],
                  horizons: Mapping[str, float], out: Path) -> list[Path]:
    """One figure per case into ``out`` (atomically); their paths."""
    files = []
    for case in summary["cases"]:
        by = {(r["law"], int(r["draw"])): r for r in records if r.get("case") == case}
        aligned = {law: [by.get((law, d)) for d in range(summary["runs"])]
                   for law in summary["laws"]}
        files.append(_save(_case_figure(case, summary, aligned, horizons[case]),
                           out / figure_name(case)))
    return files
