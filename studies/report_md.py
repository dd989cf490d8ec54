"""Markdown pieces of ``vsgen report``: tables, number formats and the Theorem 1 section text."""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["table", "num", "theorem_section", "identifiability_rows", "adaptation_section"]


def num(x: Any, fmt: str = ".3g", unit: str = "") -> str:
    """A number for a table cell; None/NaN as an em dash, inf as ∞."""
    if x is None:
        return "—"
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if math.isnan(v):
        return "—"
    if math.isinf(v):
        return "∞"
    return f"{v:{fmt}}{unit}"


def _cell(x: Any) -> str:
    return str(x).replace("|", "\\|").replace("\n", " ")


def table(headers: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(_cell(h) for h in headers) + " |",
             "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(_cell(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def theorem_section(name: str, summ: Mapping[str, Any], modes: Mapping[str, Any],
                    resid: Mapping[str, Any], pe: Mapping[str, Any], lyap: Mapping[str, Any],
                    figs: Mapping[str, str]) -> str:
    """The claim-by-claim text (numbers from report_theory; figure paths relative)."""
    T = summ.get("t_end")
    wins = pe["windows"]
    cond50 = [float(w["eig50"][-1] / w["eig50"][0]) if w["eig50"][0] > 0 else 0.0 for w in wins]
    T_txt = f"[0, {num(T, '.3g')}] s"
    limit = summ.get("stability_limit")
    sn = summ.get("stability_number") or modes.get("stability_number")   # at t = 0 (the run's monitor)
    claims = _claims(summ, modes, resid, pe, lyap, cond50, T_txt)
    out = [f"Measured on the {name} run of the adaptive law above (RK4, dt = "
           f"{summ.get('dt')} s, T = {num(T, '.3g')} s).", "",
           table(("claim of Theorem 1", "measured", "verdict"), claims), ""]
    out += _modes_text(summ, modes, resid, pe, figs, sn, limit)
    out += _pe_text(pe, lyap, figs, cond50)
    return "\n".join(out)


def _claims(summ: Mapping[str, Any], modes: Mapping[str, Any], resid: Mapping[str, Any],
            pe: Mapping[str, Any], lyap: Mapping[str, Any], cond50: list[float],
            T_txt: str) -> list[tuple[str, str, str]]:
    """The rows of the claim table: claim, what was measured, verdict."""
    r50 = [w["rank50"] for w in pe["windows"]]
    r51 = [w["rank51"] for w in pe["windows"]]
    n50, n51 = pe["size50"], pe["size51"]
    slow = modes["slowest_tau"]
    return [
        ("‖e(t)‖ → 0", f"RMS {num(summ.get('rms_initial'), '.1f')} px → "
         f"{num(summ.get('rms_final'), '.3g')} px over {T_txt}; late decay "
         f"τ ≈ {num(modes['measured_tau'], '.3g')} s against the slowest mode "
         f"τ = {num(slow, '.3g')} s", "consistent with a slow convergence; the limit is not "
         "shown by a finite run (and Π̂ᵀe → 0 implies e → 0 only locally when 2N > 6)"),
        ("‖Θ̃(t)‖ → 0", f"min_c‖Θ̂ − cΘ‖/‖Θ‖: {num(resid['r0'], '.4f')} → {num(resid['r1'], '.4f')};"
         f" ‖Θ̃‖/‖Θ‖: {num(resid['n0'], '.4f')} → {num(resid['n1'], '.4f')} over {T_txt}",
         "not shown, and cannot be guaranteed: Θ is identifiable only up to scale and sign, and "
         "regulation is not persistently exciting (erratum 8); only W̄Θ̃ → 0 is measured"),
        ("PE (50): γ1 I ≤ ∫Π̂Π̂ᵀ", f"windowed integrals of the {n50}×{n50} Π̂Π̂ᵀ: numerical rank "
         f"{max(r50)} → {r50[-1]}, λmin/λmax {num(max(cond50), '.2g')} → {num(cond50[-1], '.2g')}",
         "fails on this run: λmin decays towards 0 as the motion stops (erratum 8)"),
        ("PE (51): γ3 I ≤ ∫W̄ᵀW̄", f"rank {max(r51)} → {r51[-1]} of p = {n51} per window, "
         f"{pe['rank51_whole_run']} over the whole run", "fails on this run (erratum 8)"),
        ("V non-increasing", f"{lyap['increases']} increases over {lyap['samples']} samples in "
         f"{T_txt} (tolerance {lyap['rel']:g}·|ΔV| of the previous step); V "
         f"{num(lyap.get('V0'), '.4g')} → {num(lyap.get('V_end'), '.4g')}",
         f"consistent with V̇ ≤ 0 over {T_txt}" if lyap.get("monotone")
         else "not consistent: V rose"),
    ]


