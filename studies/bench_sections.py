"""The sections of ``vsgen bench`` that time whole commands and runs: ``derive`` (derivation,
verification), ``compile``, ``sim`` (S1 on each backend), ``cli`` (``vsgen simulate S1`` as a
user waits for it), ``sweep`` (a short campaign's throughput) and the optional ``sweep_200``
(200 runs of S1). Keys and rules in :mod:`vsgen.studies.bench`."""
from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vsgen.studies.bench_util import O2_FLAGS, _env, _log

if TYPE_CHECKING:
    from vsgen.studies.bench import Bench

__all__ = ["derive", "compile_", "sim", "cli", "sweep", "sweep_200"]

SCENARIO = "S1"


def _timed(fn: Any) -> tuple[float, Any]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def derive(b: Bench) -> None:
    """``derive_s`` (emit.generate into a temporary folder) and ``verify_s`` (verify.run())."""
    from vsgen.derive import emit, verify
    samples = []
    for r in range(b.repeat):
        _log(f"derive {r + 1}/{b.repeat}: emit.generate(tmpdir)")
        with tempfile.TemporaryDirectory(prefix="vsgen-bench-derive-", dir=b.tmp) as d:
            samples.append(_timed(lambda d=d: emit.generate(Path(d) / "generated"))[0])
    b.record("derive_s", samples, "vsgen.derive.emit.generate(tmpdir), both configurations")
    samples, results = [], []
    for r in range(b.repeat):
        _log(f"verify {r + 1}/{b.repeat}: verify.run()")
        wall, (results, _) = _timed(verify.run)
        samples.append(wall)
    failed = [r.identity for r in results if not r.passed]
    b.extra["verify_checks"] = len(results)
    b.extra["verify_failed"] = len(failed)
    if failed:
        b.notes.append(f"verify: {len(failed)} check(s) FAILED: {', '.join(failed[:5])}")
    b.record("verify_s", samples, f"vsgen.derive.verify.run(), {len(results)} checks")


def compile_(b: Bench) -> None:
    """``compile_s`` (-O2) and ``compile_default_s`` (the runtime's flags), fresh caches."""
    from vsgen.runtime.backends.compile import CFLAGS, library
    from vsgen.studies.bench import CONFIG
    sources, folder, prefix = b._sources()
    o2: list[float] = []
    default: list[float] = []
    for r in range(b.repeat):
        for flags, out in ((O2_FLAGS, o2), (CFLAGS, default)):
            _log(f"compile {r + 1}/{b.repeat}: {' '.join(flags)}")
            with tempfile.TemporaryDirectory(prefix="vsgen-bench-cache-", dir=b.tmp) as cache:
                with _env("VSGEN_CACHE", cache):
                    wall, lib = _timed(lambda flags=flags: library(sources, folder, prefix,
                                                                   list(flags)))
                    out.append(wall)
                if flags is O2_FLAGS and r == b.repeat - 1:
                    keep = b.tmp / "libO2.so"
                    shutil.copy2(lib, keep)
                    b.o2_library = keep
    b.record("compile_s", o2, f"{CONFIG}, {' '.join(O2_FLAGS)}, fresh cache")
    b.record("compile_default_s", default, f"{CONFIG}, runtime default flags, fresh cache")
    b.ratio("compile_default_over_O2", "compile_default_s", "compile_s")


def _sim_routes(b: Bench, s: Any, T: float) -> dict[str, tuple[Any, Any, float]]:
    from vsgen.runtime import scenario as sc
    from vsgen.runtime.backends import load_backend
    from vsgen.studies.bench import CONFIG
    horizons = {"c": 0.5 if b.quick else T, "casadi": 0.05 if b.quick else 0.5,
                "numpy": 0.05 if b.quick else 0.5}
    routes: dict[str, tuple[Any, Any, float]] = {}
    for route, h in horizons.items():
        try:
            be = load_backend(CONFIG, route)
        except Exception as exc:
            b.notes.append(f"sim_{route}_s: backend unavailable: {exc}")
            continue
        routes[route] = (be, s if h == T else sc.replace(s, integrator__T=h), T / h)
    return routes


