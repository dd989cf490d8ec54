"""``vsgen bench``: every performance figure of the project, measured in one run.

Each figure is the median over repeats with its spread (min, p25, p75, number of samples);
ratios between routes are taken from medians of the SAME run, and the routes are measured
interleaved (one sample of every route per round) so that a busy phase of a shared machine hits
them alike. With ``--json`` the figures go to stdout as one JSON object (the table to stderr);
without it the table goes to stdout. ``--out FILE`` also writes the JSON. Performance targets
are checked and reported (``targets``), never asserted.

Figures (configuration camera_in_hand, p = 120, S1 of docs/scenarios.md#s1):

* ``derive_s``: ``vsgen.derive.emit.generate(tmpdir)`` (derivation + emission of generated/);
  ``verify_s``: ``vsgen.derive.verify.run()``.
* ``compile_s``: the generated C of camera_in_hand compiled by ``backends.compile.library`` with
  ``-std=c99 -O2 -fPIC -shared`` into a fresh VSGEN_CACHE (so it really compiles);
  ``compile_default_s`` the same with the runtime's default flags (``compile.CFLAGS``).
* ``c_step_us``: ``<prefix>_controller_step`` in a C timing loop (a small program written and
  compiled here, linked against the very library the C backend loads; median of batches of
  10000 calls); ``c_core_us``: the CasADi-generated ``<prefix>_core`` in the same program;
  ``c_rhs_us``, ``c_sim_step_us`` likewise (the full vector field, one RK4 step);
  ``c_step_minus_core_us`` = c_step_us − c_core_us estimates the Γ algebra;
  ``c_step_O2_us`` / ``c_core_O2_us``: the same against the -O2 library of the compile section.
  ``c_step_ctypes_us``: controller_step through ctypes from Python;
  ``ctypes_overhead_us``: ``<prefix>_work_size()`` through ctypes (a trivial call).
* ``casadi_step_us`` / ``numpy_step_us`` (and ``c_api_step_us``): the same step from Python on
  a backend's public API: control + predict + saturation + regressors + numpy
  ``closed_loop.update_terms``. Ratios ``casadi_over_c``, ``numpy_over_c`` (over ``c_step_us``).
* ``sim_c_s``, ``sim_casadi_s``, ``sim_numpy_s``: S1 for 10 s at 1 kHz, RK4, full adaptation
  (``vsgen.runtime.sim.simulation``; backend loaded beforehand). Slow routes run a shorter horizon and
  are extrapolated linearly in the number of steps (setup + run × T/horizon): ``sim_extrapolated``
  says which and by how much. Ratios ``sim_casadi_over_c``, ``sim_numpy_over_c``.
  ``extra.sim_c_python_s`` = sim_c_s − 10 000 × c_sim_step_us: the simulator's own share
  (monitors, logging, summary) beside the kernel's.
* ``simulate_cli_s``: ``vsgen simulate S1 --out DIR --quiet`` in a subprocess (every figure and
  file; the backend already in the cache), ``simulate_cli_no_figures_s`` the same with
  ``--no-figures``, ``simulate_cli_import_s`` the interpreter start and the command's imports;
  ``extra.simulate_cli_breakdown_s`` splits the wall time (start and imports, the run, figures,
  the rest).
* ``sweep_runs_per_min``: throughput of ``vsgen sweep S1 --runs 8`` (its summary.json, local
  cluster start included), when ``vsgen.studies.sweep`` exists; ``sweep_run_s`` one run inside a
  worker; ``extra.sweep_projected_200_runs_s`` projects a 200-run campaign from them.
* ``sweep_200_s`` (section ``sweep_200``, not run by default: it takes minutes; ``--only
  ...,sweep_200`` or ``--all``): ``vsgen sweep S1 --runs 200`` end to end, measured, with
  ``extra.sweep_200_s_profile`` (median and longest run, the runs' share per worker, the rest:
  interpreter and cluster start, tables).

* ``ab_c_step_us``, ``ab_c_sim_step_us`` against ``ab_c_step_other_us``,
  ``ab_c_sim_step_other_us`` (section ``kernel_ab``, only with ``--kernel-against FILE``): the
  generated kernel and another kernel source timed interleaved (:mod:`vsgen.studies.bench_ab`),
  ratios ``ab_c_step_over_other``, ``ab_c_sim_step_over_other``.

Sections are the functions of :data:`SECTION_RUNNERS` (or a ``Bench`` method of the section's
name), run in the order of :data:`SECTIONS`; each records figures with ``Bench.record``,
``Bench.ratio`` and ``Bench.extra`` and reads them back with ``Bench.median``.
"""
from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from vsgen.studies import bench_ab, bench_sections, bench_step
from vsgen.studies.bench_util import _log, _unit, machine, spread

