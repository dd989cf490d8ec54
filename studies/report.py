"""``vsgen report``: a self-contained Markdown reproduction report of the paper's claims.

``vsgen report [--out report/] [--quick]`` measures everything live (nothing is pasted in) and
writes ``report.md`` with its figures (``figures/``, ``montecarlo/``) through an atomic
:class:`~vsgen.runtime.io.output.RunFolder`. Sections (:data:`SECTIONS`): the errata and identity
verification tables (``vsgen.derive.verify.run()``, imported lazily: the only use of the
derivation side), S1 and S2 adaptive law against the baselines, Theorem 1 claim by claim
(:mod:`vsgen.studies.report_theory`), identifiability of Θ, a Monte Carlo summary (the sweep
code), the benchmark table (``vsgen.studies.bench.run``) and, with ``--compare DIR``, the
paired comparison of the control laws from a ``vsgen compare`` folder (its tables, figures and
the conclusion computed from its numbers; :mod:`vsgen.studies.report_studies`). ``--quick`` shortens every
horizon (a smoke test; its numbers are not the paper's).
"""
from __future__ import annotations

import argparse
import contextlib
import ctypes
import datetime as _dt
import os
import platform
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vsgen.runtime import scenario as sc
from vsgen.runtime.io.output import OutputError, RunFolder
from vsgen.studies import report_studies
from vsgen.studies import report_theory as rt
from vsgen.studies.report_md import adaptation_section, identifiability_rows, num, table, theorem_section

__all__ = ["report_main", "SECTIONS", "Settings"]

SECTIONS = ("1. Errata of the paper", "2. Identity verification",
            "3. Adaptive law against the baselines", "4. Theorem 1, claim by claim",
            "5. Identifiability of Θ", "6. Monte Carlo summary", "7. Benchmark")
LAWS = (("adaptive", "adaptive law (27), (44)"), ("ibvs_true", "IBVS, true calibration"),
        ("ibvs_wrong", "IBVS, wrong calibration"), ("transpose_frozen", "transpose law, Θ̂ frozen"))


@dataclass(frozen=True)
class Settings:
    quick: bool
    T: float | None           # horizon of the comparison runs (None: the scenario's)
    verify_states: int
    window: float
    stride: int
    mc_runs: int
    mc_T: float | None
    poses: int

    @classmethod
    def make(cls, quick: bool, mc_runs: int | None = None) -> Settings:
        if quick:
            return cls(True, 1.0, 5, 0.25, 10, mc_runs or 4, 0.5, 60)
        return cls(False, None, 50, 1.0, 10, mc_runs or 40, None, 200)


def _blas_single_thread() -> None:
    """Small matrices: a multithreaded OpenBLAS on a busy machine is 100× slower than one thread."""
    with contextlib.suppress(OSError):
        libs = {ln.split()[-1] for ln in open("/proc/self/maps") if "openblas" in ln.lower()}
        for path in libs:
            lib = ctypes.CDLL(path)
            for sym in ("scipy_openblas_set_num_threads64_", "openblas_set_num_threads64_",
                        "openblas_set_num_threads"):
                fn = getattr(lib, sym, None)
                if fn is not None:
                    fn(ctypes.c_int(1))
                    break


