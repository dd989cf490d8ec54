"""The Markdown of a comparison: the per-law table, the paired table and the conclusion in plain
words, each computed from the summary of :func:`vsgen.studies.compare_stats.summarise` (the
same text goes to ``compare.md`` and to the section of ``vsgen report``)."""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from vsgen.studies.compare_stats import ADAPTIVE, FROZEN
from vsgen.studies.report_md import num, table

__all__ = ["law_table", "paired_table", "conclusion", "ALPHA", "SAME_RMS_DEX", "SAME_EFFORT",
           "ADAPTIVE", "FROZEN"]

ALPHA = 0.05            # significance level of the paired tests
SAME_RMS_DEX = 0.05     # |median log10 RMS ratio| below this (12 %) is "the same RMS"
SAME_EFFORT = 1.25      # median max|u| ratios within [1/1.25, 1.25] count as the same effort


def _ci(x: Any, ci: Any, fmt: str = ".3g") -> str:
    if x is None:
        return "never"
    lo, hi = ci if ci else (None, None)
    return f"{num(x, fmt)} [{num(lo, fmt) if lo is not None else '∞'}, " \
           f"{num(hi, fmt) if hi is not None else '∞'}]"


def _rate(s: Mapping[str, Any]) -> str:
    lo, hi = s["success_ci"]
    return f"{s['successes']}/{s['n']} [{100 * lo:.0f}, {100 * hi:.0f}] %"


def _med(s: Mapping[str, Any], key: str, fmt: str = ".3g", scale: float = 1.0) -> str:
    v = s[key]["median"]
    return "–" if v is None else num(v * scale, fmt)


def law_table(summary: Mapping[str, Any], case: str) -> str:
    """One row per law: success, times (bootstrap intervals), medians of the other figures."""
    rows = []
    for law in summary["laws"]:          # the command's order (summary.json sorts its keys)
        s = summary["per"][case][law]
        tag = " (true calibration: reference)" if law in summary.get("oracle_laws", ()) else ""
        rows.append((f"`{law}`{tag}", _rate(s),
                     _ci(s["t_1px"]["median"], s["t_1px"]["median_ci"]),
                     _ci(s["t_1px"]["p90"], s["t_1px"]["p90_ci"]),
                     _ci(s["t_01px"]["median"], s["t_01px"]["median_ci"]),
                     _ci(s["t_01px"]["p90"], s["t_01px"]["p90_ci"]),
                     _med(s, "rms_T"), f"{_med(s, 'pose_error_m', '.3g', 1e3)} / "
                                       f"{_med(s, 'pose_error_deg')}",
                     _med(s, "max_abs_u"), f"{_med(s, 'scale_residual')} (c {_med(s, 'scale_c')})",
                     _med(s, "depth_error", ".3g", 100.0),
                     ", ".join(f"{k} {v}" for k, v in sorted(s["status_counts"].items()))))
    return table(["law", "success [95 % Wilson]", "t_1px median [95 %] (s)", "t_1px p90 (s)",
                  "t_01px median (s)", "t_01px p90 (s)", "RMS at T (px)", "pose error (mm / °)",
                  "max abs u (rad/s)", "min_c‖Θ̂−cΘ‖/‖Θ‖ at T", "depth error at T (%)", "statuses"], rows)


def _test(t: Mapping[str, Any]) -> str:
    p = "–" if t["p"] is None else num(t["p"], ".2g")
    return f"{t['better']} / {t['worse']} / {t['ties']}, p = {p}"


def paired_table(summary: Mapping[str, Any], case: str) -> str:
    """Every law against the baseline on the same draws (better / worse / tied draws, p)."""
    base = summary["baseline"]
    rows = []
    for law in [x for x in summary["laws"] if x in summary["paired"][case]]:
        pr = summary["paired"][case][law]
        med = pr["log10_rms_T"]["median_difference"]
        ratio = "–" if med is None else num(10 ** med, ".3g")
        rows.append((f"`{law}` − `{base}`", pr["pairs"], _test(pr["success"]),
                     f"{_test(pr['log10_rms_T'])} ({pr['log10_rms_T']['test']})", ratio,
                     _test(pr["t_1px"])))
    return table(["pair", "draws", "success: better / worse / tied, exact sign p",
                  "RMS at T: better / worse / tied, p", "median RMS ratio", "t_1px: better / worse / "
                  "tied, sign p"], rows)


def _significant(t: Mapping[str, Any]) -> bool:
    return t["p"] is not None and t["p"] < ALPHA


