"""``vsgen sweep``: a resumable Monte Carlo campaign over a scenario, on Dask or local processes.

``vsgen sweep S1 --runs 500 --seed 1 [--vary field=dist ...] [--file sweep.toml] [--out DIR]
[--workers N] [--scheduler tcp://host:8786] [--backend c] [--T 10]``

Everything is checked before any run: the distributions, every sampled row (each row is applied
with ``with_overrides`` and the first invalid one is reported with its field and run index),
the output folder and the scheduler (connected with a short timeout). Runs go to a
``LocalCluster(processes=True, threads_per_worker=1)`` on the local cores, or to an existing
cluster with ``--scheduler`` (both need the ``sweep`` extra); without Dask they go to local
worker processes (:mod:`vsgen.studies.sweep_exec`, which also says what happens when a worker
dies). Each task is :func:`vsgen.studies.sweep_run.run_one` of one row.

The campaign folder holds ``campaign.json`` (the spec), ``results.jsonl`` (the journal, one line
per finished run, appended as runs complete), and, at the end, ``results.csv`` (and
``results.parquet`` with pyarrow), ``summary.json`` and the figures. Running the same command
again with ``--out DIR`` continues an interrupted campaign (or extends it with a larger
``--runs``) without repeating or losing a run; a different spec in the same folder is refused.
"""
from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import os
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vsgen.runtime.io.output import atomic_target, default_out_dir, to_jsonable
from vsgen.runtime.scenario import ScenarioError
from vsgen.studies.interrupts import Terminated, interrupts, stopped_by
from vsgen.studies.sweep_exec import check_scheduler, open_runner
from vsgen.studies.sweep_figures import statistics, write_figures
from vsgen.studies.sweep_run import SUCCESS, Journal, have_parquet, run_one, write_tables
from vsgen.studies.sweep_spec import Campaign, SweepError, build_campaign, load_sweep_file

__all__ = ["sweep_main", "run_campaign", "CampaignResult", "check_folder", "CONNECT_TIMEOUT",
           "Plan", "run_plan", "read_folder", "write_json"]

CONNECT_TIMEOUT = 5.0
SPEC_FILE, JOURNAL_FILE, SUMMARY_FILE, LOCK_FILE = ("campaign.json", "results.jsonl",
                                                    "summary.json", ".lock")


@dataclass
class CampaignResult:
    """What a campaign produced: the folder, every finished record, statistics, timing."""
    folder: Path
    records: list[dict[str, Any]]
    stats: dict[str, Any]
    new_runs: int
    wall_s: float
    complete: bool
    files: list[Path] = field(default_factory=list)

    @property
    def runs_per_minute(self) -> float | None:
        return 60.0 * self.new_runs / self.wall_s if self.new_runs and self.wall_s > 0 else None


