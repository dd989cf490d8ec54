"""Figures and statistics of a campaign: success rate, convergence times, success by quantity."""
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
from vsgen.studies.stats import wilson

__all__ = ["wilson", "statistics", "write_figures", "FIGURES"]

SUCCESS = ("converged", "ok")
FIGURES = ("success_rate.png", "convergence_times.png", "success_vs_varied.png")
DPI = 110


def _times(records: Sequence[Mapping[str, Any]], key: str) -> np.ndarray:
    return np.array([float(r[key]) for r in records
                     if r.get("status") in SUCCESS and r.get(key) is not None], dtype=float)


def statistics(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Counts by status, success rate with its Wilson interval, convergence-time quantiles."""
    n = len(records)
    counts: dict[str, int] = {}
    for r in records:
        counts[str(r.get("status"))] = counts.get(str(r.get("status")), 0) + 1
    k = sum(counts.get(s, 0) for s in SUCCESS)
    lo, hi = wilson(k, n)
    out: dict[str, Any] = {"runs": n, "successes": k, "success_rate": k / n if n else None,
                           "success_rate_95ci": [lo, hi], "status_counts": counts}
    for key in ("t_1px", "t_05px"):
        t = _times(records, key)
        out[key] = ({"n": int(t.size), "median": float(np.median(t)),
                     "p10": float(np.percentile(t, 10)), "p90": float(np.percentile(t, 90)),
                     "max": float(t.max())} if t.size else {"n": 0})
    walls = [float(r["wall_s"]) for r in records if r.get("wall_s") is not None]
    out["run_wall_s_median"] = float(np.median(walls)) if walls else None
    return out


def _save(fig: Any, path: Path) -> Path:
    try:
        with atomic_target(path) as fh:
            fig.savefig(fh, format="png", dpi=DPI)
    finally:
        plt.close(fig)
    return path


def _success_rate(records: Sequence[Mapping[str, Any]], title: str, path: Path) -> Path:
    recs = sorted(records, key=lambda r: r["index"])
    st = statistics(recs)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
    names = sorted(st["status_counts"], key=lambda s: (s not in SUCCESS, s))
    vals = [st["status_counts"][s] for s in names]
    colours = ["C2" if s in SUCCESS else ("C3" if s in ("diverged", "error") else "C1")
               for s in names]
    a1.bar(names, vals, color=colours)
    a1.set_ylabel("runs")
    a1.set_title("runs by final status")
    a1.tick_params(axis="x", rotation=30)
    ok = np.array([r.get("status") in SUCCESS for r in recs], dtype=float)
    n = np.arange(1, ok.size + 1)
    rate = np.cumsum(ok) / n if ok.size else ok
    band = np.array([wilson(int(k), int(m)) for k, m in zip(np.cumsum(ok), n, strict=False)]) \
        if ok.size else np.zeros((0, 2))
    if ok.size:
        a2.fill_between(n, band[:, 0], band[:, 1], color="C0", alpha=0.2, label="95 % Wilson")
        a2.plot(n, rate, color="C0", label="success rate")
    a2.set_ylim(-0.02, 1.02)
    a2.set_xlabel("runs (in index order)")
    a2.set_ylabel("success rate")
    rate_txt = "n/a" if st["success_rate"] is None else f"{100 * st['success_rate']:.1f} %"
    a2.set_title(f"success (converged or ok): {rate_txt}")
    a2.legend(fontsize=8, loc="lower right")
    a2.grid(alpha=0.3)
    fig.suptitle(title)
    return _save(fig, path)


def _convergence(records: Sequence[Mapping[str, Any]], title: str, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4), layout="constrained")
    n_never = {}
    series = {k: np.array([float(r[k]) for r in records if r.get(k) is not None], dtype=float)
              for k in ("t_1px", "t_05px")}
    both = np.concatenate(list(series.values()))
    edges = np.linspace(0.0, float(both.max()) * 1.001 + 1e-9, min(30, max(5, both.size // 4)) + 1) \
        if both.size else None
    for key, label, c in (("t_1px", "time to 1 px", "C0"), ("t_05px", "time to 0.5 px", "C1")):
        t = series[key]
        n_never[key] = len(records) - t.size
        if t.size:
            ax.hist(t, bins=edges, alpha=0.55, color=c,
                    label=f"{label} (n = {t.size}, median {np.median(t):.2f} s)")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("runs")
    ax.set_title(f"{title}: convergence times (never reached: 1 px {n_never['t_1px']}, "
                 f"0.5 px {n_never['t_05px']})", fontsize=10)
    if any(r.get("t_1px") is not None for r in records):
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def _bins(x: np.ndarray, nb: int) -> np.ndarray:
    lo, hi = float(np.min(x)), float(np.max(x))
    if hi <= lo:
        return np.array([lo - 0.5, hi + 0.5])
    return np.linspace(lo, hi, nb + 1)


def _varied(records: Sequence[Mapping[str, Any]], fields: Sequence[str], title: str,
            path: Path) -> Path:
    n = max(1, len(fields))
    ncol = min(3, n)
    nrow = math.ceil(n / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 2.9 * nrow + 0.6), squeeze=False)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.5 / (2.9 * nrow + 0.6) + 0.04,
                        top=1 - 0.6 / (2.9 * nrow + 0.6), hspace=0.55, wspace=0.3)
    ok = np.array([r.get("status") in SUCCESS for r in records], dtype=bool)
    for ax, f in zip(axes.flat, fields, strict=False):
        vals = [r.get("values", {}).get(f) for r in records]
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals)
        if numeric and len(set(vals)) > 1:
            x = np.array(vals, dtype=float)
            edges = _bins(x, min(10, max(2, len(x) // 5)))
            idx = np.clip(np.digitize(x, edges[1:-1]), 0, len(edges) - 2)
            cen = 0.5 * (edges[:-1] + edges[1:])
            cnt = np.bincount(idx, minlength=len(cen))
            succ = np.bincount(idx, weights=ok.astype(float), minlength=len(cen))
            m = cnt > 0
            ci = np.array([wilson(int(s), int(c)) for s, c in zip(succ[m], cnt[m], strict=False)])
            rate = succ[m] / cnt[m]
            yerr = np.clip([rate - ci[:, 0], ci[:, 1] - rate], 0.0, None)
            ax.errorbar(cen[m], rate, yerr=yerr, fmt="o-",
                        ms=3, lw=1, capsize=2)
            ax.set_xlabel(f, fontsize=8)
        else:
            labels = sorted({json_label(v) for v in vals})
            rate = [np.mean([o for v, o in zip(vals, ok, strict=False) if json_label(v) == lab])
                    for lab in labels]
            ax.bar(labels, rate, color="C0")
            ax.set_xlabel(f, fontsize=8)
            ax.tick_params(axis="x", labelsize=7, rotation=20)
        ax.set_ylim(-0.05, 1.05)
        ax.set_ylabel("success rate", fontsize=8)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(fields):]:
        ax.set_visible(False)
    if not fields:
        axes.flat[0].set_visible(True)
        axes.flat[0].text(0.5, 0.5, "no varied quantity", ha="center", va="center")
    fig.suptitle(f"{title}: success against each varied quantity (binned, 95 % Wilson)")
    return _save(fig, path)


def json_label(v: Any) -> str:
    return str(v) if not isinstance(v, float) else f"{v:.4g}"


def write_figures(records: Sequence[Mapping[str, Any]], fields: Sequence[str], folder: Path,
                  title: str) -> list[Path]:
    """The three campaign figures (see FIGURES) in ``folder``; returns their paths."""
    return [_success_rate(records, title, folder / FIGURES[0]),
            _convergence(records, title, folder / FIGURES[1]),
            _varied(records, list(fields), title, folder / FIGURES[2])]