def _modes_text(summ: Mapping[str, Any], modes: Mapping[str, Any], resid: Mapping[str, Any],
                pe: Mapping[str, Any], figs: Mapping[str, str], sn: Any, limit: Any) -> list[str]:
    """Subsections 4.1 (rate and slow modes) and 4.2 (best-scale residual)."""
    rms_at = summ.get("rms_at", {})
    n50 = pe["size50"]
    headroom = limit / sn if limit and sn else None
    out = ["### 4.1 e → 0: rate and slow modes", "",
            "RMS pixel error per point at fixed times: " + ", ".join(
                f"{k} s: {num(v, '.3g')} px" for k, v in rms_at.items()) + ".", "",
            f"Linearised error dynamics ė ≈ −kZ⁻¹ΠΠ̂ᵀe at t = {num(modes['t'], '.3g')} s (Π with "
            "the true Θ, Π̂ with Θ̂(t), true depths Z): "
            f"{modes['n_zero']} zero eigenvalues (Π̂ is {n50}×6), the others spread over "
            f"{num(modes['spread'], '.2g')}×; fastest mode k·λmax·dt = "
            f"{num(modes['stability_number'], '.3g')} (RK4 limit 2.785).", ""]
    out.append(table(("mode", "eigenvalue of kZ⁻¹ΠΠ̂ᵀ [1/s]", "time constant [s]"),
                     [(i + 1, _eig(v), num(t, ".4g")) for i, (v, t) in
                      enumerate(zip(modes["nonzero"], modes["time_constants"], strict=True))]))
    out += ["", f"The error's late decay (log-linear fit over the last 40 % of the run) has "
            f"τ ≈ {num(modes['measured_tau'], '.3g')} s: the slowest modes set the rate. The "
            f"fastest mode's stability number at t = 0 is {num(sn, '.3g')} against "
            f"the limit {num(limit, '.4g')}, so k can grow by at most "
            f"{num(headroom, '.2g')}× (every mode, the slowest included, speeds up by the same "
            "factor) before the fastest crosses the integrator's limit.", "",
            "### 4.2 Θ̃ → 0: best-scale residual", "",
            f"p is invariant to Θ → cΘ, so the most the images can tell is Θ up to scale. The "
            f"best-scale residual min_c‖Θ̂ − cΘ‖/‖Θ‖ goes from {num(resid['r0'], '.4f')} to "
            f"{num(resid['r1'], '.4f')} (c = {num(resid['c0'], '.4f')} → "
            f"{num(resid['c1'], '.4f')}), while the prediction error goes "
            f"{num(summ.get('pred_rms_initial'), '.3g')} → {num(summ.get('pred_rms_final'), '.3g')}"
            " px: W̄Θ̃ → 0 without Θ̃ → 0.", "", f"![Θ̂ against Θ]({figs['theta']})", ""]
    return out


def _pe_text(pe: Mapping[str, Any], lyap: Mapping[str, Any], figs: Mapping[str, str],
             cond50: list[float]) -> list[str]:
    """Subsections 4.3 (persistent excitation) and 4.4 (the Lyapunov function)."""
    wins = pe["windows"]
    n50, n51 = pe["size50"], pe["size51"]
    out = [
            "### 4.3 Persistent excitation (50) and (51)", "",
            f"Windows of {pe['window']:g} s, samples every {pe['stride']} steps (rectangle rule); "
            "ranks are numerical (SVD, numpy's default tolerance).", ""]
    out.append(table(("window [s]", "λmax ∫Π̂Π̂ᵀ", "λmin ∫Π̂Π̂ᵀ", "λmin/λmax", f"rank (of {n50})",
                      f"rank ∫W̄ᵀW̄ (of {n51})", "λmax ∫W̄ᵀW̄", "smallest nonzero λ"),
                     [(f"{w['t0']:.3g}–{w['t1']:.3g}", num(w["eig50"][0]), num(w["eig50"][-1]),
                       num(c), w["rank50"], w["rank51"], num(w["eig51"][0]),
                       num(w["eig51"][w["rank51"] - 1])) for w, c in zip(wins, cond50, strict=False)]))
    out += ["", f"![PE spectra]({figs['pe']})", "",
            "### 4.4 The Lyapunov function", "",
            f"V = ½eᵀZe + ½Θ̃ᵀΓ⁻¹Θ̃ (true Θ): {lyap['increases']} increases beyond "
            f"{lyap['rel']:g}·|ΔV| of the previous step over {lyap['samples']} samples; largest "
            f"increase {num(lyap.get('max_increase'), '.3g')}. The Lyapunov argument needs "
            "α > max z strictly and bounded signals (erratum 7).", "",
            f"![V]({figs['lyapunov']})", ""]
    return out