def sim(b: Bench) -> None:
    """``sim_<route>_s``: S1 for 10 s (slow routes extrapolated), and the C run's Python share."""
    from vsgen.runtime import scenario as sc
    from vsgen.runtime.sim.simulation import Simulation
    s = sc.load(SCENARIO)
    T = float(s.integrator.T)
    b.extra["sim_driver"] = "Simulation(...).run(), backend loaded beforehand"
    routes = _sim_routes(b, s, T)
    samples: dict[str, list[float]] = {r: [] for r in routes}
    for rep in range(b.repeat):             # interleaved: c, casadi, numpy, c, ...
        for route, (be, s_h, factor) in routes.items():
            _log(f"sim {route} {rep + 1}/{b.repeat}: S1, {s_h.integrator.T:g} s of {T:g} s")
            setup, simu = _timed(lambda be=be, s_h=s_h: Simulation(s_h, backend=be))
            run, res = _timed(simu.run)
            samples[route].append(setup + run * factor)
            b.extra[f"sim_{route}_status"] = res.summary.get("status")
            b.extra[f"sim_{route}_steps_run"] = simu.n_steps
    extrapolated: dict[str, Any] = {}
    for route, (_be, s_h, factor) in routes.items():
        note = f"S1 {T:g} s at dt = {s.integrator.dt:g}, {s.integrator.method}"
        if factor != 1.0:
            extrapolated[route] = {"horizon_s": s_h.integrator.T, "factor": factor,
                                   "rule": "setup + run time × T/horizon"}
            note += f" (extrapolated ×{factor:g} from {s_h.integrator.T:g} s)"
        b.record(f"sim_{route}_s", samples[route], note)
    b.extra["sim_extrapolated"] = extrapolated or False
    b.ratio("sim_casadi_over_c", "sim_casadi_s", "sim_c_s")
    b.ratio("sim_numpy_over_c", "sim_numpy_s", "sim_c_s")
    n = round(T / s.integrator.dt)
    for key, what in (("c_sim_step_us", "kernel"), ("c_sim_step_ctypes_us", "ctypes")):
        if key in b.stats:   # what 10 000 RK4 steps cost without the simulator around them
            b.extra[f"sim_c_{what}_floor_s"] = b.median(key) * 1e-6 * n
    if "sim_c_kernel_floor_s" in b.extra and "sim_c_s" in b.stats and not b.quick:
        b.extra["sim_c_python_s"] = b.median("sim_c_s") - b.extra["sim_c_kernel_floor_s"]


def _command(argv: list[str], cwd: Path) -> tuple[float, subprocess.CompletedProcess[str]]:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, *argv], cwd=cwd, capture_output=True, text=True)
    return time.perf_counter() - t0, proc


def cli(b: Bench) -> None:
    """``simulate_cli_s``: ``vsgen simulate S1 --out DIR`` in a subprocess, every figure and
    file included; beside it the same without figures and the bare import of the command, so
    that the differences show where the time goes (interleaved rounds, medians)."""
    T = ["--T", "1"] if b.quick else []
    kinds = {"simulate_cli_s": [], "simulate_cli_no_figures_s": ["--no-figures"]}
    walls: dict[str, list[float]] = {k: [] for k in [*kinds, "simulate_cli_import_s"]}
    run_s: dict[str, list[float]] = {k: [] for k in kinds}
    with tempfile.TemporaryDirectory(prefix="vsgen-bench-cli-", dir=b.tmp) as d:
        root = Path(d)
        _command(["-m", "vsgen.cli", "simulate", SCENARIO, *T, "--quiet", "--no-figures",
                  "--out", str(root / "warm")], root)          # compiles into the cache once
        for r in range(b.repeat):
            _log(f"cli {r + 1}/{b.repeat}: vsgen simulate {SCENARIO} {' '.join(T)}")
            for key, extra in kinds.items():
                out = root / f"{key}-{r}"
                wall, proc = _command(["-m", "vsgen.cli", "simulate", SCENARIO, *T, "--quiet",
                                       *extra, "--out", str(out)], root)
                if proc.returncode != 0:
                    b.notes.append(f"{key}: exit {proc.returncode}: {proc.stderr.strip()[-300:]}")
                    return
                walls[key].append(wall)
                run_s[key].append(json.loads((out / "summary.json").read_text())["wall_s"])
                shutil.rmtree(out, ignore_errors=True)
            walls["simulate_cli_import_s"].append(_command(
                ["-c", "import vsgen.cli, vsgen.runtime.io.simulate_cli"], root)[0])
    what = f"`vsgen simulate {' '.join([SCENARIO, *T])} --out DIR --quiet` (subprocess)"
    b.record("simulate_cli_s", walls["simulate_cli_s"], f"{what}, every figure and file")
    b.record("simulate_cli_no_figures_s", walls["simulate_cli_no_figures_s"],
             f"{what} --no-figures")
    b.record("simulate_cli_import_s", walls["simulate_cli_import_s"],
             "python start + import of the command (no run)")
    b.extra["simulate_cli_breakdown_s"] = _cli_breakdown(b, run_s)