__all__ = ["SECTIONS", "DEFAULT_SECTIONS", "TARGETS", "Bench", "run", "table", "bench_main",
           "spread"]

SECTIONS = ("derive", "compile", "step", "sim", "cli", "sweep", "sweep_200", "kernel_ab")
OPTIONAL = ("sweep_200", "kernel_ab")   # long, or needing an option: only when asked for
DEFAULT_SECTIONS = tuple(s for s in SECTIONS if s not in OPTIONAL)
CONFIG = "camera_in_hand"
SCENARIO = "S1"

# performance targets: key (a figure, a ratio or an extra) -> (operator, limit)
TARGETS = {
    "sim_c_s": ("<=", 0.3),
    "simulate_cli_s": ("<=", 1.2),
    "compile_s": ("<=", 10.0),
    "verify_s": ("<=", 4.0),
    "sweep_200_s": ("<=", 60.0),
    "c_step_floor_ratio": ("<=", 1.8),
    "c_sim_step_floor_ratio": ("<=", 2.0),
    "sim_step_N12_us": ("<=", 250.0),
    "sim_step_N16_us": ("<=", 500.0),
}


class Bench:
    """The figures of one bench run and what the sections share (settings, the -O2 library)."""

    def __init__(self, quick: bool, repeat: int | None, only: list[str], tmp: Path):
        self.quick = quick
        self.repeat_given = repeat is not None
        self.repeat = repeat if repeat is not None else (1 if quick else 3)
        self.batches = max(3, 3 * self.repeat) if repeat is not None else (3 if quick else 9)
        self.only = only
        self.tmp = tmp
        self.stats: dict[str, dict[str, Any]] = {}
        self.ratios: dict[str, float] = {}
        self.extra: dict[str, Any] = {}
        self.notes: list[str] = []
        self.o2_library: Path | None = None
        self.kernel_against: Path | None = None       # the kernel_ab section's other kernel

    # -- bookkeeping ----------------------------------------------------------------------
    def record(self, key: str, samples: list[float], note: str = "") -> None:
        st = spread(samples)
        st["unit"] = _unit(key)
        if note:
            st["note"] = note
        self.stats[key] = st

    def median(self, key: str) -> float | None:
        st = self.stats.get(key)
        return None if st is None else st["median"]

    def ratio(self, name: str, num: str, den: str) -> None:
        a, b = self.median(num), self.median(den)
        if a is not None and b is not None and b > 0:
            self.ratios[name] = a / b

    # -- what several sections use ----------------------------------------------------------
    def _sources(self) -> tuple[list[Path], Path, str]:
        from vsgen.runtime.backends import load_manifest
        man = load_manifest()
        spec = man.config(CONFIG)
        folder = man.root / CONFIG
        return [folder / s for s in spec["c_sources"]], folder, spec["c_prefix"]

    def _s1_state(self, be: Any) -> dict[str, Any]:
        return bench_step.s1_state(be, SCENARIO)


