"""``vsgen compare``: every law on every case on the same random draws, with intervals and paired
tests, resumable, on Dask like ``vsgen sweep``.

``vsgen compare [CASES...] [--laws a,b,...] [--runs R] [--seed S] [--scheduler ...] --out DIR``
(also ``--u-max``, ``--nominal``, ``--set FIELD=VALUE``, ``--T``, ``--baseline``, ``--workers``,
``--backend``). The draws are those of :mod:`vsgen.studies.compare_spec`; each run is
:func:`vsgen.studies.compare_run.run_pair_member`, executed by the sweep's journaled loop
(:func:`vsgen.studies.sweep.run_plan`: the same runners, journal, lock and atomic writes).

The folder holds ``campaign.json`` (the spec; its ``kind`` is ``compare``), ``results.jsonl``
(one line per finished run), and, at the end, ``results.csv``, ``summary.json`` (the numbers
of :func:`vsgen.studies.compare_stats.summarise` and ``complete``), ``compare.md`` (the tables
and the conclusion) and one figure per case. Running again with the same ``--out`` continues an
interrupted comparison; more ``--runs``, laws or cases extend it without repeating a run (a run's
journal index depends only on its case, law and draw); a different seed, budget, backend,
overrides or draw kind in the same folder is refused, and so is a folder of another command.
"""
from __future__ import annotations

import argparse
import csv
import datetime as _dt
import io
import json
import os
import platform
import shlex
import sys
from pathlib import Path
from typing import Any

from vsgen.runtime.io.output import atomic_target
from vsgen.runtime.scenario import ScenarioError
from vsgen.studies import compare_md as md
from vsgen.studies.compare_figures import figure_name, write_figures
from vsgen.studies.compare_run import FIGURES, run_pair_member
from vsgen.studies.compare_spec import (
    DEFAULT_U_MAX,
    ORACLE_LAWS,
    CompareError,
    Comparison,
    build_comparison,
    parse_laws,
    parse_sets,
    task_index,
)
from vsgen.studies.compare_stats import summarise
from vsgen.studies.interrupts import Terminated, interrupts, stopped_by
from vsgen.studies.sweep import (
    CONNECT_TIMEOUT,
    JOURNAL_FILE,
    SUMMARY_FILE,
    CampaignResult,
    Plan,
    check_scheduler,
    read_folder,
    run_plan,
    write_json,
)
from vsgen.studies.sweep_spec import SweepError

__all__ = ["compare_main", "run_comparison", "check_compare_folder", "MARKDOWN_FILE",
           "DEFAULT_RUNS"]

MARKDOWN_FILE = "compare.md"
DEFAULT_RUNS = 20
_GROWS = ("runs", "laws", "cases")     # spec keys a folder may extend


def _differs(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    if old.get("kind") != "compare":
        return ["kind (the folder holds a sweep campaign, not a comparison)"]
    diff = sorted(k for k in set(old) | set(new) if k not in _GROWS and old.get(k) != new.get(k))
    for c in set(old.get("cases", {})) & set(new.get("cases", {})):
        if old["cases"][c] != new["cases"][c]:
            diff.append(f"cases.{c}")
    return diff


def check_compare_folder(out: Path, cmp_: Comparison) -> tuple[dict[int, dict[str, Any]],
                                                                dict[str, Any]]:
    """Finished records and the old spec (empty if new); refuses another campaign's folder."""
    done = read_folder(out, cmp_.spec(), _differs, "compare",
                       "the same seed, --u-max, --set, --T, --nominal, backend and baseline")
    for rec in done.values():
        case, draw = rec.get("case"), rec.get("draw")
        if case in cmp_.cases and isinstance(draw, int) and draw < cmp_.runs:
            want = cmp_.cases[case].rows[draw]
            if rec.get("seed") != want["seed"] or rec.get("values") != want["values"]:
                raise CompareError("--out", f"{out / JOURNAL_FILE}: {case} draw {draw} does not "
                                            "match this comparison; refusing to resume")
    old = {}
    if (out / "campaign.json").is_file():
        old = json.loads((out / "campaign.json").read_text(encoding="utf-8"))
    return done, old


def _merged_spec(cmp_: Comparison, old: dict[str, Any]) -> dict[str, Any]:
    """The folder's spec: this comparison's, with the cases and laws of earlier invocations."""
    spec = cmp_.spec()
    spec["cases"] = {**old.get("cases", {}), **spec["cases"]}
    spec["laws"] = list(dict.fromkeys([*old.get("laws", []), *spec["laws"]]))
    spec["runs"] = max(int(old.get("runs", 0)), cmp_.runs)
    return spec


def _write_csv(records: list[dict[str, Any]], out: Path) -> Path:
    cols = ["case", "law", "draw", "seed", "status", *FIGURES, "T", "n_events", "wall_s", "error"]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for r in sorted(records, key=lambda r: (r["case"], r["law"], r["draw"])):
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in cols})
    with atomic_target(out / "results.csv") as fh:
        fh.write(buf.getvalue().encode("utf-8"))
    return out / "results.csv"