def _median(xs: list[float]) -> float:
    return sorted(xs)[len(xs) // 2]


def _cli_breakdown(b: Bench, run_s: dict[str, list[float]]) -> dict[str, float]:
    """Where the command's time goes: start and imports, the run (summary wall_s, without
    figures), the rest of a run without figures, and what drawing the figures adds (the run
    itself slows while matplotlib is imported beside it: ``run_with_figures``)."""
    full, bare = b.median("simulate_cli_s") or 0.0, b.median("simulate_cli_no_figures_s") or 0.0
    start, run = b.median("simulate_cli_import_s") or 0.0, _median(run_s["simulate_cli_no_figures_s"])
    return {"start_and_import": start, "run": run, "rest (backend load, checks, files)":
            bare - start - run, "figures": full - bare,
            "run_with_figures": _median(run_s["simulate_cli_s"])}


def _campaign(b: Bench, runs: int, T: list[str], root: Path) -> tuple[float, dict[str, Any],
                                                                      list[float]] | None:
    """One ``vsgen sweep`` in a subprocess: (wall, summary.json, per-run wall_s) or None."""
    folder = root / "sweep"
    wall, proc = _command(["-m", "vsgen.cli", "sweep", SCENARIO, "--runs", str(runs),
                           "--seed", "1", *T, "--out", str(folder), "--no-progress"], root)
    if proc.returncode != 0:
        msg = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["?"]
        b.extra["sweep"] = f"failed (exit {proc.returncode}): {msg[0]}"
        b.notes.append(f"sweep ({runs} runs): `vsgen sweep` failed: {msg[0]}")
        return None
    summary = folder / "summary.json"
    sm = json.loads(summary.read_text()) if summary.exists() else {}
    per_run: list[float] = []
    journal = folder / "results.jsonl"
    if journal.exists():
        for line in journal.read_text().splitlines():
            with contextlib.suppress(ValueError, TypeError):
                w = json.loads(line).get("wall_s")
                if w:
                    per_run.append(float(w))
    return wall, sm, per_run


def sweep(b: Bench) -> None:
    """``sweep_runs_per_min`` of ``vsgen sweep S1 --runs 8`` and ``sweep_run_s`` (one run)."""
    runs, T = (2, ["--T", "1"]) if b.quick else (8, [])
    campaign, command, per_run, workers = [], [], [], None
    for r in range(b.repeat):
        _log(f"sweep {r + 1}/{b.repeat}: {runs} runs of S1")
        with tempfile.TemporaryDirectory(prefix="vsgen-bench-sweep-", dir=b.tmp) as d:
            got = _campaign(b, runs, T, Path(d))
        if got is None:
            return
        wall, sm, walls = got
        command.append(runs / wall * 60.0)
        if sm.get("runs_per_minute_this_session"):
            campaign.append(float(sm["runs_per_minute_this_session"]))
        workers = sm.get("workers") or workers
        per_run += walls
    cmd = f"`vsgen sweep S1 --runs {runs} --seed 1{' --T 1' if b.quick else ''}`"
    if campaign:
        b.record("sweep_runs_per_min", campaign,
                 f"{cmd}: campaign throughput (summary.json, local cluster start included)")
        b.record("sweep_command_runs_per_min", command, f"{cmd}: wall of the whole command")
    else:
        b.record("sweep_runs_per_min", command, f"{cmd}: wall of the whole command")
    if per_run and not b.quick:
        b.record("sweep_run_s", per_run, "one S1 run inside a worker (results.jsonl wall_s)")
        w = int(workers or os.cpu_count() or 1)
        total_s = runs / b.median("sweep_runs_per_min") * 60.0
        overhead = max(0.0, total_s - runs * b.median("sweep_run_s") / w)
        b.extra["sweep_workers"] = w
        b.extra["sweep_projected_200_runs_s"] = overhead + 200 * b.median("sweep_run_s") / w
        b.extra["sweep_projection"] = "campaign start + 200 × median run / workers"
    b.extra["sweep"] = f"{cmd} in a subprocess, {b.repeat} campaign(s)"


def sweep_200(b: Bench) -> None:
    """``sweep_200_s``: ``vsgen sweep S1 --runs 200`` end to end on the local cores (a
    campaign of several minutes: one repeat unless ``--repeat``; --quick: 4 runs of 1 s,
    recorded as ``sweep_quick_s``, not as the 200-run figure)."""
    runs, T, key = (4, ["--T", "1"], "sweep_quick_s") if b.quick else (200, [], "sweep_200_s")
    walls, per_run, sm = [], [], {}
    for r in range(b.repeat if b.repeat_given else 1):
        _log(f"sweep_200 {r + 1}: {runs} runs of S1 (end to end)")
        with tempfile.TemporaryDirectory(prefix="vsgen-bench-sweep200-", dir=b.tmp) as d:
            got = _campaign(b, runs, T, Path(d))
        if got is None:
            return
        walls.append(got[0])
        sm = got[1]
        per_run += got[2]
    b.record(key, walls, f"`vsgen sweep S1 --runs {runs} --seed 1 {' '.join(T)}` end to end "
                         "(subprocess: start, local cluster, runs, tables)")
    if per_run:
        per_run.sort()
        w = int(sm.get("workers") or os.cpu_count() or 1)
        med = per_run[len(per_run) // 2]
        b.extra[f"{key}_profile"] = {
            "workers": w, "run_median_s": med, "run_max_s": per_run[-1],
            "runs_share_s": sum(per_run) / w,
            "start_and_tables_s": b.median(key) - sum(per_run) / w}
        if math.isfinite(med):
            b.extra[f"{key}_runs_per_min"] = 60.0 * runs / b.median(key)
