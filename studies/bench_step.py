"""The ``step`` section of ``vsgen bench``: the controller step and one RK4 closed-loop step on
every route (C timing program, ctypes, each backend's public API, ``CClosedLoop.step``),
sampled interleaved so that ratios compare like with like (see :mod:`vsgen.studies.bench`)."""
from __future__ import annotations

import ctypes as ct
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vsgen.studies.bench_timing import TimingProgram
from vsgen.studies.bench_util import PySampler, _log, interleaved

if TYPE_CHECKING:
    from vsgen.studies.bench import Bench

__all__ = ["step", "s1_state", "rel", "write_inputs"]

DP = ct.POINTER(ct.c_double)
LP = ct.POINTER(ct.c_longlong)
Samplers = dict[str, Callable[[], float]]


def rel(a: Any, b: Any) -> float:
    """max |a − b| / max |b|."""
    a, b = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def s1_state(be: Any, scenario: str) -> dict[str, Any]:
    """A representative S1 state (0.2 s into the run, Γ dense) and the step's inputs."""
    from vsgen.runtime import scenario as sc
    s = sc.load(scenario)
    ctl = s.controller
    try:
        from vsgen.runtime.sim.simulation import Simulation
        sim = Simulation(s, backend=be)
        th0, G0, alpha = sim.theta_hat0, np.diag(sim.gamma0_diag), float(sim.alpha)
        rule = f"Γ(0) by the scenario's rule ({ctl.gamma0}), α = {alpha:g} (Simulation)"
    except ImportError as exc:
        th0 = be.theta(s.A_bar_hat, s.R_c_hat, s.p_c_hat, s.x_p_hat)
        G0 = 1e-6 * np.eye(be.n_params)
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


def _flat(st: dict[str, Any]) -> dict[str, np.ndarray]:
    """The step's array inputs, column-major and contiguous (as the C entry points take them)."""
    return {n: np.ascontiguousarray(np.asarray(st[n], float).ravel(order="F"))
            for n in ("R", "x", "J", "p", "p_d", "th", "G")}


def write_inputs(st: dict[str, Any], path: Path) -> Path:
    """The timing program's input file for the state ``st`` (:func:`s1_state`)."""
    f = _flat(st)
    np.concatenate([f["R"], f["x"], f["J"], f["p"], f["p_d"], f["th"], f["G"],
                    [st["k"], st["alpha"], st["u_max"]], st["x_state"],
                    st["params"]]).astype(np.float64).tofile(path)
    return path


def _c_program(b: Bench, be: Any, st: dict[str, Any], samplers: Samplers,
               notes: dict[str, str]) -> dict[str, Any]:
    """The C timing program (one process per sample; linked against the backend's library)."""
    inputs = write_inputs(st, b.tmp / "step_inputs.bin")
    _sources, folder, _ = b._sources()
    scale = 20 if b.quick else 1
    counts = {"step": 10000, "core": 10000, "rhs": 2000, "sim": 1000}
    keys = {"step": "c_step_us", "core": "c_core_us", "rhs": "c_rhs_us", "sim": "c_sim_step_us"}
    progs = {"default": TimingProgram(folder, be.prefix, be.library_path, b.tmp, "default")}
    if b.o2_library is not None:
        progs["O2"] = TimingProgram(folder, be.prefix, b.o2_library, b.tmp, "O2")
    b.extra["c_timing_program"] = progs["default"].cmd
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
    return c_out


def _ctypes(b: Bench, be: Any, st: dict[str, Any], c_out: dict[str, Any], samplers: Samplers,
            notes: dict[str, str], bs: float) -> tuple[np.ndarray, np.ndarray]:
    """controller_step through ctypes, and a trivial call; (u, Θ̂̇) of the step."""
    f, P, prefix, lib = _flat(st), be.n_params, be.prefix, be.lib
    proto = ct.CFUNCTYPE(ct.c_int, *([DP] * 7 + [ct.c_double] * 3 + [DP] * 6 + [LP]))
    fn = proto((f"{prefix}_controller_step", lib))
    trivial = ct.CFUNCTYPE(ct.c_int)((f"{prefix}_work_size", lib))
    work = np.zeros(trivial())
    iwork = np.zeros(max(1, ct.CFUNCTYPE(ct.c_int)((f"{prefix}_iwork_size", lib))()), np.int64)
    u, ph, zh, td, Gd = np.zeros(6), np.zeros(2 * be.n_points), np.zeros(be.n_points), \
        np.zeros(P), np.zeros(P * P)
    ptr = lambda a: a.ctypes.data_as(DP)  # noqa: E731
    args = (ptr(f["R"]), ptr(f["x"]), ptr(f["J"]), ptr(f["p"]), ptr(f["p_d"]), ptr(f["th"]),
            ptr(f["G"]), st["k"], st["alpha"], st["u_max"], ptr(u), ptr(ph), ptr(zh), ptr(td),
            ptr(Gd), ptr(work), iwork.ctypes.data_as(LP))
    fn(*args)
    u_c, td_c = u.copy(), td.copy()
    if "u" in c_out:
        b.extra["agreement_c_program_vs_ctypes"] = max(rel(c_out["u"], u_c), rel(c_out["td"], td_c))
    if "cu" in c_out:   # the timed core computes what the backend's core does
        cu, cp = be.call("core", st["R"], st["x"], st["J"], st["p"], st["p_d"], st["th"],
                         st["k"])[:2]
        b.extra["agreement_c_core_vs_backend"] = max(rel(c_out["cu"], cu), rel(c_out["cp"], cp))
    samplers["c_step_ctypes_us"] = PySampler(lambda: fn(*args), bs)
    notes["c_step_ctypes_us"] = "ctypes call of controller_step, preallocated buffers"
    samplers["ctypes_overhead_us"] = PySampler(trivial, bs / 2)
    notes["ctypes_overhead_us"] = f"ctypes call of {prefix}_work_size() (Python loop included)"
    return u_c, td_c