SECTION_RUNNERS: dict[str, Callable[[Bench], None]] = {
    "derive": bench_sections.derive, "compile": bench_sections.compile_, "step": bench_step.step,
    "sim": bench_sections.sim, "cli": bench_sections.cli, "sweep": bench_sections.sweep,
    "sweep_200": bench_sections.sweep_200, "kernel_ab": bench_ab.kernel_ab,
}


# ---------------------------------------------------------------- output
def _fmt(v: float) -> str:
    if v == 0 or not math.isfinite(v):
        return str(v)
    if abs(v) >= 1000:
        return f"{v:,.0f}"
    if abs(v) >= 100:
        return f"{v:.1f}"
    if abs(v) >= 1:
        return f"{v:.3f}"
    return f"{v:.3g}"


def _target_text(t: dict[str, Any]) -> str:
    return f"{t['op']} {t['limit']:g} {'ok' if t['met'] else 'MISSED'}"


def table(result: dict[str, Any]) -> str:
    lines = [f"{'figure':<28} {'median':>9} {'min':>9} {'p25':>9} {'p75':>9} {'n':>4}  unit  target"]
    for key, st in result["stats"].items():
        tgt = _target_text(result["targets"][key]) if key in result["targets"] else ""
        lines.append(f"{key:<28} {_fmt(st['median']):>9} {_fmt(st['min']):>9} {_fmt(st['p25']):>9} "
                     f"{_fmt(st['p75']):>9} {st['n']:>4}  {st['unit']:<5} {tgt}")
    if result["targets"]:
        lines += ["", "performance targets (medians)"]
        lines += [f"  {k:<28} {_fmt(t['value']):>9} {_target_text(t)}"
                  for k, t in result["targets"].items()]
    if result["ratios"]:
        lines += ["", "ratios (medians of this run)"]
        lines += [f"  {k:<28} {_fmt(v):>9}" for k, v in result["ratios"].items()]
    ex = result["extra"]
    if ex:
        lines += ["", "details"]
        lines += [f"  {k}: {f'{v:.3g}' if isinstance(v, float) else v}" for k, v in ex.items()]
    lines += ["", "machine"]
    lines += [f"  {k}: {v}" for k, v in result["machine"].items()]
    lines += ["", "settings: " + ", ".join(f"{k}={v}" for k, v in result["settings"].items())]
    if result["notes"]:
        lines += ["", "notes"] + [f"  - {n}" for n in result["notes"]]
    return "\n".join(lines)


def _targets(b: Bench) -> dict[str, dict[str, Any]]:
    out = {}
    for key, (op, limit) in TARGETS.items():
        m = b.median(key)
        m = b.ratios.get(key, b.extra.get(key)) if m is None else m
        if isinstance(m, (int, float)) and not isinstance(m, bool):
            out[key] = {"value": m, "op": op, "limit": limit,
                        "met": bool(m <= limit if op == "<=" else m >= limit)}
    return out


def _run_sections(b: Bench, only: list[str]) -> None:
    with contextlib.suppress(Exception):   # which generated code was measured
        h = hashlib.sha256()
        for src in sorted(b._sources()[0]):
            h.update(src.read_bytes())
        b.extra["generated_c_sha256"] = h.hexdigest()[:16]
    for section in SECTIONS:           # fixed order: compile before step (the -O2 library)
        if section not in only:
            continue
        runner = SECTION_RUNNERS.get(section)
        try:
            if runner is not None:
                runner(b)
            else:                          # a section added as a Bench method
                getattr(b, section)()
        except Exception as exc:
            b.notes.append(f"section {section} failed: {type(exc).__name__}: {exc}")
            _log(f"section {section} failed: {exc}")