class Report:
    def __init__(self, rf: RunFolder, cfg: Settings, workers: int | None,
                 scheduler: str | None, progress: bool, compare: Path | None = None) -> None:
        self.rf, self.cfg, self.compare = rf, cfg, compare
        self.workers, self.scheduler, self.progress = workers, scheduler, progress
        self.backends: dict[str, Any] = {}
        self.runs: dict[tuple[str, str], Any] = {}
        self.timings: list[tuple[str, float]] = []
        self.failed: list[str] = []

    def backend(self, configuration: str) -> Any:
        if configuration not in self.backends:
            from vsgen.runtime.backends import load_backend
            self.backends[configuration] = load_backend(configuration, backend="c")
        return self.backends[configuration]

    def scenario(self, name: str) -> sc.Scenario:
        s = sc.load(name)
        return s if self.cfg.T is None else sc.with_overrides(s, {"integrator.T": self.cfg.T})

    def fig(self, name: str) -> tuple[Path, str]:
        return self.rf.path(f"figures/{name}"), f"figures/{name}"

    def section(self, title: str, body: Callable[[], str]) -> str:
        _log(f"section {title}")
        t0 = time.perf_counter()
        try:
            text = body()
        except Exception as e:  # a failed section is reported, the rest goes on
            self.failed.append(title)
            text = (f"**This section failed:** `{type(e).__name__}: {e}`\n\n```\n"
                    f"{traceback.format_exc(limit=6)}```\n")
        self.timings.append((title, time.perf_counter() - t0))
        return f"## {title}\n\n{text.rstrip()}\n"

    # ------------------------------------------------------------ 1, 2
    def verification(self) -> tuple[str, str]:
        from vsgen.derive import verify  # the report needs the derivation side
        results, seconds = verify.run(n_states=self.cfg.verify_states)
        res = lambda r: "PASS" if r.passed else "FAIL"  # noqa: E731
        errata = [r for r in results if r.expected.startswith("fails")]
        covered = sorted({int(x) for r in errata for x in r.expected.split("erratum")[1:]
                          for x in [x.strip(" )")] if x.isdigit()})
        e_rows = [(r.expected.split("(")[-1].rstrip(")"), r.identity, r.equation, r.configuration,
                   r.method, num(r.residual, ".2e"), res(r)) for r in errata]
        e_text = ("An erratum row is a check of `vsgen verify` whose expected outcome "
                  "contradicts a printed form or claim of the paper: it PASSES when the printed "
                  "form's residual is large, when the structural count is the one found (erratum "
                  "6 confirms Remark 5 and counts W3's zero columns), or when the excitation "
                  "conditions of Theorem 1 are measured to fail (erratum 8: λmin of the window "
                  "integral of Π̂Π̂ᵀ decays as the motion stops; ∫W̄ᵀW̄ has rank p − 1). "
                  "Errata covered here: "
                  + ", ".join(map(str, covered)) + f". Measured now ({seconds:.1f} s, "
                  f"{self.cfg.verify_states} random states per numeric check).\n\n"
                  + table(("erratum", "check", "eq.", "configuration", "method",
                           "residual", "result"), e_rows))
        n_fail = sum(not r.passed for r in results)
        i_rows = [(r.identity, r.equation, r.configuration, r.method, num(r.residual, ".2e"),
                   r.expected, res(r)) for r in results]
        i_text = (f"{len(results) - n_fail} of {len(results)} checks pass"
                  + (f", **{n_fail} FAIL**" if n_fail else "") + ".\n\n"
                  + table(("identity", "eq.", "configuration", "method", "residual", "expected",
                           "result"), i_rows))
        if n_fail:
            raise RuntimeError(f"{n_fail} verification checks failed:\n\n" + i_text)
        return e_text, i_text

    # ------------------------------------------------------------ 3
    def baselines(self) -> str:
        from vsgen.runtime.io.plots import compare_figure
        from vsgen.runtime.sim.simulation import simulate
        out = []
        for name in ("S1", "S2"):
            s = self.scenario(name)
            be = self.backend(s.configuration)
            rows, trajs = [], {}
            for law, label in LAWS:
                r = simulate(s, backend=be, controller=law)
                self.runs[(name, law)] = r
                m = r.summary
                rows.append((label, m["status"], num(m["t_1px"], ".3g", " s"),
                             num(m["t_05px"], ".3g", " s"), num(m["t_01px"], ".3g", " s"),
                             num(m["rms_at"].get("2"), ".3g"),
                             num(m["rms_at"].get("10", m["rms_final"]), ".3g"),
                             num(m["max_abs_u"], ".3g"), num(m["wall_s"], ".2f")))
                trajs[label] = r.trajectory
            T = s.integrator.T
            path, rel = self.fig(f"{name.lower()}_compare.png")
            compare_figure(trajs, path, f"{name}: adaptive law against the baselines")
            out += [f"### {name}: {s.description}", "",
                    f"Same start and wrong calibration for every law; C backend, "
                    f"{s.integrator.method.upper()} at dt = {s.integrator.dt:g} s, T = {T:g} s; "
                    f"initial RMS {num(self.runs[(name, 'adaptive')].summary['rms_initial'], '.1f')}"
                    " px per point.", "",
                    table(("controller", "status", "t to 1 px", "t to 0.5 px", "t to 0.1 px",
                           "RMS at 2 s [px]", f"RMS at {min(T, 10.0):g} s [px]",
                           "max abs u [rad/s]", "wall [s]"), rows),
                    "", f"![{name} comparison]({rel})", ""]
        return "\n".join(out)

    # ------------------------------------------------------------ 4
    def theorem(self) -> str:
        import matplotlib.pyplot as plt
        r = self.runs.get(("S1", "adaptive"))
        s = self.scenario("S1")
        be = self.backend(s.configuration)
        if r is None:
            from vsgen.runtime.sim.simulation import simulate
            r = simulate(s, backend=be)
        tr, theta = r.trajectory, np.asarray(be.theta(s.A_bar, s.R_c, s.p_c, s.x_p), float)
        modes = rt.modes(be, s, tr, theta)
        rr, c = rt.best_scale_residual(tr["theta_hat"], theta)
        nt = np.linalg.norm(tr["theta_hat"] - theta, axis=1) / np.linalg.norm(theta)
        resid = {"r0": rr[0], "r1": rr[-1], "c0": c[0], "c1": c[-1], "n0": nt[0], "n1": nt[-1]}
        pe = rt.pe_windows(be, s, tr, window=self.cfg.window, stride=self.cfg.stride)
        lyap = rt.lyapunov(tr["V"])
        t = tr["t"]
        figs = {}
        fig, ax = plt.subplots(figsize=(7.6, 4.2), layout="constrained")
        ax.plot(t, rr, label=r"$\min_c\|\hat\Theta-c\Theta\|/\|\Theta\|$")
        ax.plot(t, nt, label=r"$\|\tilde\Theta\|/\|\Theta\|$")
        ax.plot(t, tr["pred_rms"] / max(tr["pred_rms"][0], 1e-300), label="prediction RMS / initial")
        ax.set_yscale("log"), ax.set_xlabel("t [s]"), ax.grid(alpha=0.3), ax.legend(fontsize=8)
        ax.set_title("S1: parameter error against prediction error")
        path, figs["theta"] = self.fig("theta_residual.png")
        _save(fig, path)
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
        mid = [0.5 * (w["t0"] + w["t1"]) for w in pe["windows"]]
        E = np.array([np.maximum(w["eig50"], 1e-300) for w in pe["windows"]])
        for j in range(E.shape[1]):
            a1.semilogy(mid, E[:, j], "o-", ms=3, lw=1)
        a1.set_title(r"(50): eigenvalues of $\int\hat\Pi\hat\Pi^T$ per window", fontsize=10)
        a1.set_xlabel("window centre [s]"), a1.grid(alpha=0.3)
        a2.bar(mid, [w["rank51"] for w in pe["windows"]], width=0.7 * self.cfg.window)
        a2.axhline(pe["size51"], color="C3", ls="--", label=f"p = {pe['size51']}")
        a2.set_title(r"(51): rank of $\int\bar W^T\bar W$ per window", fontsize=10)
        a2.set_xlabel("window centre [s]"), a2.legend(fontsize=8), a2.grid(alpha=0.3)
        path, figs["pe"] = self.fig("pe_spectra.png")
        _save(fig, path)
        fig, ax = plt.subplots(figsize=(7.6, 4.2), layout="constrained")
        ax.plot(t, tr["V"] - np.nanmin(tr["V"]) + 1e-12 * abs(tr["V"][0]), color="C4")
        ax.set_yscale("log"), ax.set_xlabel("t [s]"), ax.grid(alpha=0.3)
        ax.set_title(f"S1: V − min V (V from {tr['V'][0]:.6g} to {tr['V'][-1]:.6g})")
        path, figs["lyapunov"] = self.fig("lyapunov.png")
        _save(fig, path)
        text = theorem_section("S1", r.summary, modes, resid, pe, lyap, figs)
        return text + "\n" + adaptation_section(self.adaptation())

    def adaptation(self) -> dict[str, dict]:
        """S1 and S2: the adaptive run against the frozen-Θ̂ run (run here if section 3 did not)."""
        from vsgen.runtime.sim.simulation import simulate
        out = {}
        for name in ("S1", "S2"):
            s = self.scenario(name)
            be = self.backend(s.configuration)
            for law in ("adaptive", "transpose_frozen"):
                if (name, law) not in self.runs:
                    self.runs[(name, law)] = simulate(s, backend=be, controller=law)
            theta = np.asarray(be.theta(s.A_bar, s.R_c, s.p_c, s.x_p), float)
            out[name] = rt.adaptation_benefit(be, s, self.runs[(name, "adaptive")].trajectory,
                                              self.runs[(name, "transpose_frozen")].trajectory, theta)
        return out

    # ------------------------------------------------------------ 5
    def identifiability(self) -> str:
        res = {}
        for name in ("S1", "S2"):
            s = self.scenario(name)
            be = self.backend(s.configuration)
            theta = np.asarray(be.theta(s.A_bar, s.R_c, s.p_c, s.x_p), float)
            res[f"{name} ({s.configuration})"] = rt.identifiability(be, s, theta, self.cfg.poses)
        spread = next(iter(res.values()))["spread"]
        return ("Rich excitation: random poses q_d + N(0, " + f"{spread:g}²) rad per joint with "
                "every true depth ≥ 5 cm, W̄ at Θ̂ = Θ (so p̂ = p), stacked and column-normalised; "
                "rank by SVD. A null direction parallel to Θ means p cannot tell Θ from cΘ: "
                "condition (51) can never hold, and Θ̃ → 0 cannot be guaranteed: Θ is "
                "identifiable only up to scale and sign (erratum 8).\n\n"
                + table(("scenario", "poses", "rank Σ W̄ᵀW̄", "σ_min", "next σ", "gap",
                         "abs cos(null, Θ)", "‖W̄Θ‖/(‖W̄‖‖Θ‖)"), identifiability_rows(res)))

    # ------------------------------------------------------------ 6, 7, 8
    def monte_carlo(self) -> str:
        return report_studies.monte_carlo(self.rf, self.cfg.mc_runs, self.cfg.mc_T,
                                          self.scheduler, self.workers, self.progress)

    def benchmark(self) -> str:
        return report_studies.benchmark(self.cfg.quick)

    def comparison(self) -> str:
        assert self.compare is not None
        return report_studies.comparison(self.rf, self.compare)