def _errors(records: list[dict[str, Any]], case: str) -> list[str]:
    """One line per (law, distinct error message) of the case's runs that raised."""
    seen: dict[tuple[str, str], int] = {}
    for r in records:
        if r.get("case") == case and r.get("status") == "error":
            key = (str(r.get("law")), str(r.get("error", ""))[:200])
            seen[key] = seen.get(key, 0) + 1
    return [f"- `{law}`, {n} run(s): {msg}" for (law, msg), n in sorted(seen.items())]


def _markdown(cmp_: Comparison, summary: dict[str, Any], horizons: dict[str, float],
              records: list[dict[str, Any]]) -> str:
    head = [f"# Paired comparison of {len(cmp_.laws)} laws on {', '.join(cmp_.cases)}", "",
            f"- Command: `{summary['command']}`", f"- Date: {summary['date']}; machine: "
            f"{summary['machine']}; load average at the end: {summary['load']}",
            f"- Draws: {cmp_.runs} per case, seed {cmp_.seed}, "
            + ("nominal (the case as given; only the camera noise seed varies)" if cmp_.nominal
               else "random starts and calibration errors (the sweep's default distributions)")
            + "; draw d is the same start, calibration error and noise for every law",
            f"- Gains budget: controller.u_max = {cmp_.u_max:g} rad/s for every law and case; "
            f"each law's own gains as the case gives them; overrides {cmp_.overrides or 'none'}",
            f"- Horizon T: {', '.join(f'{c} {t:g} s' for c, t in horizons.items())}; backend "
            f"{cmp_.backend}; every draw is reported and a failure counts (times: never)",
            f"- Status: {'complete' if summary['complete'] else 'INCOMPLETE (interrupted)'}, "
            f"{summary['runs_found']}/{summary['runs_expected']} runs", "",
            "## Conclusion", "", md.conclusion(summary), ""]
    for c in cmp_.cases:
        head += [f"## {c}", "", md.law_table(summary, c), "",
                 f"Paired against `{summary['baseline']}` (better = lower; p two-sided):", "",
                 md.paired_table(summary, c), ""]
        errors = _errors(records, c)
        if errors:
            head += ["Runs that stopped with an error (counted as failures):", "", *errors, ""]
        head += [f"![{c}]({figure_name(c)})", ""]
    return "\n".join(head)


def _finish(cmp_: Comparison, out: Path, command: str, records: dict[int, dict[str, Any]],
            new: int, wall: float, complete: bool, extra: dict[str, Any]) -> CampaignResult:
    want = {task_index(*k) for k in cmp_.keys()}
    recs = [r for i, r in records.items() if i in want]
    summary = summarise(recs, list(cmp_.cases), list(cmp_.laws), cmp_.runs, cmp_.baseline,
                        ORACLE_LAWS)
    horizons = {c: float(d.base.get("integrator", {}).get("T", 10.0)) for c, d in cmp_.cases.items()}
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    summary.update(complete=complete and summary["runs_found"] == summary["runs_expected"],
                   u_max=cmp_.u_max, seed=cmp_.seed, nominal=cmp_.nominal, horizons=horizons,
                   overrides=cmp_.overrides, command=command, load=load,
                   date=_dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
                   machine=f"{platform.node()} {platform.machine()}, {os.cpu_count()} cores",
                   new_runs_this_session=new, wall_s_this_session=wall, **extra)
    files = [_write_csv(recs, out)]
    write_json(out / SUMMARY_FILE, summary)
    files += write_figures(recs, summary, horizons, out)
    with atomic_target(out / MARKDOWN_FILE) as fh:
        fh.write(_markdown(cmp_, summary, horizons, recs).encode("utf-8"))
    files += [out / SUMMARY_FILE, out / MARKDOWN_FILE]
    return CampaignResult(out, recs, summary, new, wall, summary["complete"], files)