def run(quick: bool = False, repeat: int | None = None, only: list[str] | None = None,
        kernel_against: Path | None = None) -> dict:
    """Run the chosen sections (default :data:`DEFAULT_SECTIONS`); one JSON-serialisable dict.
    ``kernel_against``: the other kernel source of the ``kernel_ab`` section."""
    only = list(only or DEFAULT_SECTIONS)
    from vsgen.runtime.backends.compile import compiler
    try:
        cc = compiler()
    except Exception:
        cc = None
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="vsgen-bench-") as tmp:
        b = Bench(quick, repeat, only, Path(tmp))
        b.kernel_against = kernel_against
        info = machine(cc)
        _run_sections(b, only)
    with contextlib.suppress(OSError, AttributeError):
        info["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
    out: dict[str, Any] = {k: st["median"] for k, st in b.stats.items()}
    out.update(b.ratios)
    if "sim_extrapolated" in b.extra:
        out["sim_extrapolated"] = b.extra["sim_extrapolated"]
    out.update({"stats": b.stats, "ratios": b.ratios, "targets": _targets(b), "extra": b.extra,
                "machine": info, "notes": b.notes,
                "settings": {"quick": quick, "repeat": b.repeat, "micro_batches": b.batches,
                             "only": ",".join(only), "configuration": CONFIG,
                             "scenario": SCENARIO,
                             "bench_wall_s": round(time.perf_counter() - t_start, 1)}})
    return out


def _finite(o: Any) -> Any:
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    if isinstance(o, np.generic):
        return _finite(o.item())
    return o


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="vsgen bench", description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--json", action="store_true",
                    help="print the figures as one JSON object on stdout (the table on stderr)")
    ap.add_argument("--out", type=Path, help="also write the JSON object to this file")
    ap.add_argument("--quick", action="store_true",
                    help="tiny repeat counts and short horizons (a smoke test, not a measurement)")
    ap.add_argument("--repeat", type=int, metavar="N",
                    help="repeats of each slow measurement (default 3, --quick 1); the "
                         "micro-benchmarks take max(3, 3N) batches")
    ap.add_argument("--only", metavar="LIST", default=None,
                    help=f"comma-separated sections among {', '.join(SECTIONS)} (default: "
                         f"{', '.join(DEFAULT_SECTIONS)})")
    ap.add_argument("--all", action="store_true",
                    help="every section, also the long sweep_200 (kernel_ab only with "
                         "--kernel-against)")
    ap.add_argument("--kernel-against", type=Path, metavar="FILE",
                    help="also time the generated kernel against this kernel source "
                         "(a vsgen_<cfg>_kernel.c of the same layout), interleaved: section "
                         "kernel_ab")
    return ap


def _write(path: Path, result: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(result, indent=2, ensure_ascii=False) + "\n")
    os.replace(tmp, path)


def bench_main(argv: list[str]) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    if args.all and args.only:
        ap.error("--all and --only exclude each other")
    only = [s for s in SECTIONS if s != "kernel_ab"] if args.all else \
        [s.strip() for s in (args.only or ",".join(DEFAULT_SECTIONS)).split(",") if s.strip()]
    bad = [s for s in only if s not in SECTIONS]
    if bad or not only:
        ap.error(f"--only: unknown section(s) {', '.join(bad) or '(none given)'}; "
                 f"allowed: {', '.join(SECTIONS)}")
    if args.kernel_against is not None:
        problem = bench_ab.check_kernel_file(args.kernel_against)
        if problem:
            ap.error(f"--kernel-against: {problem}")
        if args.only is None and not args.all:
            only = ["kernel_ab"]
        elif "kernel_ab" not in only:
            only.append("kernel_ab")
    elif "kernel_ab" in only:
        ap.error("--only kernel_ab needs --kernel-against FILE (the other kernel source)")
    if args.repeat is not None and args.repeat < 1:
        ap.error("--repeat must be >= 1")
    result = _finite(run(args.quick, args.repeat, only, args.kernel_against))
    text = table(result)
    if args.json:
        print(text, file=sys.stderr)
        print(json.dumps(result, indent=2, ensure_ascii=False))
    else:
        print(text)
    if args.out:
        _write(args.out, result)
    return 1 if any(n.startswith("section ") for n in result["notes"]) else 0