def _case_sentence(summary: Mapping[str, Any], case: str) -> str:
    per, best, base = summary["per"][case], summary["best"][case], summary["baseline"]
    if best is None:
        return f"On {case} no law produced a run."
    s = per[best]
    t1 = s["t_1px"]["median"]
    words = (f"On {case} the best law is `{best}`: {s['successes']}/{s['n']} draws succeed, "
             f"median time to 1 px {'never' if t1 is None else num(t1, '.3g') + ' s'}, "
             f"median RMS at T {_med(s, 'rms_T')} px")
    if best != base:
        pr = summary["paired"][case][best]["log10_rms_T"]
        verdict = "significantly" if _significant(pr) else "not significantly"
        side = "lower" if pr["better"] >= pr["worse"] else "higher"
        words += (f"; against `{base}` its RMS at T is {side} on {max(pr['better'], pr['worse'])} "
                  f"of {pr['n']} untied draws ({verdict}, p = {num(pr['p'], '.2g')})")
    vs = summary.get("best_vs_reference", {}).get(case)
    if vs:
        su = vs["success"]
        ref = f"`{vs['reference']}` (the same wrong calibration)"
        if su["n"] == 0:
            words += f"; it succeeds on exactly the draws where {ref} does"
        else:
            words += (f"; against {ref} it succeeds on {su['better']} draws where that fails and "
                      f"fails on {su['worse']} where it succeeds (exact p = {num(su['p'], '.2g')})")
    return words + "."


def _effort_sentence(summary: Mapping[str, Any], case: str) -> str | None:
    """Whether the best law and the reference used the same effort (median max|u|): a law with
    a larger gain is not shown better by a win at a larger effort."""
    vs = summary.get("best_vs_reference", {}).get(case)
    if not vs:
        return None
    per, best, ref = summary["per"][case], summary["best"][case], vs["reference"]
    a, b = (per[law]["max_abs_u"]["median"] for law in (best, ref))
    if a is None or b is None or not a > 0 or not b > 0:
        return None
    ratio = a / b
    head = (f"On {case} `{best}` used a median max|u| of {num(a, '.3g')} rad/s and `{ref}` "
            f"{num(b, '.3g')} rad/s (ratio {num(ratio, '.3g')})")
    if 1 / SAME_EFFORT <= ratio <= SAME_EFFORT:
        return head + ": the same effort, within a factor 1.25."
    return (head + ": NOT effort-matched, so the paired test above compares gains as much as "
            f"laws; an equal-effort comparison scales `{ref}`'s gain by about {num(ratio, '.2g')} "
            "(`--set controller.ibvs_gain=...`).")


def _adaptation_sentence(summary: Mapping[str, Any], case: str) -> str | None:
    pr = summary.get("adaptation", {}).get(case)
    if pr is None:
        return None
    t = pr["log10_rms_T"]
    med = t["median_difference"]           # log10 RMS(frozen) − log10 RMS(adaptive), per draw
    p = "–" if t["p"] is None else num(t["p"], ".2g")
    if med is None or abs(med) < SAME_RMS_DEX:
        return (f"On {case} adaptation does not help: `{ADAPTIVE}` and `{FROZEN}` (Θ̂ frozen at "
                f"its initial value) end at the same RMS (frozen/adaptive median ratio "
                f"{'–' if med is None else num(10 ** med, '.3g')}, p = {p}).")
    if not _significant(t):
        return (f"On {case} adaptation does not help measurably: frozen/adaptive median RMS "
                f"ratio {num(10 ** med, '.3g')}, not significant on {t['n']} untied draws "
                f"(p = {p}).")
    return (f"On {case} adaptation {'helps' if med > 0 else 'hurts'}: `{ADAPTIVE}` ends at "
            f"{num(10 ** (-med), '.3g')} times the RMS of `{FROZEN}` (median over the draws, "
            f"p = {p}).")


def conclusion(summary: Mapping[str, Any]) -> str:
    """The conclusion in plain words: the winner per case, and where adaptation does not help."""
    lines = [f"- {_case_sentence(summary, c)}" for c in summary["cases"]]
    lines += [f"- {s}" for c in summary["cases"] if (s := _effort_sentence(summary, c))]
    lines += [f"- {s}" for c in summary["cases"] if (s := _adaptation_sentence(summary, c))]
    winners = {summary["best"][c] for c in summary["cases"]} - {None}
    if len(winners) == 1:
        lines.append(f"- One law wins every case compared: `{winners.pop()}`.")
    elif winners:
        lines.append("- No single law wins every case: " + ", ".join(
            f"{c}: `{summary['best'][c]}`" for c in summary["cases"] if summary["best"][c]) + ".")
    missing = summary["runs_expected"] - summary["runs_found"]
    if missing:
        lines.append(f"- {missing} of {summary['runs_expected']} runs are missing (interrupted "
                     "comparison): these numbers cover the finished runs only.")
    return "\n".join(lines)