def run_comparison(cmp_: Comparison, out: os.PathLike[str] | str, scheduler: str | None = None,
                   workers: int | None = None, progress: bool = True,
                   timeout: float = CONNECT_TIMEOUT, use_dask: bool | None = None,
                   command: str = "vsgen compare") -> CampaignResult:
    """Run (or continue, or extend) ``cmp_`` into the folder ``out``; see the module docstring."""
    out = Path(out)
    dask = check_scheduler(scheduler, use_dask)
    done, old = check_compare_folder(out, cmp_)
    keys = {task_index(*k): k for k in cmp_.keys()}
    plan = Plan(spec=_merged_spec(cmp_, old), wanted=list(keys), done=done,
                task=lambda i: cmp_.task(*keys[i]),
                error_record=lambda i, why: {**{k: v for k, v in cmp_.task(*keys[i]).items()
                                                if k not in ("scenario", "backend")},
                                             "status": "error", "error": why[:2000]},
                finish=lambda *a: _finish(cmp_, out, command, *a),
                configurations=sorted({c.configuration for c in cmp_.cases.values()}),
                backend=cmp_.backend, label=f"compare {','.join(cmp_.cases)}", what="compare")
    return run_plan(plan, out, scheduler, workers, progress, timeout, dask, run_pair_member)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="vsgen compare", description="Every law on every case on the same draws (paired), "
        "with Wilson and bootstrap intervals and paired sign / Wilcoxon tests.")
    ap.add_argument("cases", nargs="*", metavar="CASES", help="built-in scenario names (default S1)")
    ap.add_argument("--laws", help="comma-separated law names (default: every registered law)")
    ap.add_argument("--runs", type=int, default=DEFAULT_RUNS,
                    help=f"draws per case (default {DEFAULT_RUNS})")
    ap.add_argument("--seed", type=int, default=1, help="seed of the draws (default 1)")
    ap.add_argument("--out", required=True, help="comparison folder (an existing one of the same "
                                                 "comparison is continued or extended)")
    ap.add_argument("--u-max", type=float, default=DEFAULT_U_MAX, dest="u_max",
                    help=f"the joint-rate budget controller.u_max of every law, rad/s "
                         f"(default {DEFAULT_U_MAX:g})")
    ap.add_argument("--nominal", action="store_true", help="run each case as given (only the "
                    "camera noise seed varies between draws)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="a constant override of every case, e.g. integrator.T=5 (repeatable)")
    ap.add_argument("--T", type=float, help="horizon of each run in seconds (= --set integrator.T)")
    ap.add_argument("--baseline", help="the law every other is paired against (default adaptive)")
    ap.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    ap.add_argument("--scheduler", help="address of an existing Dask scheduler (needs vsgen[sweep])")
    ap.add_argument("--timeout", type=float, default=CONNECT_TIMEOUT, help="seconds to reach it")
    ap.add_argument("--backend", choices=("c", "casadi", "numpy"), default="c", help="default c")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def _build(args: argparse.Namespace) -> Comparison:
    if args.workers is not None and args.workers < 1:
        raise CompareError("--workers", f"must be >= 1, got {args.workers}")
    sets = parse_sets(args.set)
    if args.T is not None:
        if not args.T > 0:
            raise CompareError("--T", f"must be a positive number of seconds, got {args.T}")
        sets["integrator.T"] = float(args.T)
    return build_comparison(args.cases, parse_laws(args.laws), args.runs, args.seed,
                            args.backend, args.u_max, args.nominal, sets, args.baseline)


def compare_main(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    out = Path(args.out)
    try:
        with interrupts():
            res = run_comparison(_build(args), out, args.scheduler, args.workers,
                                 not args.no_progress and sys.stderr.isatty(), args.timeout,
                                 command="vsgen compare " + shlex.join(argv))
    except (SweepError, ScenarioError) as e:
        if type(e) is SweepError:        # raised by the shared sweep executor: say compare
            e = CompareError(e.field, e.detail)
        print(f"vsgen compare: {e}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Terminated) as e:
        kept = (out / JOURNAL_FILE).exists()
        how, code = stopped_by(e)
        print(f"vsgen compare: {how}; " + (f"finished runs are kept in {out} and summarised as "
              "incomplete: run the same command to continue" if kept else "no run had finished"),
              file=sys.stderr)
        return code
    print(f"{res.folder}: {res.stats['runs_found']}/{res.stats['runs_expected']} runs "
          f"({res.new_runs} new in {res.wall_s:.0f} s)")
    print(md.conclusion(res.stats))
    return 0