def _eig(v: complex) -> str:
    v = complex(v)
    if abs(v.imag) <= 1e-12 * max(abs(v), 1e-300):
        return num(v.real, ".4g")
    return f"{v.real:.4g} {'+' if v.imag >= 0 else '−'} {abs(v.imag):.3g}i"


def identifiability_rows(results: Mapping[str, Mapping[str, Any]]) -> list[tuple[Any, ...]]:
    rows = []
    for name, r in results.items():
        sv = np.asarray(r["sv_smallest"], float)
        rows.append((name, r["poses"], f"{r['rank']} of {r['n_params']}", num(sv[0], ".2e"),
                     num(sv[1], ".2e") if sv.size > 1 else "—", num(r["gap"], ".2e"),
                     num(r["null_cos_theta"], ".12f"), num(r["W_theta_rel"], ".1e")))
    return rows


def adaptation_section(results: Mapping[str, Mapping[str, Any]]) -> str:
    """Adaptive law against the frozen initial estimate, per scenario (report_theory numbers)."""
    rows = []
    for name, r in results.items():
        rows.append((name, num(r["rms_final"]["adaptive"], ".4g"), num(r["rms_final"]["frozen"], ".4g"),
                     num(r["depth_err_0"], ".3f"), num(r["depth_err_end"]["adaptive"], ".3f"),
                     num(r["depth_err_end"]["frozen"], ".3f"),
                     num(r["slowest_tau"]["estimated"], ".4g"), num(r["slowest_tau"]["calibrated"], ".4g")))
    return "\n".join([
        "### 4.5 What adaptation buys", "",
        "The same start and wrong calibration with Θ̂ frozen at Θ̂(0) (u = −kΠ̂ᵀe, no update), "
        "against the adaptive law. Depth error: max_i |ẑ_i − z_i|/z_i. Slowest mode of "
        "kZ⁻¹ΠΠ̂ᵀ at the end of the adaptive run, with Θ̂(end) and with the true Θ (calibrated).", "",
        table(("scenario", "RMS end, adaptive [px]", "RMS end, frozen [px]", "depth error t = 0",
               "depth error end, adaptive", "depth error end, frozen", "slowest τ, Θ̂(end) [s]",
               "slowest τ, calibrated [s]"), rows), "",
        ] + [_adaptation_verdict(name, r) for name, r in results.items()] + [""])


def _adaptation_verdict(name: str, r: Mapping[str, Any]) -> str:
    ra, rf = r["rms_final"]["adaptive"], r["rms_final"]["frozen"]
    gain = (rf - ra) / rf
    da, df = r["depth_err_end"]["adaptive"], r["depth_err_end"]["frozen"]
    te, tc = r["slowest_tau"]["estimated"], r["slowest_tau"]["calibrated"]
    benefit = ("no measurable benefit" if abs(gain) < 0.05 else
               f"{'a' if gain > 0 else 'a negative'} difference of {100 * abs(gain):.0f} %")
    return (f"- {name}: adaptation gives {benefit} in the final RMS error over [0, "
            f"{num(r['T'], '.3g')}] s ({num(ra, '.4g')} against {num(rf, '.4g')} px); the depth "
            f"error ends at {num(da, '.3f')} with adaptation and {num(df, '.3f')} frozen "
            f"({num(da / df, '.2g')}×); with the true Θ the slowest mode is {num(tc, '.4g')} s "
            f"(spread {num(r['spread']['calibrated'], '.2g')}×) against {num(te, '.4g')} s with "
            "Θ̂(end): calibrating does not remove the slow modes, the conditioning of Π sets them.")