def _route(b_: Any, st: dict[str, Any]) -> Callable[[], Any]:
    """control + predict + saturation + regressors + numpy update_terms on one backend."""
    from vsgen.runtime.backends.closed_loop import update_terms
    R, x, J, p, pd, th, G = (st[n] for n in ("R", "x", "J", "p", "p_d", "th", "G"))
    k, alpha, umax = st["k"], st["alpha"], st["u_max"]

    def one() -> Any:
        uu = b_.control(R, x, J, p, pd, th, k)
        p_hat, _z_hat = b_.predict(R, x, th)
        m = float(np.max(np.abs(uu)))
        if umax > 0 and m > umax:
            uu = uu * (umax / m)
        W3, Wbar = b_.regressors(R, x, J, uu, p, pd, p_hat)
        return uu, update_terms(G, np.asarray(W3), np.asarray(Wbar), p - pd, p - p_hat, alpha)
    return one


def _api_routes(b: Bench, be: Any, st: dict[str, Any], ref: tuple[np.ndarray, np.ndarray],
                samplers: Samplers, notes: dict[str, str], bs: float) -> None:
    """The same step from Python on each backend's public API."""
    from vsgen.runtime.backends import load_backend
    from vsgen.studies.bench import CONFIG
    for name in ("casadi", "numpy", "c"):
        key = f"{name}_step_us" if name != "c" else "c_api_step_us"
        try:
            b_ = be if name == "c" else load_backend(CONFIG, name)
        except Exception as exc:
            b.notes.append(f"{key}: backend {name} unavailable: {exc}")
            continue
        fn = _route(b_, st)
        uu, (tdd, _g, _gi) = fn()
        b.extra[f"agreement_{name}_api_vs_c"] = max(rel(uu, ref[0]), rel(tdd, ref[1]))
        samplers[key] = PySampler(fn, 2 * bs)
        notes[key] = f"{name}: control + predict + regressors + numpy update_terms"


def _ratios(b: Bench) -> None:
    b.extra["c_step_minus_core_us"] = b.median("c_step_us") - b.median("c_core_us")
    for name, num, den in (
            ("casadi_over_c", "casadi_step_us", "c_step_us"),
            ("numpy_over_c", "numpy_step_us", "c_step_us"),
            ("casadi_over_c_ctypes", "casadi_step_us", "c_step_ctypes_us"),
            ("numpy_over_c_ctypes", "numpy_step_us", "c_step_ctypes_us"),
            ("casadi_over_c_api", "casadi_step_us", "c_api_step_us"),
            ("c_ctypes_over_c", "c_step_ctypes_us", "c_step_us"),
            ("c_step_O2_over_default", "c_step_O2_us", "c_step_us"),
            ("c_core_O2_over_default", "c_core_O2_us", "c_core_us"),
            ("c_sim_step_ctypes_over_c", "c_sim_step_ctypes_us", "c_sim_step_us")):
        b.ratio(name, num, den)


def step(b: Bench) -> None:
    """The ``step`` section (keys in :mod:`vsgen.studies.bench`)."""
    from vsgen.runtime.backends import load_backend
    from vsgen.runtime.backends.base import ClosedLoopState
    from vsgen.studies.bench import CONFIG
    _log("step: loading the C backend (compiles into the user cache if needed)")
    t0 = time.perf_counter()
    be = load_backend(CONFIG, "c")
    b.extra["c_backend_load_s"] = time.perf_counter() - t0
    b.extra["c_library"] = str(be.library_path)
    st = b._s1_state(be)
    b.extra["step_state"] = f"S1 after 200 RK4 steps (t = 0.2 s); {st['rule']}"
    samplers: Samplers = {}
    notes: dict[str, str] = {}
    bs = 0.01 if b.quick else 0.2
    c_out = _c_program(b, be, st, samplers, notes)
    ref = _ctypes(b, be, st, c_out, samplers, notes, bs)
    _api_routes(b, be, st, ref, samplers, notes, bs)
    from vsgen.runtime.backends.compile import CFLAGS
    from vsgen.studies.bench_kernel import fma_program, kernel_figures
    samplers["fma_gflops"], width, b.extra["fma_program"] = fma_program(b.tmp, b.quick)
    notes["fma_gflops"] = f"{width}-wide FMA chains, {' '.join(CFLAGS)}; in the same rounds"
    sc_ = st["scenario"]           # one RK4 step of the C closed loop (what simulate calls)
    loop_be = be.closed_loop(sc_.A_bar, sc_.R_c, sc_.p_c, sc_.x_p, sc_.dh, sc_.p_d, st["k"],
                             st["alpha"], sc_.controller.epsilon, st["u_max"])
    state = ClosedLoopState(st["x_state"].copy(), be.n_params)
    samplers["c_sim_step_ctypes_us"] = PySampler(lambda: loop_be.step(state, 1e-3), 2 * bs)
    notes["c_sim_step_ctypes_us"] = "CClosedLoop.step: one RK4 step in C + Python wrapping"
    _log(f"step: {b.batches} interleaved rounds of {len(samplers)} measurements")
    for key, samples in interleaved(samplers, b.batches).items():
        b.record(key, samples, notes[key])
    _ratios(b)
    # the kernel against the machine's floor (needs this run's c_step/c_core/c_sim_step), N = 12, 16
    kernel_figures(b)
