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
* ``sweep_runs_per_min``: throughput of ``vsgen sweep S1 --runs 8`` (its summary.json, local
  cluster start included), when ``vsgen.studies.sweep`` exists; ``sweep_run_s`` one run inside a
  worker; ``extra.sweep_projected_200_runs_s`` projects a 200-run campaign from them.
"""
from __future__ import annotations

import argparse
import contextlib
import ctypes as ct
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from vsgen.studies.bench_timing import TimingProgram
from vsgen.studies.bench_util import O2_FLAGS, PySampler, _env, _log, _unit, interleaved, machine, spread

SECTIONS = ("derive", "compile", "step", "sim", "sweep")
CONFIG = "camera_in_hand"
SCENARIO = "S1"

# performance targets: key -> (operator, limit)
TARGETS = {
    "c_step_us": ("<=", 20.0),
    "c_core_us": ("<=", 3.0),
    "ctypes_overhead_us": ("<=", 3.0),
    "compile_s": ("<=", 30.0),
    "sim_c_s": ("<=", 1.0),
}
EXTRA_TARGETS = {"sweep_projected_200_runs_s": ("<=", 300.0)}   # 200 runs of S1 in <= 5 min


DP = ct.POINTER(ct.c_double)
LP = ct.POINTER(ct.c_longlong)




class Bench:
    def __init__(self, quick: bool, repeat: int | None, only: list[str], tmp: Path):
        self.quick = quick
        self.repeat = repeat if repeat is not None else (1 if quick else 3)
        self.batches = max(3, 3 * self.repeat) if repeat is not None else (3 if quick else 9)
        self.only = only
        self.tmp = tmp
        self.stats: dict[str, dict[str, Any]] = {}
        self.ratios: dict[str, float] = {}
        self.extra: dict[str, Any] = {}
        self.notes: list[str] = []
        self.o2_library: Path | None = None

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

    # -- derive -----------------------------------------------------------------------------
    def derive(self) -> None:
        from vsgen.derive import emit, verify
        samples = []
        for r in range(self.repeat):
            _log(f"derive {r + 1}/{self.repeat}: emit.generate(tmpdir)")
            with tempfile.TemporaryDirectory(prefix="vsgen-bench-derive-", dir=self.tmp) as d:
                t0 = time.perf_counter()
                emit.generate(Path(d) / "generated")
                samples.append(time.perf_counter() - t0)
        self.record("derive_s", samples, "vsgen.derive.emit.generate(tmpdir), both configurations")
        samples = []
        for r in range(self.repeat):
            _log(f"verify {r + 1}/{self.repeat}: verify.run()")
            t0 = time.perf_counter()
            results, _ = verify.run()
            samples.append(time.perf_counter() - t0)
        failed = [r.identity for r in results if not r.passed]
        self.extra["verify_checks"] = len(results)
        self.extra["verify_failed"] = len(failed)
        if failed:
            self.notes.append(f"verify: {len(failed)} check(s) FAILED: {', '.join(failed[:5])}")
        self.record("verify_s", samples, f"vsgen.derive.verify.run(), {len(results)} checks")

    # -- compile ----------------------------------------------------------------------------
    def _sources(self):
        from vsgen.runtime.backends import load_manifest
        man = load_manifest()
        spec = man.config(CONFIG)
        folder = man.root / CONFIG
        return [folder / s for s in spec["c_sources"]], folder, spec["c_prefix"]

    def compile(self) -> None:
        from vsgen.runtime.backends.compile import CFLAGS, library
        sources, folder, prefix = self._sources()
        o2, default = [], []
        for r in range(self.repeat):
            for flags, out in ((O2_FLAGS, o2), (CFLAGS, default)):
                _log(f"compile {r + 1}/{self.repeat}: {' '.join(flags)}")
                with tempfile.TemporaryDirectory(prefix="vsgen-bench-cache-", dir=self.tmp) as cache:
                    with _env("VSGEN_CACHE", cache):
                        t0 = time.perf_counter()
                        lib = library(sources, folder, prefix, list(flags))
                        out.append(time.perf_counter() - t0)
                    if flags is O2_FLAGS and r == self.repeat - 1:
                        keep = self.tmp / "libO2.so"
                        shutil.copy2(lib, keep)
                        self.o2_library = keep
        self.record("compile_s", o2, f"{CONFIG}, {' '.join(O2_FLAGS)}, fresh cache")
        self.record("compile_default_s", default, f"{CONFIG}, runtime default flags, fresh cache")
        self.ratio("compile_default_over_O2", "compile_default_s", "compile_s")

    # -- controller step ----------------------------------------------------------------------
    def _s1_state(self, be) -> dict[str, Any]:
        """A representative S1 state (0.2 s into the run, Γ dense) and the step's inputs."""
        from vsgen.runtime import scenario as sc
        s = sc.load(SCENARIO)
        ctl = s.controller
        try:
            from vsgen.runtime.sim.simulation import Simulation
            sim = Simulation(s, backend=be)
            th0, G0, alpha = sim.theta_hat0, np.diag(sim.gamma0_diag), float(sim.alpha)
            rule = f"Γ(0) by the scenario's rule ({ctl.gamma0}), α = {alpha:g} (Simulation)"
        except ImportError as exc:
            th0 = be.theta(s.A_bar_hat, s.R_c_hat, s.p_c_hat, s.x_p_hat)
            G0 = 1e-6 * np.eye(be.p)
            alpha = float(ctl.alpha) if ctl.alpha != "auto" else 11.0
            rule = f"Γ(0) = 1e-6·I (vsgen.runtime.sim.simulation not importable: {exc})"
        loop = be.closed_loop(s.A_bar, s.R_c, s.p_c, s.x_p, s.dh, s.p_d, ctl.k, alpha,
                              ctl.epsilon, ctl.u_max)
        state = loop.initial_state(s.q0, th0, G0)
        for _ in range(200):
            state, _info = loop.step(state, s.integrator.dt)
        q = state.q.copy()
        R, x = be.fkine(q, s.dh)
        J = be.jacob0(q, s.dh)
        p, _z = be.pixels(s.A_bar, s.R_c, s.p_c, s.x_p, R, x)
        return {"R": np.asarray(R, float), "x": np.asarray(x, float), "J": np.asarray(J, float),
                "p": np.asarray(p, float), "p_d": np.asarray(s.p_d, float),
                "th": state.theta_hat.copy(), "G": state.Gamma.copy(), "k": float(ctl.k),
                "alpha": alpha, "u_max": float(ctl.u_max), "x_state": state.x.copy(),
                "params": loop.params.copy(), "rule": rule, "scenario": s}

    def step(self) -> None:
        from vsgen.runtime.backends import load_backend
        from vsgen.runtime.backends.base import ClosedLoopState
        from vsgen.runtime.backends.closed_loop import update_terms
        _log("step: loading the C backend (compiles into the user cache if needed)")
        t0 = time.perf_counter()
        be = load_backend(CONFIG, "c")
        self.extra["c_backend_load_s"] = time.perf_counter() - t0
        self.extra["c_library"] = str(be.library_path)
        st = self._s1_state(be)
        self.extra["step_state"] = f"S1 after 200 RK4 steps (t = 0.2 s); {st['rule']}"
        P, prefix = be.p, be.prefix
        F = lambda a: np.ascontiguousarray(np.asarray(a, float).ravel(order="F"))  # noqa: E731
        R, x, J, p, pd, th, G = (F(st[n]) for n in ("R", "x", "J", "p", "p_d", "th", "G"))
        k, alpha, umax = st["k"], st["alpha"], st["u_max"]
        sc_ = st["scenario"]
        samplers: dict[str, Callable[[], float]] = {}
        notes: dict[str, str] = {}

        # 1. the C timing program (one process per sample; linked against the backend's library)
        inputs = self.tmp / "step_inputs.bin"
        np.concatenate([R, x, J, p, pd, th, G, [k, alpha, umax], st["x_state"],
                        st["params"]]).astype(np.float64).tofile(inputs)
        _sources, folder, _ = self._sources()
        scale = 20 if self.quick else 1
        counts = {"step": 10000, "core": 10000, "rhs": 2000, "sim": 1000}
        keys = {"step": "c_step_us", "core": "c_core_us", "rhs": "c_rhs_us", "sim": "c_sim_step_us"}
        progs = {"default": TimingProgram(folder, prefix, be.library_path, self.tmp, "default")}
        if self.o2_library is not None:
            progs["O2"] = TimingProgram(folder, prefix, self.o2_library, self.tmp, "O2")
        self.extra["c_timing_program"] = progs["default"].cmd
        c_out: dict[str, Any] = {}
        for mode, key in keys.items():
            for lib_name, prog in progs.items():
                if lib_name == "O2" and mode not in ("step", "core"):
                    continue
                n = max(50, counts[mode] // scale)
                name = key if lib_name == "default" else key.replace("_us", "_O2_us")
                _sample, extra = prog.run(mode, n, 1, inputs)    # warm-up, and its outputs
                if lib_name == "default":
                    c_out.update(extra)
                samplers[name] = (lambda prog=prog, mode=mode, n=n:
                                  prog.run(mode, n, 1, inputs)[0][0])
                notes[name] = f"C loop of {n} calls, {lib_name} flags"

        # 2. ctypes: the same entry point, and a trivial call
        lib = be.lib
        proto = ct.CFUNCTYPE(ct.c_int, *([DP] * 7 + [ct.c_double] * 3 + [DP] * 6 + [LP]))
        f = proto((f"{prefix}_controller_step", lib))
        trivial = ct.CFUNCTYPE(ct.c_int)((f"{prefix}_work_size", lib))
        work = np.zeros(trivial())
        iwork = np.zeros(max(1, ct.CFUNCTYPE(ct.c_int)((f"{prefix}_iwork_size", lib))()), np.int64)
        u, ph, zh, td, Gd = np.zeros(6), np.zeros(2 * be.n_points), np.zeros(be.n_points), \
            np.zeros(P), np.zeros(P * P)
        ptr = lambda a: a.ctypes.data_as(DP)  # noqa: E731
        args = (ptr(R), ptr(x), ptr(J), ptr(p), ptr(pd), ptr(th), ptr(G), k, alpha, umax,
                ptr(u), ptr(ph), ptr(zh), ptr(td), ptr(Gd), ptr(work), iwork.ctypes.data_as(LP))
        f(*args)
        u_c, td_c = u.copy(), td.copy()
        if "u" in c_out:
            self.extra["agreement_c_program_vs_ctypes"] = max(_rel(c_out["u"], u_c),
                                                              _rel(c_out["td"], td_c))
        if "cu" in c_out:   # the timed core computes what the backend's core does
            cu, cp = be.call("core", st["R"], st["x"], st["J"], st["p"], st["p_d"], st["th"], k)[:2]
            self.extra["agreement_c_core_vs_backend"] = max(_rel(c_out["cu"], cu),
                                                            _rel(c_out["cp"], cp))
        bs = 0.01 if self.quick else 0.2
        samplers["c_step_ctypes_us"] = PySampler(lambda: f(*args), bs)
        notes["c_step_ctypes_us"] = "ctypes call of controller_step, preallocated buffers"
        samplers["ctypes_overhead_us"] = PySampler(trivial, bs / 2)
        notes["ctypes_overhead_us"] = f"ctypes call of {prefix}_work_size() (Python loop included)"

        # 3. the same step from Python on each backend's public API
        Rm, xm, Jm, pm, pdm = st["R"], st["x"], st["J"], st["p"], st["p_d"]
        thm, Gm = st["th"], st["G"]

        def route(b):
            def one():
                uu = b.control(Rm, xm, Jm, pm, pdm, thm, k)
                p_hat, _z_hat = b.predict(Rm, xm, thm)
                m = float(np.max(np.abs(uu)))
                if umax > 0 and m > umax:
                    uu = uu * (umax / m)
                W3, Wbar = b.regressors(Rm, xm, Jm, uu, pm, pdm, p_hat)
                return uu, update_terms(Gm, np.asarray(W3), np.asarray(Wbar), pm - pdm,
                                        pm - p_hat, alpha)
            return one

        for name in ("casadi", "numpy", "c"):
            key = f"{name}_step_us" if name != "c" else "c_api_step_us"
            try:
                b = be if name == "c" else load_backend(CONFIG, name)
            except Exception as exc:  # noqa: BLE001
                self.notes.append(f"{key}: backend {name} unavailable: {exc}")
                continue
            fn = route(b)
            uu, (tdd, _g, _gi) = fn()
            self.extra[f"agreement_{name}_api_vs_c"] = max(_rel(uu, u_c), _rel(tdd, td_c))
            samplers[key] = PySampler(fn, 2 * bs)
            notes[key] = f"{name}: control + predict + regressors + numpy update_terms"

        # 4. one RK4 step of the C closed loop through CClosedLoop.step (what simulate calls)
        loop_be = be.closed_loop(sc_.A_bar, sc_.R_c, sc_.p_c, sc_.x_p, sc_.dh, sc_.p_d, k,
                                 alpha, sc_.controller.epsilon, umax)
        state = ClosedLoopState(st["x_state"].copy(), P)
        samplers["c_sim_step_ctypes_us"] = PySampler(lambda: loop_be.step(state, 1e-3), 2 * bs)
        notes["c_sim_step_ctypes_us"] = "CClosedLoop.step: one RK4 step in C + Python wrapping"

        _log(f"step: {self.batches} interleaved rounds of {len(samplers)} measurements")
        for key, samples in interleaved(samplers, self.batches).items():
            self.record(key, samples, notes[key])
        self.extra["c_step_minus_core_us"] = self.median("c_step_us") - self.median("c_core_us")
        self.ratio("casadi_over_c", "casadi_step_us", "c_step_us")
        self.ratio("numpy_over_c", "numpy_step_us", "c_step_us")
        self.ratio("casadi_over_c_ctypes", "casadi_step_us", "c_step_ctypes_us")
        self.ratio("numpy_over_c_ctypes", "numpy_step_us", "c_step_ctypes_us")
        self.ratio("casadi_over_c_api", "casadi_step_us", "c_api_step_us")
        self.ratio("c_ctypes_over_c", "c_step_ctypes_us", "c_step_us")
        self.ratio("c_step_O2_over_default", "c_step_O2_us", "c_step_us")
        self.ratio("c_core_O2_over_default", "c_core_O2_us", "c_core_us")
        self.ratio("c_sim_step_ctypes_over_c", "c_sim_step_ctypes_us", "c_sim_step_us")
        # the kernel against the machine's floor (same run), and sim_step at N = 12, 16
        from vsgen.studies.bench_kernel import kernel_figures
        kernel_figures(self)

    # -- simulation ---------------------------------------------------------------------------
    def sim(self) -> None:
        from vsgen.runtime import scenario as sc
        from vsgen.runtime.backends import load_backend
        s = sc.load(SCENARIO)
        T = float(s.integrator.T)
        from vsgen.runtime.sim.simulation import Simulation
        self.extra["sim_driver"] = "Simulation(...).run(), backend loaded beforehand"
        horizons = {"c": 0.5 if self.quick else T,
                    "casadi": 0.05 if self.quick else 0.5,
                    "numpy": 0.05 if self.quick else 0.5}
        routes: dict[str, tuple[Any, Any, float]] = {}
        for route, h in horizons.items():
            try:
                be = load_backend(CONFIG, route)
            except Exception as exc:  # noqa: BLE001
                self.notes.append(f"sim_{route}_s: backend unavailable: {exc}")
                continue
            routes[route] = (be, s if h == T else sc.replace(s, integrator__T=h), T / h)
        samples: dict[str, list[float]] = {r: [] for r in routes}
        for rep in range(self.repeat):             # interleaved: c, casadi, numpy, c, ...
            for route, (be, s_h, factor) in routes.items():
                _log(f"sim {route} {rep + 1}/{self.repeat}: S1, {s_h.integrator.T:g} s of {T:g} s")
                t0 = time.perf_counter()
                simu = Simulation(s_h, backend=be)
                t1 = time.perf_counter()
                res = simu.run()
                t2 = time.perf_counter()
                status, n_steps = res.summary.get("status"), simu.n_steps
                samples[route].append((t1 - t0) + (t2 - t1) * factor)
                self.extra[f"sim_{route}_status"] = status
                self.extra[f"sim_{route}_steps_run"] = n_steps
        extrapolated: dict[str, Any] = {}
        for route, (_be, s_h, factor) in routes.items():
            note = f"S1 {T:g} s at dt = {s.integrator.dt:g}, {s.integrator.method}"
            if factor != 1.0:
                extrapolated[route] = {"horizon_s": s_h.integrator.T, "factor": factor,
                                       "rule": "setup + run time × T/horizon"}
                note += f" (extrapolated ×{factor:g} from {s_h.integrator.T:g} s)"
            self.record(f"sim_{route}_s", samples[route], note)
        self.extra["sim_extrapolated"] = extrapolated or False
        self.ratio("sim_casadi_over_c", "sim_casadi_s", "sim_c_s")
        self.ratio("sim_numpy_over_c", "sim_numpy_s", "sim_c_s")
        n = round(T / s.integrator.dt)
        for key, what in (("c_sim_step_us", "kernel"), ("c_sim_step_ctypes_us", "ctypes")):
            if key in self.stats:   # what 10 000 RK4 steps cost without the simulator around them
                self.extra[f"sim_c_{what}_floor_s"] = self.median(key) * 1e-6 * n

    # -- sweep --------------------------------------------------------------------------------
    def sweep(self) -> None:
        runs = 2 if self.quick else 8
        campaign, command, per_run, workers = [], [], [], None
        for r in range(self.repeat):
            with tempfile.TemporaryDirectory(prefix="vsgen-bench-sweep-", dir=self.tmp) as d:
                folder = Path(d) / "sweep"
                base = [sys.executable, "-m", "vsgen.cli", "sweep", SCENARIO,
                        "--runs", str(runs), "--seed", "1"] + (["--T", "1"] if self.quick else [])
                _log(f"sweep {r + 1}/{self.repeat}: {runs} runs of S1")
                t0 = time.perf_counter()
                proc = subprocess.run(base + ["--out", str(folder), "--no-progress"], cwd=d,
                                      capture_output=True, text=True)
                wall = time.perf_counter() - t0
                if proc.returncode != 0:
                    msg = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["?"]
                    self.extra["sweep"] = f"failed (exit {proc.returncode}): {msg[0]}"
                    self.notes.append(f"sweep_runs_per_min: `vsgen sweep` failed: {msg[0]}")
                    return
                command.append(runs / wall * 60.0)
                summary = folder / "summary.json"
                if summary.exists():
                    sm = json.loads(summary.read_text())
                    if sm.get("runs_per_minute_this_session"):
                        campaign.append(float(sm["runs_per_minute_this_session"]))
                    workers = sm.get("workers") or workers
                journal = folder / "results.jsonl"
                if journal.exists():
                    for line in journal.read_text().splitlines():
                        with contextlib.suppress(ValueError, TypeError):
                            w = json.loads(line).get("wall_s")
                            if w:
                                per_run.append(float(w))
        cmd = f"`vsgen sweep S1 --runs {runs} --seed 1{' --T 1' if self.quick else ''}`"
        if campaign:
            self.record("sweep_runs_per_min", campaign,
                        f"{cmd}: campaign throughput (summary.json, local cluster start included)")
            self.record("sweep_command_runs_per_min", command, f"{cmd}: wall of the whole command")
        else:
            self.record("sweep_runs_per_min", command, f"{cmd}: wall of the whole command")
        if per_run and not self.quick:
            self.record("sweep_run_s", per_run, "one S1 run inside a worker (results.jsonl wall_s)")
            w = int(workers or os.cpu_count() or 1)
            med = self.median("sweep_run_s")
            total_min = runs / self.median("sweep_runs_per_min")
            overhead = max(0.0, total_min * 60.0 - runs * med / w)
            self.extra["sweep_workers"] = w
            self.extra["sweep_projected_200_runs_s"] = overhead + 200 * med / w
            self.extra["sweep_projection"] = ("campaign start + 200 × median run / workers, "
                                              "from this campaign")
        self.extra["sweep"] = f"{cmd} in a subprocess, {self.repeat} campaign(s)"


def _rel(a, b) -> float:
    a, b = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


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


def table(result: dict[str, Any]) -> str:
    lines = [f"{'figure':<28} {'median':>9} {'min':>9} {'p25':>9} {'p75':>9} {'n':>4}  unit  target"]
    for key, st in result["stats"].items():
        tgt = ""
        if key in result["targets"]:
            t = result["targets"][key]
            tgt = f"{t['op']} {t['limit']:g} {'ok' if t['met'] else 'MISSED'}"
        lines.append(f"{key:<28} {_fmt(st['median']):>9} {_fmt(st['min']):>9} {_fmt(st['p25']):>9} "
                     f"{_fmt(st['p75']):>9} {st['n']:>4}  {st['unit']:<5} {tgt}")
    if result["targets"]:
        lines += ["", "performance targets (medians)"]
        lines += [f"  {k:<28} {_fmt(t['value']):>9} {t['op']} {t['limit']:g}  "
                  f"{'ok' if t['met'] else 'MISSED'}" for k, t in result["targets"].items()]
    if result["ratios"]:
        lines += ["", "ratios (medians of this run)"]
        lines += [f"  {k:<28} {_fmt(v):>9}" for k, v in result["ratios"].items()]
    ex = result["extra"]
    if ex:
        lines += ["", "details"]
        for k, v in ex.items():
            if isinstance(v, float):
                v = f"{v:.3g}"
            lines.append(f"  {k}: {v}")
    lines += ["", "machine"]
    lines += [f"  {k}: {v}" for k, v in result["machine"].items()]
    lines += ["", "settings: " + ", ".join(f"{k}={v}" for k, v in result["settings"].items())]
    if result["notes"]:
        lines += ["", "notes"] + [f"  - {n}" for n in result["notes"]]
    return "\n".join(lines)


def run(quick: bool = False, repeat: int | None = None, only: list[str] | None = None) -> dict:
    """Run the chosen sections; the result as one JSON-serialisable dict."""
    only = list(only or SECTIONS)
    from vsgen.runtime.backends.compile import compiler
    try:
        cc = compiler()
    except Exception:  # noqa: BLE001
        cc = None
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="vsgen-bench-") as tmp:
        b = Bench(quick, repeat, only, Path(tmp))
        info = machine(cc)
        with contextlib.suppress(Exception):   # which generated code was measured
            import hashlib
            sources, _folder, _prefix = b._sources()
            h = hashlib.sha256()
            for src in sorted(sources):
                h.update(src.read_bytes())
            b.extra["generated_c_sha256"] = h.hexdigest()[:16]
        for section in SECTIONS:           # fixed order: compile before step (the -O2 library)
            if section not in only:
                continue
            try:
                getattr(b, section)()
            except Exception as exc:  # noqa: BLE001 - one failing section must not hide the others
                b.notes.append(f"section {section} failed: {type(exc).__name__}: {exc}")
                _log(f"section {section} failed: {exc}")
    with contextlib.suppress(OSError, AttributeError):
        info["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
    targets = {}
    for key, (op, limit) in {**TARGETS, **EXTRA_TARGETS}.items():
        m = b.median(key) if key in TARGETS else b.extra.get(key)
        if m is not None:
            targets[key] = {"value": m, "op": op, "limit": limit,
                            "met": bool(m <= limit if op == "<=" else m >= limit)}
    out: dict[str, Any] = {k: st["median"] for k, st in b.stats.items()}
    out.update(b.ratios)
    if "sim_extrapolated" in b.extra:
        out["sim_extrapolated"] = b.extra["sim_extrapolated"]
    out.update({"stats": b.stats, "ratios": b.ratios, "targets": targets, "extra": b.extra,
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


def bench_main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="vsgen bench", description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true",
                    help="print the figures as one JSON object on stdout (the table on stderr)")
    ap.add_argument("--out", type=Path, help="also write the JSON object to this file")
    ap.add_argument("--quick", action="store_true",
                    help="tiny repeat counts and short horizons (a smoke test, not a measurement)")
    ap.add_argument("--repeat", type=int, metavar="N",
                    help="repeats of each slow measurement (default 3, --quick 1); the "
                         "micro-benchmarks take max(3, 3N) batches")
    ap.add_argument("--only", metavar="LIST", default=",".join(SECTIONS),
                    help=f"comma-separated sections among {', '.join(SECTIONS)} (default: all)")
    args = ap.parse_args(argv)
    only = [s.strip() for s in args.only.split(",") if s.strip()]
    bad = [s for s in only if s not in SECTIONS]
    if bad or not only:
        ap.error(f"--only: unknown section(s) {', '.join(bad) or '(none given)'}; "
                 f"allowed: {', '.join(SECTIONS)}")
    if args.repeat is not None and args.repeat < 1:
        ap.error("--repeat must be >= 1")
    result = _finite(run(args.quick, args.repeat, only))
    text = table(result)
    if args.json:
        print(text, file=sys.stderr)
        print(json.dumps(result, indent=2, ensure_ascii=False))
    else:
        print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_name(args.out.name + ".tmp")
        tmp.write_text(json.dumps(result, indent=2, ensure_ascii=False) + "\n")
        os.replace(tmp, args.out)
    return 1 if any(n.startswith("section ") for n in result["notes"]) else 0
