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


def _case_figure(case: str, summary: Mapping[str, Any],
                 aligned: Mapping[str, Sequence[Mapping[str, Any] | None]], T: float) -> Any:
    laws = list(summary["laws"])
    per = summary["per"][case]
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    x = np.arange(len(laws))
    rate = np.array([per[law]["success_rate"] or 0.0 for law in laws])
    lo = np.array([per[law]["success_ci"][0] for law in laws])
    hi = np.array([per[law]["success_ci"][1] for law in laws])
    err = [np.maximum(rate - lo, 0), np.maximum(hi - rate, 0)]
    ax[0].bar(x, rate, yerr=err, capsize=4, color="tab:blue", alpha=0.7)
    ax[0].set_xticks(x, laws, rotation=30, ha="right")
    ax[0].set_ylim(0, 1.05)
    ax[0].set_ylabel("success rate (95 % Wilson)")
    grid = np.linspace(0, T, 400)
    color = {law: f"C{i}" for i, law in enumerate(laws)}    # one colour per law in every panel
    for law in laws:
        t = np.array([time_to(r, "t_1px") if r else math.inf for r in aligned[law]])
        ax[1].step(grid, [(t <= g).mean() if t.size else 0 for g in grid], where="post", label=law,
                   color=color[law])
    ax[1].set_xlabel("t (s)")
    ax[1].set_ylabel("fraction of draws below 1 px")
    ax[1].legend(fontsize=8)
    base = summary["baseline"]
    b = [r.get("rms_T") if r else None for r in aligned[base]]
    everything: list[float] = []
    for law in laws:
        if law == base:
            continue
        a = [r.get("rms_T") if r else None for r in aligned[law]]
        pts = [(y, z) for y, z in zip(b, a, strict=True) if y and z and y > 0 and z > 0]
        if pts:
            ax[2].scatter(*zip(*pts, strict=True), s=10, label=law, color=color[law])
            everything += [v for pt in pts for v in pt]
    ax[2].set_xscale("log")
    ax[2].set_yscale("log")
    if everything:       # the same decades on both axes, so the diagonal is y = x
        lim = (min(everything) / 3, max(everything) * 3)
        ax[2].set_xlim(lim)
        ax[2].set_ylim(lim)
        ax[2].plot(lim, lim, "k--", lw=0.8)
    ax[2].minorticks_off()
    ax[2].set_xlabel(f"RMS at T of {base} (px)")
    ax[2].set_ylabel("RMS at T of the other law, same draw (px)")
    ax[2].legend(fontsize=8)
    fig.suptitle(f"{case}: {summary['runs']} paired draws, one u_max budget")
    fig.tight_layout()
    return fig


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