# ---------------------------------------------------------------- the folder
def read_folder(out: Path, spec: dict[str, Any], differs: Callable[[dict[str, Any],
                dict[str, Any]], list[str]], what: str = "sweep",
                hint: str = "the same scenario, seed, distributions, backend and T"
                ) -> dict[int, dict[str, Any]]:
    """Finished records of ``out`` (empty if new); refuses a foreign folder or another campaign.

    ``differs(old_spec, new_spec)`` names the spec keys that make them different campaigns.
    Read only: nothing is created or changed here except cutting a torn last journal line.
    """
    if out.exists() and not out.is_dir():
        raise SweepError("--out", f"{out} exists and is not a folder")
    if not out.is_dir() or not any(p.name != LOCK_FILE for p in out.iterdir()):
        return {}
    spec_path = out / SPEC_FILE
    if not spec_path.is_file():
        raise SweepError("--out", f"{out} is not empty and holds no {SPEC_FILE}: not a campaign "
                                  "folder; choose a new folder")
    try:
        old = json.loads(spec_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise SweepError("--out", f"{spec_path} cannot be read ({e})") from None
    diff = differs(old, json.loads(json.dumps(to_jsonable(spec))))
    if diff:
        raise SweepError("--out", f"{out} holds a different campaign (it differs in: "
                                  f"{', '.join(diff)}); refusing to mix them: use a new --out "
                                  f"or {hint}")
    journal = Journal(out / JOURNAL_FILE)
    done = journal.read()
    if journal.torn:
        print(f"vsgen {what}: ignored a torn last line in {out / JOURNAL_FILE}", file=sys.stderr)
    if journal.bad_lines:
        print(f"vsgen {what}: ignored {journal.bad_lines} unreadable line(s) in "
              f"{out / JOURNAL_FILE}; those runs are done again", file=sys.stderr)
    return done


def _sweep_differs(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    return sorted(k for k in set(old) | set(new) if k != "runs" and old.get(k) != new.get(k))


def check_folder(out: Path, campaign: Campaign) -> dict[int, dict[str, Any]]:
    """Finished records of ``out`` for this campaign (empty if new); refuses a foreign folder."""
    done = read_folder(out, campaign.spec(), _sweep_differs)
    for i, rec in done.items():
        if i < len(campaign.rows):
            want = campaign.rows[i]
            if rec.get("seed") != want["seed"] or rec.get("values") != want["values"]:
                raise SweepError("--out", f"{out / JOURNAL_FILE}: run {i} does not match the "
                                          "campaign (seed or values differ); refusing to resume")
    return done


@contextlib.contextmanager
def _locked(out: Path, what: str = "sweep") -> Iterator[None]:
    fh = open(out / LOCK_FILE, "a+")
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise SweepError("--out", f"{out} is in use by another vsgen {what}") from None
        yield  # the file stays: unlinking it would let two sweeps lock different inodes
    finally:
        fh.close()


def write_json(path: Path, obj: Any) -> None:
    """``obj`` as indented JSON at ``path``, atomically."""
    with atomic_target(path) as fh:
        fh.write((json.dumps(to_jsonable(obj), indent=2, sort_keys=True) + "\n").encode())


# ---------------------------------------------------------------- the journaled loop
Finish = Callable[[dict[int, dict[str, Any]], int, float, bool, dict[str, Any]], CampaignResult]


@dataclass
class Plan:
    """What the journaled loop needs from a campaign (a sweep or a comparison).

    ``wanted``: the journal indices this invocation covers (``done`` may hold others);
    ``finish(records, new_runs, wall_s, complete, extra)`` writes the tables and summary."""
    spec: dict[str, Any]
    wanted: list[int]
    done: dict[int, dict[str, Any]]
    task: Callable[[int], dict[str, Any]]
    error_record: Callable[[int, str], dict[str, Any]]
    finish: Finish
    configurations: list[str]
    backend: str
    label: str
    what: str = "sweep"


def _compile(plan: Plan) -> None:
    from vsgen.runtime.backends import BackendError, load_backend
    for conf in plan.configurations:  # compiled once here; a missing compiler fails before a run
        try:
            load_backend(conf, backend=plan.backend)
        except BackendError as e:
            raise SweepError("--backend", str(e)) from None


def _bar(plan: Plan, records: dict[int, dict[str, Any]], stack: contextlib.ExitStack,
         progress: bool) -> Callable[[], None]:
    """A progress bar over ``plan.wanted`` showing the success rate; returns its update."""
    from tqdm.auto import tqdm
    wanted = set(plan.wanted)
    bar = tqdm(total=len(wanted), initial=len(wanted & set(records)), unit="run",
               dynamic_ncols=True, desc=plan.label, disable=not progress, mininterval=0.5)
    stack.callback(bar.close)

    def update() -> None:
        got = [records[i] for i in wanted if i in records]
        ok = sum(1 for r in got if r.get("status") in SUCCESS)
        bar.set_postfix_str(f"success {100.0 * ok / len(got):.1f}% ({ok}/{len(got)})",
                            refresh=False)
        bar.update(1)
    return update


def run_plan(plan: Plan, out: Path, scheduler: str | None, workers: int | None, progress: bool,
             timeout: float, use_dask: bool, task: Callable[[dict[str, Any]], dict[str, Any]]
             ) -> CampaignResult:
    """Run the missing tasks of ``plan`` into ``out``, journaling each as it finishes; an
    interruption still writes the tables and a summary marked incomplete."""
    records = dict(plan.done)
    todo = [i for i in plan.wanted if i not in records]
    extra: dict[str, Any] = {"scheduler": scheduler or "local", "workers": workers}
    if todo:
        _compile(plan)
    t0, new = time.perf_counter(), 0
    with contextlib.ExitStack() as stack:
        locked = out.is_dir()
        if locked:  # an existing folder: refuse a concurrent campaign before starting anything
            stack.enter_context(_locked(out, plan.what))
        runner = stack.enter_context(open_runner(scheduler, workers, timeout, use_dask)) \
            if todo else None
        out.mkdir(parents=True, exist_ok=True)
        if not locked:
            stack.enter_context(_locked(out, plan.what))
        write_json(out / SPEC_FILE, plan.spec)
        journal = Journal(out / JOURNAL_FILE)
        stack.callback(journal.close)
        if runner is None:
            return plan.finish(records, 0, 0.0, True, extra)
        extra.update(workers=runner.workers, executor=runner.name)
        update = _bar(plan, records, stack, progress)
        guard = stack.enter_context(interrupts())
        finished = False
        try:
            results = stack.enter_context(contextlib.closing(runner.results(
                [(i, plan.task(i)) for i in todo], task, plan.error_record)))
            for i, rec in results:
                if i not in records:                     # never journal a run twice
                    with guard.held():                   # journaled and counted, or neither
                        journal.append(rec)
                        records[i] = rec
                        new += 1
                    update()
            done = plan.finish(records, new, time.perf_counter() - t0, True, extra)
            finished = True
            return done
        finally:
            if not finished:     # interrupted (even while finishing) or failed: marked incomplete
                with guard.held(), contextlib.suppress(Exception):
                    plan.finish(records, new, time.perf_counter() - t0, False, extra)


# ---------------------------------------------------------------- the sweep
def _finish(campaign: Campaign, out: Path, records: dict[int, dict[str, Any]],
            new_runs: int, wall: float, complete: bool, extra: dict[str, Any]) -> CampaignResult:
    recs = [records[i] for i in sorted(records) if i < campaign.runs]
    varied = [f for f, d in campaign.dists.items() if d.kind != "const"]
    files = write_tables(recs, list(campaign.dists), out)
    stats = statistics(recs)
    summary = {"complete": complete, "runs_requested": campaign.runs, **stats,
               "new_runs_this_session": new_runs, "wall_s_this_session": wall,
               "runs_per_minute_this_session": 60.0 * new_runs / wall if new_runs and wall else None,
               "parquet": have_parquet(), **extra}
    write_json(out / SUMMARY_FILE, summary)
    files.append(out / SUMMARY_FILE)
    files += write_figures(recs, varied, out, f"{campaign.spec()['scenario']} sweep")
    return CampaignResult(out, recs, stats, new_runs, wall, complete, files)


def _error_record(campaign: Campaign, i: int, reason: str) -> dict[str, Any]:
    row = campaign.rows[i]
    return {"index": i, "seed": row["seed"], "values": row["values"], "status": "error",
            "error": reason[:2000]}


def run_campaign(campaign: Campaign, out: os.PathLike[str] | str, scheduler: str | None = None,
                 workers: int | None = None, progress: bool = True,
                 timeout: float = CONNECT_TIMEOUT, use_dask: bool | None = None,
                 task: Callable[[dict[str, Any]], dict[str, Any]] = run_one) -> CampaignResult:
    """Run (or continue) ``campaign`` into the folder ``out``; see the module docstring.

    ``use_dask`` None: Dask when installed, else local worker processes; ``task`` is the
    function each worker runs on a row (:func:`run_one`; tests pass a faulty one)."""
    out = Path(out)
    dask = check_scheduler(scheduler, use_dask)
    plan = Plan(spec=campaign.spec(), wanted=list(range(campaign.runs)),
                done=check_folder(out, campaign), task=campaign.task,
                error_record=lambda i, why: _error_record(campaign, i, why),
                finish=lambda *a: _finish(campaign, out, *a),
                configurations=[campaign.configuration], backend=campaign.backend,
                label=f"sweep {campaign.spec()['scenario']}")
    return run_plan(plan, out, scheduler, workers, progress, timeout, dask, task)


# ---------------------------------------------------------------- command line
def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="vsgen sweep", description="Resumable Monte Carlo campaign over a scenario, on Dask "
        "(pip install 'vsgen[sweep]') or, without it, on local worker processes.",
        epilog="Distributions: uniform(a,b), normal(mean,std), loguniform(a,b), randint(a,b), "
               "choice(x,y,...), or a constant. Example: --vary estimate.R_c_angle_deg="
               "uniform(0,60) --vary start.q0.5=normal(0.25,0.1) --vary controller.k="
               "loguniform(1e-5,1e-3). Without --vary: random starts and calibration errors.")
    ap.add_argument("scenario", nargs="?", help="built-in name (S1, S2) or scenario file "
                                                "(default: the sweep file's, else S1)")
    ap.add_argument("--runs", type=int, help="number of runs (default 100)")
    ap.add_argument("--seed", type=int, help="campaign seed (default 1)")
    ap.add_argument("--vary", action="append", default=[], metavar="FIELD=DIST",
                    help="a dotted scenario field and its distribution (repeatable)")
    ap.add_argument("--file", help="sweep TOML file (scenario, runs, seed, backend, T, [vary])")
    ap.add_argument("--out", help="campaign folder (default: a new runs/sweep-<scenario>-<time>); "
                                  "an existing campaign folder is continued")
    ap.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    ap.add_argument("--scheduler", help="address of an existing Dask scheduler, "
                                        "e.g. tcp://host:8786 (needs vsgen[sweep])")
    ap.add_argument("--timeout", type=float, default=CONNECT_TIMEOUT,
                    help=f"seconds to reach the scheduler (default {CONNECT_TIMEOUT:g})")
    ap.add_argument("--backend", choices=("c", "casadi", "numpy"), help="default c")
    ap.add_argument("--T", type=float, help="horizon of each run in seconds (default: the "
                                            "scenario's)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def _options(args: argparse.Namespace) -> dict[str, Any]:
    f = load_sweep_file(args.file) if args.file else {}
    scn = f.get("scenario")
    if isinstance(scn, str) and not Path(scn).is_absolute() and (Path(args.file).parent / scn).is_file():
        f["scenario"] = str(Path(args.file).parent / scn)  # relative to the sweep file
    vary = dict(f.get("vary", {}))
    for item in args.vary:
        name, sep, dist = item.partition("=")
        if not sep or not name.strip():
            raise SweepError(item, "--vary needs FIELD=DIST, e.g. estimate.R_c_angle_deg="
                                   "uniform(0,60)")
        vary[name.strip()] = dist.strip()
    pick = lambda a, k, d: a if a is not None else f.get(k, d)  # noqa: E731
    return {"scenario": pick(args.scenario, "scenario", "S1"), "runs": pick(args.runs, "runs", 100),
            "seed": pick(args.seed, "seed", 1), "vary": vary,
            "backend": pick(args.backend, "backend", "c"), "T": pick(args.T, "T", None)}


def _print_summary(res: CampaignResult) -> None:
    st = res.stats
    rate = "n/a" if st["success_rate"] is None else f"{100 * st['success_rate']:.1f} %"
    lo, hi = st["success_rate_95ci"]
    print(f"{res.folder}: {st['runs']} runs, success {st['successes']}/{st['runs']} = {rate} "
          f"(95 % CI {100 * lo:.1f}-{100 * hi:.1f} %)")
    print("  status: " + ", ".join(f"{k} {v}" for k, v in sorted(st["status_counts"].items())))
    for key, label in (("t_1px", "1 px"), ("t_05px", "0.5 px")):
        q = st[key]
        if q.get("n"):
            print(f"  time to {label}: median {q['median']:.2f} s (p10 {q['p10']:.2f}, "
                  f"p90 {q['p90']:.2f}, n = {q['n']})")
    if res.runs_per_minute:
        print(f"  {res.new_runs} new runs in {res.wall_s:.1f} s = {res.runs_per_minute:.1f} "
              "runs/min")


def sweep_main(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    out: Path | None = None
    try:
        opts = _options(args)
        if args.workers is not None and args.workers < 1:
            raise SweepError("--workers", f"must be >= 1, got {args.workers}")
        campaign = build_campaign(**opts)
        out = Path(args.out) if args.out else default_out_dir(f"sweep-{Path(str(opts['scenario'])).stem}")
        with interrupts():
            res = run_campaign(campaign, out, scheduler=args.scheduler, workers=args.workers,
                               progress=not args.no_progress and sys.stderr.isatty(),
                               timeout=args.timeout)
    except (SweepError, ScenarioError) as e:
        print(f"vsgen sweep: {e}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Terminated) as e:
        how, code = stopped_by(e)
        if out is not None and (out / JOURNAL_FILE).exists():
            print(f"vsgen sweep: {how}; finished runs are kept in {out} and summarised as "
                  f"incomplete: run the same command with --out {out} to continue",
                  file=sys.stderr)
        else:
            print(f"vsgen sweep: {how} before any run finished", file=sys.stderr)
        return code
    _print_summary(res)
    return 0
