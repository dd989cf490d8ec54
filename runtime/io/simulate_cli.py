"""``vsgen simulate`` and ``vsgen scenario``.

``vsgen simulate [SCENARIO] [options]`` runs one scenario in closed loop and writes a run folder
(atomically, :class:`~vsgen.runtime.io.output.RunFolder`):

* ``trajectory.npz``: the logged arrays (:data:`~vsgen.runtime.sim.simulation.TRAJECTORY_KEYS`);
* ``summary.json``: status, RMS figures, times to 1/0.5/0.1 px, monitors and events;
* ``scenario.json``: the fully resolved scenario (``Scenario.to_dict()``, ``controller.law`` the
  controller that ran), plus a ``run`` table (backend, controller, vsgen version) that
  ``vsgen simulate scenario.json`` ignores, so any run can be repeated from its folder alone;
* the figures of :func:`~vsgen.runtime.io.plots.write_figures` (unless ``--no-figures``).

SCENARIO (default S1) is a built-in name (S1, S2), a ``.toml`` input file or a resolved
``scenario.json`` of an earlier run. Every input is validated before the run starts (a bad one:
``vsgen simulate: <message>`` on stderr, exit 2). Exit codes: 0 the run finished and was
written (whatever its status: read ``summary.json``), 1 a backend or internal failure, 2 bad
input, a log that would not fit memory or disk (``--log-every K`` keeps every K-th sample; the
monitors still see all), or a file-system error (one line naming the path and the cause),
130 interrupted by Ctrl-C and 143 by SIGTERM (the loop stops, everything up to then is written
and the folder is left as ``<out>.partial`` with a ``PARTIAL`` marker). Without ``--out`` the
folder ``runs/<scenario>-<date>-<time>`` gets a ``-2``, ``-3``, ... suffix if another run took
the name.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

from vsgen.errors import EXIT_CTRL_C, EXIT_SIGTERM
from vsgen.runtime import laws
from vsgen.runtime import scenario as sc
from vsgen.runtime.io.cli_args import ArgumentError, Parser, guarded, streams
from vsgen.runtime.io.output import OutputError, RunFolder, default_out_dir
from vsgen.runtime.io.signals import sigterm_stops
from vsgen.runtime.scenario import METHODS, Scenario, ScenarioError
from vsgen.runtime.sim.resources import check_fits
from vsgen.runtime.sim.simulation import BACKENDS, SimResult, Simulation

__all__ = ["simulate_main", "scenario_main", "format_summary", "load_source", "write_run",
           "parse_set"]

RUN_KEY = "run"  # extra table of scenario.json, stripped again when it is loaded here






def _parser() -> Parser:
    p = Parser(prog="vsgen simulate", description="Run a scenario in closed loop and write a "
                "run folder (trajectory.npz, summary.json, scenario.json, figures).")
    p.add_argument("scenario", nargs="?", default="S1",
                   help="built-in name (S1, S2), a .toml file, or a scenario.json of an earlier "
                        "run (default: S1)")
    p.add_argument("--backend", choices=BACKENDS, default="c",
                   help="generated code to run on (default: c)")
    p.add_argument("--controller", choices=laws.names(), default=None,
                   help="control law (default: the scenario's controller.law)")
    p.add_argument("--out", default=None,
                   help="output folder (default: a new runs/<scenario>-<date>-<time>)")
    p.add_argument("--force", action="store_true",
                   help="replace an existing non-empty output folder once the run has finished")
    p.add_argument("--T", type=float, default=None, metavar="SECONDS", help="horizon")
    p.add_argument("--dt", type=float, default=None, help="fixed step (s)")
    p.add_argument("--method", choices=METHODS, default=None, help="integrator")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override a scenario field by its dotted name, e.g. controller.k=4e-4 "
                        "or start.q0.5=0.8 (VALUE is JSON, else a string); repeatable")
    p.add_argument("--log-every", type=int, default=1, metavar="K",
                   help="log every K-th sample (and the last); the monitors and the summary "
                        "still see every sample (default: 1)")
    p.add_argument("--no-figures", action="store_true", help="do not draw the PNG figures")
    p.add_argument("--generated", default=None, metavar="DIR",
                   help="generated code from DIR (`vsgen derive --out DIR ...`); default: the "
                        "package's for 4 points and 6 joints, else the user cache (derived "
                        "there once when missing)")
    p.add_argument("--allow-modified", action="store_true",
                   help="run even if generated files differ from the sha256 sums of their "
                        "manifest (summary.json's provenance lists them)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar, and only a one-line summary")
    return p


def parse_set(items: Sequence[str]) -> dict[str, Any]:
    """``["a.b=1", "c=auto"]`` → ``{"a.b": 1, "c": "auto"}`` (values JSON, else strings)."""
    out: dict[str, Any] = {}
    for item in items:
        name, sep, raw = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ArgumentError(f"--set needs FIELD=VALUE, got {item!r}")
        raw = raw.strip()
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        out[name] = value
    return out


def load_source(source: str) -> Scenario:
    """A built-in name, a .toml, or a .json (resolved form; its ``run`` table is ignored)."""
    path = Path(source)
    if path.suffix.lower() == ".json" and path.is_file():
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise ScenarioError("file", f"{str(path)!r} is not valid JSON: {e}") from None
        if isinstance(data, dict):
            data.pop(RUN_KEY, None)
        try:
            return sc.load(data)
        except ScenarioError as e:
            raise ScenarioError(e.field, f"{e.detail} (in {str(path)!r})") from None
    return sc.load(source)


def _fmt_t(x: float | None) -> str:
    return "never" if x is None else f"{x:.3f} s"


def _fmt(x: float | None, unit: str = "", spec: str = ".4g") -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) \
        else f"{x:{spec}}{unit}"


def format_summary(summary: dict[str, Any], folder: Path | None = None,
                   max_events: int = 8) -> str:
    """The one-screen summary printed at the end of a run."""
    s = summary
    ok = "success" if s.get("success") else "NOT a success"
    lines = [
        f"{s['scenario']} ({s['configuration']}), controller {s['controller']}, backend "
        f"{s['backend']}, {s['method']} dt = {s['dt']:g} s, T = {s['T']:g} s",
        f"status        {s['status']}  ({ok})",
        f"time to 1 px  {_fmt_t(s['t_1px'])}    to 0.5 px {_fmt_t(s['t_05px'])}    "
        f"to 0.1 px {_fmt_t(s['t_01px'])}",
        f"RMS error     {_fmt(s['rms_initial'], ' px')} -> {_fmt(s['rms_final'], ' px')} "
        f"at t = {s['t_end']:.3f} s  (per point)",
        f"prediction    {_fmt(s['pred_rms_initial'], ' px')} -> "
        f"{_fmt(s['pred_rms_final'], ' px')}",
        f"max |u|       {_fmt(s['max_abs_u'], ' rad/s')}    min z_hat "
        f"{_fmt(s['min_z_hat'], ' m')}    min z {_fmt(s['min_z'], ' m')}",
    ]
    if s.get("pose_error_m") is not None or s.get("max_retreat_m") is not None:
        lines.append(f"pose error    {_fmt(s.get('pose_error_m'), ' m')} "
                     f"{_fmt(s.get('pose_error_deg'), ' deg')}    joint error "
                     f"{_fmt(s.get('joint_error_rad'), ' rad')}    max retreat "
                     f"{_fmt(s.get('max_retreat_m'), ' m')}    saturated "
                     f"{_fmt(s.get('saturated_fraction'))}    joint-limit hits "
                     f"{s.get('joint_limit_hits', 0)}")
    if s.get("v_increases") is not None:
        lines.append(f"V increases   {s['v_increases']}    projection steps "
                     f"{s['projection_steps']}    sign flips {s['sign_flips']}")
    evs = s.get("events") or []
    counts = s.get("event_counts") or {}
    if evs:
        lines.append(f"events        {sum(counts.values()) or len(evs)}: " + ", ".join(
            f"{k} x{v}" for k, v in sorted(counts.items())))
        for ev in evs[:max_events]:
            pt = f" [point {ev['point']}]" if "point" in ev else ""
            lines.append(f"  t = {ev['time']:7.3f} s  {ev['kind']}{pt}: {ev['detail']}")
        if len(evs) > max_events:
            lines.append(f"  ... {len(evs) - max_events} more in summary.json")
    else:
        lines.append("events        none")
    lines.append(f"wall time     {s['wall_s']:.2f} s for {s['steps']} steps")
    if folder is not None:
        lines.append(f"output        {folder}")
    return "\n".join(lines)


def write_run(rf: RunFolder, result: SimResult, figures: bool = True,
              drawer: Any = None) -> list[str]:
    """Write trajectory.npz, summary.json, scenario.json and the figures into ``rf``; the
    figures by ``drawer`` (a :class:`~vsgen.runtime.io.figure_jobs.Drawer` started before the
    run: it draws while the other files are written) or else here.

    Returns problems that did not stop the writing (a figure that failed: the folder is then
    marked partial by the caller)."""
    from vsgen.runtime.io import figure_jobs  # matplotlib only where the figures are drawn
    problems: list[str] = []
    drawing = figures and bool(result.trajectory["t"].size)
    try:
        if drawing and drawer is not None:
            drawer.start(*figure_jobs.run_info(result), rf.partial_path)
        rf.write_npz("trajectory.npz", **result.trajectory)
        rf.write_json("summary.json", result.summary)
        d = result.scenario.to_dict()
        d["controller"]["law"] = result.law
        from vsgen import __version__  # read once, from the installed metadata
        d[RUN_KEY] = {"backend": result.backend, "controller": result.law, "vsgen": __version__,
                      "status": result.status}
        rf.write_json("scenario.json", d)
        if drawing:
            problems += (drawer.finish() if drawer is not None else
                         figure_jobs.draw(*figure_jobs.run_info(result), rf.partial_path))
    except BaseException:
        if drawer is not None:
            drawer.close()          # stopped and waited for before the folder is finalised
        raise
    return problems


def simulate_main(argv: Sequence[str] | None = None, stdout: TextIO | None = None,
                  stderr: TextIO | None = None) -> int:
    """``vsgen simulate``; returns the exit code (see the module docstring)."""
    argv, out, err = streams(argv, stdout, stderr)
    ready, code = guarded(_parser(), argv, out, err, _prepare, backend_of=lambda a: a.backend)
    if ready is None:
        return code or 0
    args, rf, sim = ready
    progress = not args.quiet and bool(getattr(sys.stderr, "isatty", lambda: False)())
    drawer = None
    if not args.no_figures:
        from vsgen.runtime.io.figure_jobs import Drawer
        drawer = Drawer(sim.scenario.configuration)   # imports matplotlib during the run
    with sigterm_stops() as term:
        try:
            result, problems = _run_into(rf, sim, progress, term, drawer)
        except KeyboardInterrupt:
            err.write(f"vsgen simulate: interrupted while writing; partial results in "
                      f"{rf.partial_path}\n")
            return EXIT_SIGTERM if term.received else EXIT_CTRL_C
        except OutputError as e:
            kept = f"; what was written is in {rf.partial_path}" if rf.partial_path.is_dir() \
                else ""
            err.write(f"vsgen simulate: {e}{kept}\n")
            return 2
        finally:
            if drawer is not None:
                drawer.close()
    location = rf.location
    if args.quiet:
        out.write(f"{result.status}: rms {_fmt(result.summary['rms_final'], ' px')} -> "
                  f"{location}\n")
    else:
        out.write(format_summary(result.summary, location) + "\n")
    for pr in problems:
        err.write(f"vsgen simulate: {pr}\n")
    if result.status == "interrupted" or term.received:
        how = "terminated (SIGTERM)" if term.received else "interrupted"
        err.write(f"vsgen simulate: {how}; partial results in {location}\n")
        return EXIT_SIGTERM if term.received else EXIT_CTRL_C
    return 1 if problems else 0


def _prepare(args: argparse.Namespace) -> tuple[argparse.Namespace, RunFolder, Simulation]:
    """Everything checked before a run: scenario, overrides, output folder, backend, and that
    the log fits memory and disk (nothing is created yet)."""
    overrides = parse_set(args.set)
    for name, val in (("integrator.T", args.T), ("integrator.dt", args.dt),
                      ("integrator.method", args.method), ("controller.law", args.controller)):
        if val is not None:
            overrides[name] = val
    scen = load_source(args.scenario)
    if overrides:
        scen = sc.with_overrides(scen, overrides)
    if args.log_every < 1:
        raise ArgumentError(f"--log-every must be a positive integer, got {args.log_every}")
    folder = Path(args.out) if args.out else default_out_dir(scen.name, "runs")
    rf = RunFolder(folder, force=args.force, unique=not args.out)
    from vsgen.runtime.backends import load_backend  # compiled on demand
    backend = load_backend(scen.configuration, args.backend, allow_modified=args.allow_modified,
                           n_points=scen.n_points, n_joints=len(scen.q0),
                           generated=args.generated)
    sim = Simulation(scen, backend, log_every=args.log_every)
    check_fits(sim.log_size(), sim.n_steps, sim.log_every, scen.n_points, sim.theta.size,
               folder.parent)
    return args, rf, sim


def _run_into(rf: RunFolder, sim: Simulation, progress: bool, term: Any,
              drawer: Any) -> tuple[SimResult, list[str]]:
    """Run ``sim`` and write it into ``rf`` (the figures by ``drawer``, none without); an
    interrupted run is marked partial."""
    with rf:
        result = sim.run(progress=progress, stop_event=term)
        problems = write_run(rf, result, figures=drawer is not None, drawer=drawer)
        if result.status == "interrupted":
            who = "SIGTERM" if term.received else "the user (Ctrl-C)"
            rf.mark_partial(f"interrupted by {who} at t = {result.summary['t_end']:.3f} s "
                            f"(of {result.summary['T']:g} s); everything up to then is here")
        elif problems:
            rf.mark_partial("; ".join(problems))
    return result, problems


def scenario_main(argv: Sequence[str] | None = None, stdout: TextIO | None = None,
                  stderr: TextIO | None = None) -> int:
    """``vsgen scenario NAME``: print a built-in scenario's TOML (``> my.toml`` to edit it)."""
    out, err = stdout or sys.stdout, stderr or sys.stderr
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "new":
        from vsgen.runtime.io.scenario_cli import new_main
        return new_main(argv[1:], out, err)
    usage = ("usage: vsgen scenario NAME | --list | new --help\n\nPrint a built-in scenario as TOML, e.g. "
             "'vsgen scenario S1 > my.toml', then 'vsgen simulate my.toml'.\n"
             f"built-in scenarios: {', '.join(sc.BUILTIN)}\n")
    if not argv or argv[0] in ("-h", "--help"):
        (out if argv else err).write(usage)
        return 0 if argv else 2
    if argv == ["--list"]:
        width = max(map(len, sc.BUILTIN))
        for name, text in sc.builtin_descriptions().items():
            out.write(f"{name:<{width}}  {text}\n")
        return 0
    if len(argv) > 1:
        err.write(f"{usage}vsgen scenario: expected one name, got {len(argv)} arguments\n")
        return 2
    try:
        text = sc.builtin_toml(argv[0])
    except ScenarioError as e:
        err.write(f"vsgen scenario: {e.detail}\n")
        return 2
    out.write(text)
    return 0