def _save(fig: Any, path: Path) -> None:
    import matplotlib.pyplot as plt

    from vsgen.runtime.io.output import atomic_target
    try:
        with atomic_target(path) as fh:
            fig.savefig(fh, format="png", dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)


def _loadavg() -> str:
    try:
        return "/".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


def _log(msg: str) -> None:
    print(f"vsgen report: {msg}", file=sys.stderr, flush=True)


def build(rf: RunFolder, cfg: Settings, workers: int | None = None,
          scheduler: str | None = None, progress: bool = False,
          compare: Path | None = None) -> tuple[str, list[str]]:
    """Measure everything and return (markdown, failed section titles); figures go into rf.

    ``compare``: a ``vsgen compare`` folder, reported as section 8."""
    t0 = time.perf_counter()
    load0 = _loadavg()
    rep = Report(rf, cfg, workers, scheduler, progress, compare)
    texts: dict[str, str] = {}
    holder: dict[str, str] = {}

    def ver(i: int) -> str:
        if not holder:
            holder["e"], holder["i"] = rep.verification()
        return holder["e" if i == 0 else "i"]
    texts[SECTIONS[0]] = rep.section(SECTIONS[0], lambda: ver(0))
    texts[SECTIONS[1]] = rep.section(SECTIONS[1], lambda: ver(1) if holder else
                                     "See section 1: the verification did not complete.")
    for title, fn in zip(SECTIONS[2:], (rep.baselines, rep.theorem, rep.identifiability,
                                        rep.monte_carlo, rep.benchmark), strict=False):
        texts[title] = rep.section(title, fn)
    titles = list(SECTIONS)
    if compare is not None:
        titles.append(report_studies.COMPARE_SECTION)
        texts[titles[-1]] = rep.section(titles[-1], rep.comparison)
    wall = time.perf_counter() - t0
    mode = "quick (short horizons: a smoke test, not the paper's figures)" if cfg.quick else "full"
    head = [
        "# Reproduction report: adaptive visual-servo regulation with an uncalibrated camera", "",
        f"Generated by `vsgen report{' --quick' if cfg.quick else ''}` on "
        f"{_dt.datetime.now().astimezone().strftime('%Y-%m-%d %H:%M %Z')} in {wall:.0f} s, mode "
        f"{mode}. Every number and figure below was measured by this run. Machine: "
        f"{platform.platform()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"numpy {np.__version__}; load average {load0} at the start, {_loadavg()} at the end "
        "(timings are wall clock on a possibly shared machine).", ""]
    if rep.failed:
        head += [f"**Failed sections:** {', '.join(rep.failed)}.", ""]
    tail = ["## Time spent", "", table(("section", "wall [s]"),
                                       [(t, f"{s:.1f}" if t != SECTIONS[1] else
                                         "(with section 1)") for t, s in rep.timings]
                                       + [("total", f"{wall:.1f}")]), ""]
    return "\n".join(head + [texts[t] for t in titles] + tail), rep.failed


