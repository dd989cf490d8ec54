"""The report's sections that come from the other studies: the Monte Carlo sweep, the benchmark
and, from a ``vsgen compare`` folder (``vsgen report --compare DIR``), the paired comparison of
the laws with its conclusion (computed from that folder's ``summary.json``, never typed)."""
from __future__ import annotations

import contextlib
import json
import shutil
from pathlib import Path
from typing import Any

from vsgen.runtime.io.output import RunFolder
from vsgen.studies.report_md import num, table

__all__ = ["monte_carlo", "benchmark", "comparison", "check_compare_dir", "COMPARE_SECTION"]

COMPARE_SECTION = "8. Paired comparison of the control laws"


def monte_carlo(rf: RunFolder, runs: int, T: float | None, scheduler: str | None,
                workers: int | None, progress: bool) -> str:
    """Section 6: the default sweep campaign around S1."""
    from vsgen.studies.sweep import run_campaign
    from vsgen.studies.sweep_spec import build_campaign
    c = build_campaign("S1", runs, seed=1, T=T)
    res = run_campaign(c, rf.path("montecarlo"), scheduler=scheduler, workers=workers,
                       progress=progress)
    with contextlib.suppress(OSError):
        (res.folder / ".lock").unlink()  # nobody else writes inside the report's folder
    st = res.stats
    lo, hi = st["success_rate_95ci"]
    rows = [("runs", st["runs"]), ("success (converged or ok)",
            f"{st['successes']} = {100 * st['success_rate']:.1f} % (95 % CI "
            f"{100 * lo:.1f}–{100 * hi:.1f} %)"),
            ("status counts", ", ".join(f"{k} {v}" for k, v in sorted(st["status_counts"].items())))]
    for key, label in (("t_1px", "time to 1 px"), ("t_05px", "time to 0.5 px")):
        q = st[key]
        rows.append((label, f"median {q['median']:.3g} s, p10 {q['p10']:.3g}, p90 "
                            f"{q['p90']:.3g}, n = {q['n']}" if q.get("n") else "never reached"))
    rows.append(("throughput", f"{num(res.runs_per_minute, '.1f')} runs/min "
                               f"({res.new_runs} runs in {res.wall_s:.1f} s, worker start-up "
                               "included)"))
    dists = ", ".join(f"`{k}` ~ {d.text()}" for k, d in c.dists.items() if d.kind != "const")
    horizon = c.T if c.T is not None else c.base.get("integrator", {}).get("T")
    return (f"`vsgen sweep S1 --runs {c.runs} --seed 1" + (f" --T {c.T:g}" if c.T else "")
            + f"` (default campaign: random starts and calibration errors), T = {horizon} s per "
            f"run. Distributions: {dists}.\n\n" + table(("quantity", "value"), rows)
            + "\n\nTables: [results.csv](montecarlo/results.csv), "
            "[campaign.json](montecarlo/campaign.json).\n\n"
            "![success rate](montecarlo/success_rate.png)\n\n"
            "![convergence times](montecarlo/convergence_times.png)\n\n"
            "![success against each varied quantity](montecarlo/success_vs_varied.png)\n")


def benchmark(quick: bool) -> str:
    """Section 7: the benchmark figures (quick settings)."""
    import importlib.util
    if importlib.util.find_spec("vsgen.studies.bench") is None:
        return "Skipped: `vsgen.studies.bench` does not exist in this installation."
    from vsgen.studies import bench
    if not callable(getattr(bench, "run", None)):
        return "Skipped: `vsgen.studies.bench` exposes no `run()` returning the figures."
    only = ["step", "sim"] if quick else ["derive", "compile", "step", "sim"]
    res = bench.run(quick=True, only=only)
    tg = res.get("targets", {})
    rows = [(k, num(st["median"], ".4g"), num(st["min"], ".4g"), num(st["p75"], ".4g"),
             st["n"], st.get("unit", ""),
             (f"{tg[k]['op']} {tg[k]['limit']:g}: " + ("met" if tg[k]["met"] else "MISSED"))
             if k in tg else "") for k, st in res.get("stats", {}).items()]
    ratios = [(k, num(v, ".4g")) for k, v in res.get("ratios", {}).items()]
    mach = ", ".join(f"{k}: {v}" for k, v in res.get("machine", {}).items())
    notes = "".join(f"\n- {n}" for n in res.get("notes", []))
    return (f"`vsgen.studies.bench.run(quick=True, only={only})`: quick settings (few "
            "repeats, short horizons); `vsgen bench` gives the full figures, and the sweep "
            "throughput is in section 6.\n\n"
            + table(("figure", "median", "min", "p75", "n", "unit", "target"), rows)
            + ("\n\n" + table(("ratio (medians of this run)", "value"), ratios) if ratios else "")
            + f"\n\nMachine: {mach}." + (f"\n\nNotes:{notes}" if notes else ""))


def check_compare_dir(path: str | Path) -> Path:
    """The folder of ``--compare``: a finished ``vsgen compare`` folder, else a FieldError."""
    from vsgen.errors import FieldError
    d = Path(path)
    spec, summ = d / "campaign.json", d / "summary.json"
    if not d.is_dir() or not spec.is_file() or not summ.is_file():
        raise FieldError("--compare", f"{d} is not a vsgen compare folder (it needs "
                                      "campaign.json and summary.json: run `vsgen compare ... "
                                      f"--out {d}` first)")
    try:
        kind = json.loads(spec.read_text(encoding="utf-8")).get("kind")
        json.loads(summ.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise FieldError("--compare", f"{d}: cannot read its campaign.json or summary.json "
                                      f"({e})") from None
    if kind != "compare":
        raise FieldError("--compare", f"{d} holds a {kind or 'sweep'} campaign, not a comparison")
    return d


def comparison(rf: RunFolder, folder: Path) -> str:
    """Section 8: the comparison's facts, conclusion, tables and figures (copied into the report)."""
    from vsgen.studies import compare_md as md
    from vsgen.studies.compare_figures import figure_name
    s: dict[str, Any] = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    out = [f"From the comparison folder `{folder.name}`: `{s.get('command', 'vsgen compare')}` "
           f"({s.get('date')}, {s.get('machine')}, load {s.get('load')}). "
           f"{s['runs']} paired draws per case ("
           + ("nominal: the case as given" if s.get("nominal") else "random starts and "
              "calibration errors") + f"), one gains budget controller.u_max = "
           f"{num(s.get('u_max'), 'g')} rad/s for every law; "
           + ("complete." if s.get("complete") else "**incomplete (interrupted)**."), "",
           "### Conclusion", "", md.conclusion(s), ""]
    for case in s["cases"]:
        out += [f"### {case}", "", md.law_table(s, case), "",
                f"Paired against `{s['baseline']}` on the same draws:", "",
                md.paired_table(s, case), ""]
        src = folder / figure_name(case)
        if src.is_file():
            dest = rf.path(f"compare/{figure_name(case)}")
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dest)
            out += [f"![{case}](compare/{figure_name(case)})", ""]
    return "\n".join(out)
