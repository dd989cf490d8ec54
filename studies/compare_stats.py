"""The numbers of a comparison, from its records: per case and law, and paired against a baseline.

Every draw counts. A run's time to a level is ``inf`` ("never") when it did not reach the level or
did not succeed (a run that crossed 1 px and then diverged has not converged), so the median
and 90th percentile are those of ALL draws (:func:`vsgen.studies.stats.quantile` never
interpolates: an ``inf`` median means "not reached by half of the draws"). The other figures
(RMS at T, pose error, max |u|, best-scale residual, depth error) are medians over the runs
that produced them, failures included; their count is stated.

Paired against the baseline law on the same draws: the success pairs (exact sign test on the
discordant pairs, i.e. McNemar's exact test), log10 of the RMS at T (Wilcoxon signed-rank test;
a failed run with no RMS is worse than any number) and the time to 1 px (sign test, censored).
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from vsgen.studies.stats import PairedTest, bootstrap_ci, paired_differences, quantile, sign_test, wilcoxon, wilson
from vsgen.studies.sweep_run import SUCCESS

__all__ = ["summarise", "time_to", "law_stats", "paired", "best_law", "MEDIAN_FIGURES", "TIME_FIGURES"]

TIME_FIGURES = ("t_1px", "t_01px")
MEDIAN_FIGURES = ("rms_T", "rms_5s", "pose_error_m", "pose_error_deg", "max_abs_u",
                  "scale_residual", "scale_c", "scale_residual_0", "depth_error")
BOOT = 2000
ADAPTIVE, FROZEN = "adaptive", "transpose_frozen"   # the same law with and without adaptation
REFERENCE = "ibvs_wrong"     # the classical law given the same wrong calibration


def _ok(r: Mapping[str, Any]) -> bool:
    return r.get("status") in SUCCESS


def time_to(r: Mapping[str, Any], key: str) -> float:
    t = r.get(key)
    return float(t) if _ok(r) and t is not None else math.inf


def _fin(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _time_stats(recs: Sequence[Mapping[str, Any]], key: str, seed: int) -> dict[str, Any]:
    t = np.array([time_to(r, key) for r in recs])
    out: dict[str, Any] = {"reached": int(np.isfinite(t).sum())}
    for name, q in (("median", 0.5), ("p90", 0.9)):
        lo, hi = bootstrap_ci(t, q, BOOT, seed=seed)
        # null = never (inf): JSON has no infinity
        out[name], out[f"{name}_ci"] = _fin(quantile(t, q)), [_fin(lo), _fin(hi)]
    return out


def law_stats(recs: Sequence[Mapping[str, Any]], seed: int = 0) -> dict[str, Any]:
    """Success with its Wilson interval, time quantiles with bootstrap intervals, medians."""
    n = len(recs)
    k = sum(1 for r in recs if _ok(r))
    counts: dict[str, int] = {}
    for r in recs:
        counts[str(r.get("status"))] = counts.get(str(r.get("status")), 0) + 1
    out: dict[str, Any] = {"n": n, "successes": k, "success_rate": k / n if n else None,
                           "success_ci": list(wilson(k, n)), "status_counts": counts}
    for key in TIME_FIGURES:
        out[key] = _time_stats(recs, key, seed)
    for key in MEDIAN_FIGURES:
        v = np.array([float(r[key]) for r in recs if r.get(key) is not None])
        med = quantile(v, 0.5) if v.size else None
        ci = bootstrap_ci(v, 0.5, BOOT, seed=seed)
        out[key] = {"n": int(v.size), "median": med, "median_ci": [_fin(ci[0]), _fin(ci[1])],
                    "max": float(v.max()) if v.size else None}
    return out


def _test_dict(t: PairedTest) -> dict[str, Any]:
    return {"test": t.test, "n": t.n, "better": t.negative, "worse": t.positive, "ties": t.ties,
            "p": t.p, "method": t.method}


def _log_rms(r: Mapping[str, Any] | None) -> float | None:
    if r is None:
        return None
    v = r.get("rms_T")
    if v is None or not math.isfinite(float(v)) or float(v) <= 0:
        return math.inf if r.get("status") is not None else None
    return math.log10(float(v))


def paired(a: Sequence[Mapping[str, Any] | None], b: Sequence[Mapping[str, Any] | None]
           ) -> dict[str, Any]:
    """Law a against law b on the same draws (lists aligned by draw; None: run missing).

    Differences are a − b: ``better`` counts the draws where a is lower (faster, smaller RMS,
    or a success where b failed)."""
    both = [(x, y) for x, y in zip(a, b, strict=True) if x is not None and y is not None]
    fail = paired_differences([0.0 if _ok(x) else 1.0 for x, _ in both],
                              [0.0 if _ok(y) else 1.0 for _, y in both])
    la = [_log_rms(x) for x, _ in both]
    lb = [_log_rms(y) for _, y in both]
    d_rms = paired_differences(la, lb)
    finite = d_rms[np.isfinite(d_rms)]
    rms_test = sign_test(d_rms) if finite.size < np.count_nonzero(~np.isnan(d_rms)) else wilcoxon(d_rms)
    d_t = paired_differences([time_to(x, "t_1px") for x, _ in both], [time_to(y, "t_1px") for _, y in both])
    return {"pairs": len(both), "success": _test_dict(sign_test(fail)),
            "log10_rms_T": {**_test_dict(rms_test),
                            "median_difference": float(np.median(finite)) if finite.size else None},
            "t_1px": _test_dict(sign_test(d_t))}


def _rank(s: Mapping[str, Any]) -> tuple[float, ...]:
    inf = math.inf
    med = lambda k: inf if s[k]["median"] is None else float(s[k]["median"])  # noqa: E731
    return (-(s["success_rate"] or 0.0), med("t_01px"), med("rms_T"), med("t_1px"))


def best_law(per_law: Mapping[str, Mapping[str, Any]], exclude: Iterable[str] = ()) -> str | None:
    """The law with the highest success rate, then the shortest median time to 0.1 px, then the
    smallest median RMS at T, then the shortest median time to 1 px (laws in ``exclude``, e.g.
    those given the true calibration, never win)."""
    cand = [(law, s) for law, s in per_law.items() if law not in set(exclude) and s["n"]]
    if not cand:
        return None
    return min(cand, key=lambda ls: _rank(ls[1]))[0]


def summarise(records: Iterable[Mapping[str, Any]], cases: Sequence[str], laws: Sequence[str],
              runs: int, baseline: str, oracle: Iterable[str] = ()) -> dict[str, Any]:
    """Per case and law statistics, paired tests of every law against ``baseline``, the best
    law per case and its paired test against :data:`REFERENCE` (draws ``0 .. runs-1`` of the
    given cases and laws only)."""
    by: dict[tuple[str, str, int], Mapping[str, Any]] = {}
    for r in records:
        if r.get("case") in cases and r.get("law") in laws and 0 <= int(r.get("draw", -1)) < runs:
            by[(str(r["case"]), str(r["law"]), int(r["draw"]))] = r
    oracle = [o for o in oracle if o in laws]
    per: dict[str, Any] = {}
    pairs: dict[str, Any] = {}
    best: dict[str, str | None] = {}
    versus: dict[str, Any] = {}
    adaptation: dict[str, Any] = {}
    for c in cases:
        aligned = {law: [by.get((c, law, d)) for d in range(runs)] for law in laws}
        per[c] = {law: law_stats([r for r in aligned[law] if r is not None]) for law in laws}
        pairs[c] = {law: paired(aligned[law], aligned[baseline]) for law in laws if law != baseline}
        best[c] = best_law(per[c], oracle)
        if ADAPTIVE in laws and FROZEN in laws:
            adaptation[c] = paired(aligned[FROZEN], aligned[ADAPTIVE])
        b = best[c]
        if b is not None and REFERENCE in laws and b != REFERENCE:
            versus[c] = {"law": b, "reference": REFERENCE,
                         **paired(aligned[b], aligned[REFERENCE])}
    return {"cases": list(cases), "laws": list(laws), "runs": runs, "baseline": baseline,
            "oracle_laws": oracle, "per": per, "paired": pairs, "best": best, "best_vs_reference": versus,
            "adaptation": adaptation,
            "runs_found": len(by), "runs_expected": runs * len(cases) * len(laws)}