def report_main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="vsgen report", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="report", help="output folder (default report/); an "
                    "earlier report there is replaced once the new one is complete")
    ap.add_argument("--quick", action="store_true", help="short horizons (for tests)")
    ap.add_argument("--force", action="store_true", help="replace a non-empty --out that does "
                                                         "not hold a report")
    ap.add_argument("--workers", type=int, help="Monte Carlo worker processes (default: cores)")
    ap.add_argument("--scheduler", help="Dask scheduler for the Monte Carlo runs (needs "
                    "vsgen[sweep]; default: a local Dask cluster, or local worker processes "
                    "without Dask)")
    ap.add_argument("--mc-runs", type=int, help="Monte Carlo runs (default 40, --quick 4)")
    ap.add_argument("--compare", metavar="DIR", help="a `vsgen compare` folder: adds section 8, "
                    "its tables and the conclusion computed from its numbers")
    args = ap.parse_args(argv)
    if args.mc_runs is not None and args.mc_runs < 1:
        ap.error("--mc-runs must be >= 1")
    from vsgen.errors import FieldError
    from vsgen.studies.sweep_exec import check_scheduler
    from vsgen.studies.sweep_spec import SweepError
    try:
        check_scheduler(args.scheduler)      # before any work: --scheduler needs Dask
        compare = report_studies.check_compare_dir(args.compare) if args.compare else None
    except (SweepError, FieldError) as e:
        print(f"vsgen report: {e}", file=sys.stderr)
        return 2
    _blas_single_thread()
    out = Path(args.out)
    force = args.force or (out / "report.md").is_file()
    try:
        rf = RunFolder(out, force=force)
        with rf:
            md, failed = build(rf, Settings.make(args.quick, args.mc_runs), args.workers,
                               args.scheduler, progress=sys.stderr.isatty(), compare=compare)
            rf.write_text("report.md", md)
    except OutputError as e:
        print(f"vsgen report: {e}", file=sys.stderr)
        return 2
    print(f"vsgen report: wrote {rf.final_path / 'report.md'}"
          + (f" (failed sections: {', '.join(failed)})" if failed else ""))
    return 1 if failed else 0
