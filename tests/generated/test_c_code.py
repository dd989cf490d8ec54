"""The generated C: strict C99 that compiles warning-free, no allocation, no mutable
static state, and a plain-C harness (tests/generated/harness.c) that runs the kernel's
controller_step and sim_step under AddressSanitizer + UndefinedBehaviorSanitizer (and valgrind)
with caller-allocated buffers, printing what the ctypes route of the C backend computes. The
laws' camera-rate loop (law_sensing.c) runs under ASan + UBSan from Python: that file alone
compiled with the sanitizers into a shared library, the rest from the runtime's build, in a
subprocess with libasan preloaded (so numpy's buffers, the caller's work and logs, carry
redzones; an out-of-bounds write of the last log row was seen to be reported)."""
from __future__ import annotations

import ctypes as ct
import os
import re
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from vsgen.runtime.backends import load_backend
from vsgen.runtime.backends.manifest import load_manifest
from vsgen.runtime.sim.simulation import Simulation

HERE = Path(__file__).resolve().parent
HARNESS = HERE / "harness.c"
CC = os.environ.get("CC", "gcc")
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wno-unused-parameter"]
SANITIZE = ["-fsanitize=address,undefined", "-fno-omit-frame-pointer", "-g"]
SCENARIO = {"camera_in_hand": "S1", "fixed_camera": "S2"}
CONFIGS = tuple(SCENARIO)
ALLOC = re.compile(r"\b(malloc|calloc|realloc|free|aligned_alloc|posix_memalign|valloc|alloca)\s*\(")
ALLOC_SYMBOLS = {"malloc", "calloc", "realloc", "free", "aligned_alloc", "posix_memalign", "valloc"}
MUTABLE_NM_TYPES = set("BbCDdGgSs")       # .data, .bss, common, small data: writable storage
SANITIZER_REPORT = re.compile(r"AddressSanitizer|LeakSanitizer|UndefinedBehaviorSanitizer|"
                              r"runtime error:|SUMMARY:")
DP = ct.POINTER(ct.c_double)
LP = ct.POINTER(ct.c_longlong)
N_RK4, N_EULER = 3, 1

pytestmark = [pytest.mark.integration,
              pytest.mark.skipif(shutil.which(CC) is None, reason=f"no C compiler '{CC}'")]


# --- helpers -------------------------------------------------------------------------------

def strip_comments(text: str) -> str:
    text = re.sub(r"/\*.*?\*/", lambda m: "\n" * m.group(0).count("\n"), text, flags=re.S)
    return re.sub(r"//[^\n]*", "", text)


def mutable_statics(text: str) -> list[str]:
    """Lines declaring a static variable that is not `static const` (pointers: `* const`).

    Lines starting with `static` are declarations of a function (the first of ``= ; ( [ {``
    after the name is a ``(`` not followed by ``*``) or of a variable."""
    bad = []
    for line in strip_comments(text).splitlines():
        m = re.match(r"\s*static\b(.*)", line)
        if not m:
            continue
        rest = m.group(1)
        k = re.search(r"[=;(\[{]", rest)
        if k and k.group(0) == "(" and not rest[k.end():].lstrip().startswith("*"):
            continue                                          # a function
        decl = rest[:k.start()] if k else rest
        if not re.match(r"\s*const\b", rest) or ("*" in decl and not re.search(r"\*\s*const\b", decl)):
            bad.append(line.strip())
    return bad


def rel_err(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape, (a.shape, b.shape)
    scale = max(float(np.max(np.abs(b))), 1e-300) if b.size else 1.0
    return float(np.max(np.abs(a - b))) / scale if b.size else 0.0


def assert_close(name: str, got, want, tol: float) -> None:
    got, want = np.asarray(got, float), np.asarray(want, float)
    assert np.all(np.isfinite(got)), f"{name}: non-finite entries {np.flatnonzero(~np.isfinite(got))[:5]}"
    err = rel_err(got, want)
    assert err <= tol, f"{name}: relative error {err:.3g} > {tol:g}"


def run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, **kw)


def compile_cmd(cfg: str, folder: Path) -> list[str]:
    return [f"-DVSGEN_PREFIX=vsgen_{cfg}", f'-DVSGEN_KERNEL_H="vsgen_{cfg}_kernel.h"', f"-I{folder}"]


# --- fixtures ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def manifest():
    return load_manifest()


@pytest.fixture(scope="module")
def builds(manifest, tmp_path_factory):
    """Everything compiled once, in parallel: each .c strictly (-c, also the objects of the
    valgrind build), and per configuration the harness with the sources under ASan+UBSan."""
    out = tmp_path_factory.mktemp("cbuild")
    jobs: dict[tuple, list[str]] = {}
    for cfg in CONFIGS:
        folder = manifest.root / cfg
        c = manifest.config(cfg)
        for src in c["c_sources"]:
            jobs[("strict", cfg, src)] = [CC, *STRICT, "-g", f"-I{folder}", "-c", str(folder / src),
                                          "-o", str(out / f"{Path(src).stem}.o")]
        jobs[("strict", cfg, "harness.c")] = [CC, *STRICT, "-g", *compile_cmd(cfg, folder), "-c",
                                              str(HARNESS), "-o", str(out / f"harness_{cfg}.o")]
        jobs[("asan", cfg)] = [CC, *STRICT, "-O0", *SANITIZE, *compile_cmd(cfg, folder), str(HARNESS),
                               *[str(folder / s) for s in c["c_sources"]],
                               "-o", str(out / f"harness_{cfg}_asan"), "-lm"]
        # the kernel as the runtime builds it (-march=native: its AVX2 path where the machine
        # has one), strictly and under the sanitizers
        kernel = folder / f"{c['c_prefix']}_kernel.c"
        jobs[("strict", cfg, "kernel_native")] = [CC, *STRICT, "-O3", "-march=native", f"-I{folder}",
                                                  "-c", str(kernel), "-o", str(out / f"native_{cfg}.o")]
        jobs[("asan_native", cfg)] = [CC, *STRICT, "-O1", "-march=native", *SANITIZE,
                                      *compile_cmd(cfg, folder), str(HARNESS),
                                      *[str(folder / s) for s in c["c_sources"]],
                                      "-o", str(out / f"harness_{cfg}_asan_native"), "-lm"]
    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 2)) as pool:
        futures = {k: pool.submit(run, cmd) for k, cmd in jobs.items()}
        results = {k: f.result() for k, f in futures.items()}
    results["seconds"] = time.perf_counter() - t0
    results["dir"] = out
    results["cmds"] = jobs
    return results


@pytest.fixture(scope="module")
def c_backends():
    return {cfg: load_backend(cfg, "c") for cfg in CONFIGS}


@pytest.fixture(scope="module")
def cases(c_backends, tmp_path_factory):
    """Per configuration: S1/S2-like inputs, the harness input file, and the ctypes results."""
    folder = tmp_path_factory.mktemp("harness_io")
    rng = np.random.default_rng(20240501)
    out = {}
    for cfg in CONFIGS:
        be = c_backends[cfg]
        sim = Simulation(SCENARIO[cfg], backend=be)
        s = sim.scenario
        ctl = s.controller
        q0 = np.asarray(s.q0, float)
        R_r, x_r = be.fkine(q0, s.dh)
        J_r = be.jacob0(q0, s.dh)
        p, _ = be.pixels(s.A_bar, s.R_c, s.p_c, s.x_p, R_r, x_r)
        th = np.asarray(sim.theta_hat0, float)
        P = be.n_params
        d = np.sqrt(np.asarray(sim.gamma0_diag, float))
        B = rng.normal(size=(P, P))
        Gamma = d[:, None] * (np.eye(P) + 0.5 * B @ B.T / P) * d[None, :]
        Gamma = 0.5 * (Gamma + Gamma.T)
        k, alpha, u_max = float(ctl.k), float(sim.alpha), float(ctl.u_max)
        loop = be.closed_loop(s.A_bar, s.R_c, s.p_c, s.x_p, s.dh, s.p_d, ctl.k, sim.alpha,
                              ctl.epsilon, ctl.u_max, adapt=True, theta=sim.theta)
        state = loop.initial_state(q0, th, Gamma)
        dt = float(s.integrator.dt)
        ctrl_in = [R_r.ravel(order="F"), x_r, J_r.ravel(order="F"), p, np.asarray(s.p_d, float), th,
                   Gamma.ravel(order="F")]
        sizes = [P, 2 * be.n_points, be.n_points, loop.n_state, loop.params.size, loop.n_info]
        lines = [" ".join(map(str, sizes))]
        lines += [" ".join(repr(float(v)) for v in a) for a in ctrl_in]
        lines.append(f"{k!r} {alpha!r} {u_max!r}")
        lines.append(" ".join(repr(float(v)) for v in state.x))
        lines.append(" ".join(repr(float(v)) for v in loop.params))
        lines.append(f"{dt!r} {N_RK4} {N_EULER}")
        path = folder / f"{cfg}.txt"
        path.write_text("\n".join(lines) + "\n")

        # the same through ctypes on the C backend's library
        lib, pre = be.lib, be.prefix
        step = getattr(lib, f"{pre}_controller_step")
        step.restype = ct.c_int
        step.argtypes = [DP] * 7 + [ct.c_double] * 3 + [DP] * 6 + [LP]
        getattr(lib, f"{pre}_work_size").restype = ct.c_int
        getattr(lib, f"{pre}_iwork_size").restype = ct.c_int
        work = np.zeros(getattr(lib, f"{pre}_work_size")())
        iwork = np.zeros(getattr(lib, f"{pre}_iwork_size")(), dtype=np.int64)
        res = {"u": np.zeros(6), "p_hat": np.zeros(2 * be.n_points), "z_hat": np.zeros(be.n_points),
               "theta_dot": np.zeros(P), "Gamma_dot": np.zeros(P * P)}
        ins = [np.ascontiguousarray(a, dtype=float) for a in ctrl_in]
        ret = step(*[a.ctypes.data_as(DP) for a in ins], k, alpha, u_max,
                   *[r.ctypes.data_as(DP) for r in res.values()], work.ctypes.data_as(DP),
                   iwork.ctypes.data_as(LP))
        res["ret"] = np.array([float(ret)])
        x = state
        for _ in range(N_RK4):
            x, info = loop.step(x, dt, method="rk4")
        res["x_rk4"], res["info_rk4"] = x.x.copy(), loop.info.copy()
        x = state
        for _ in range(N_EULER):
            x, info = loop.step(x, dt, method="euler")
        res["x_euler"], res["info_euler"] = x.x.copy(), loop.info.copy()
        out[cfg] = {"input": path, "ctypes": res, "sizes": sizes, "P": P, "n": be.n_points}
    return out


def parse_output(text: str) -> dict[str, np.ndarray]:
    out = {}
    for line in text.splitlines():
        name, count, *vals = line.split()
        assert int(count) == len(vals), f"harness line {name}: {count} announced, {len(vals)} given"
        out[name] = np.array([float(v) for v in vals])
    return out


def compare_with_ctypes(got: dict, case: dict, tol: float = 1e-12) -> None:
    want, P, n = case["ctypes"], case["P"], case["n"]
    assert got["sizes"].tolist() == case["sizes"]
    assert got["ret"][0] == 0 == want["ret"][0]
    for key in ("u", "p_hat", "z_hat", "theta_dot", "Gamma_dot"):
        assert_close(f"controller_step {key}", got[key], want[key], tol)
    blocks = {"q": slice(0, 6), "theta_hat": slice(6, 6 + P), "Gamma": slice(6 + P, 6 + P + P * P),
              "v_theta": slice(6 + P + P * P, None)}
    info = {"u": slice(0, 6), "p": slice(6, 6 + 2 * n), "z": slice(6 + 2 * n, 6 + 3 * n),
            "p_hat": slice(6 + 3 * n, 6 + 5 * n), "z_hat": slice(6 + 5 * n, 6 + 6 * n),
            "scale": slice(6 + 6 * n, 7 + 6 * n), "projections": slice(7 + 6 * n, 8 + 6 * n)}
    for method in ("rk4", "euler"):
        for name, sl in blocks.items():
            assert_close(f"sim_step {method} {name}", got[f"x_{method}"][sl], want[f"x_{method}"][sl], tol)
        assert got[f"info_{method}"].size == want[f"info_{method}"].size
        for name, sl in info.items():
            assert_close(f"sim_step {method} info {name}", got[f"info_{method}"][sl],
                         want[f"info_{method}"][sl], tol)


# --- static properties of the sources ------------------------------------------------------

def _sources(manifest) -> list[Path]:
    return [manifest.root / cfg / f for cfg in CONFIGS
            for f in manifest.config(cfg)["c_sources"] + manifest.config(cfg)["c_headers"]]


def test_every_c_source_compiles_strictly(builds, manifest):
    n = 0
    for key, res in builds.items():
        if isinstance(key, tuple) and key[0] == "strict":
            n += 1
            assert res.returncode == 0, f"{' '.join(builds['cmds'][key])}\n{res.stderr[-3000:]}"
            assert res.stderr.strip() == "", f"{key}: diagnostics:\n{res.stderr[-3000:]}"
    assert n == sum(len(manifest.config(c)["c_sources"]) + 2 for c in CONFIGS)


def test_no_heap_allocation_in_sources(manifest):
    for path in _sources(manifest):
        text = strip_comments(path.read_text())
        m = ALLOC.search(text)
        assert m is None, f"{path.name}: calls {m.group(1)} (line {text[:m.start()].count(chr(10)) + 1})"


def test_no_allocation_or_writable_storage_in_objects(builds, manifest):
    """nm of the compiled objects: no malloc & co. imported, nothing in .data/.bss/common."""
    if shutil.which("nm") is None:
        pytest.skip("no nm")
    for cfg in CONFIGS:
        for src in manifest.config(cfg)["c_sources"]:
            obj = builds["dir"] / f"{Path(src).stem}.o"
            rows = [line.split() for line in run(["nm", "-P", str(obj)]).stdout.splitlines()]
            undefined = {r[0] for r in rows if len(r) >= 2 and r[1] == "U"}
            assert not undefined & ALLOC_SYMBOLS, f"{src} imports {sorted(undefined & ALLOC_SYMBOLS)}"
            writable = [r[:2] for r in rows if len(r) >= 2 and r[1] in MUTABLE_NM_TYPES]
            assert writable == [], f"{src} has writable static storage: {writable}"


def test_static_regex_flags_mutable_state():
    """The line check below can fail: it flags every kind of mutable static."""
    bad = ["static int counter = 0;", "static double buf[10];", "  static long calls;",
           "static const char* name = \"x\";", "static int (*hook)(void) = 0;",
           "static casadi_real w[3];"]
    good = ["static const int W3_row[3] = {1, 2, 3};", "static const char* const s = \"x\";",
            "static int casadi_f0(const casadi_real** arg, casadi_real** res) {",
            "static double run_core(const double* R_r, const double* x_r,",
            "static inline casadi_real casadi_sq(casadi_real x) { return x*x;}",
            "/* static int commented = 0; */"]
    for line in bad:
        assert mutable_statics(line) == [line.strip()], line
    for line in good:
        assert mutable_statics(line) == [], line


def test_no_mutable_static_state_in_sources(manifest):
    n_static = 0
    for path in _sources(manifest):
        text = path.read_text()
        n_static += len(re.findall(r"(?m)^\s*static\b", text))
        assert mutable_statics(text) == [], f"{path.name}: mutable static state"
    assert n_static > 0          # the sources do have static tables and functions to check


# --- the harness ---------------------------------------------------------------------------

def _sanitizer_env() -> dict:
    env = dict(os.environ)
    env["ASAN_OPTIONS"] = "detect_leaks=1:abort_on_error=0:halt_on_error=1"
    env["UBSAN_OPTIONS"] = "halt_on_error=1:print_stacktrace=1"
    return env


@pytest.mark.parametrize("kind", ["asan", "asan_native"])
@pytest.mark.parametrize("cfg", CONFIGS)
def test_harness_under_asan_ubsan_matches_ctypes(builds, cases, cfg, kind):
    """Plain C (no -march) and the runtime's -march=native build (the kernel's AVX2 path on an
    AVX2 machine), each under ASan and UBSan, against ctypes."""
    res = builds[(kind, cfg)]
    assert res.returncode == 0, f"{' '.join(builds['cmds'][(kind, cfg)])}\n{res.stderr[-3000:]}"
    exe = builds["dir"] / f"harness_{cfg}_{kind}"
    proc = run([str(exe), str(cases[cfg]["input"])], env=_sanitizer_env(), timeout=300)
    assert proc.returncode == 0, f"harness exited {proc.returncode}:\n{proc.stderr[-4000:]}"
    assert not SANITIZER_REPORT.search(proc.stderr), proc.stderr[-4000:]
    compare_with_ctypes(parse_output(proc.stdout), cases[cfg])


def test_harness_rejects_mismatched_sizes(builds, cases, tmp_path):
    """The harness checks its input against the header (so a wrong layout cannot pass)."""
    cfg = CONFIGS[0]
    text = cases[cfg]["input"].read_text().split("\n", 1)
    bad = tmp_path / "bad.txt"
    bad.write_text("1 " + text[0].split(" ", 1)[1] + "\n" + text[1])
    proc = run([str(builds["dir"] / f"harness_{cfg}_asan"), str(bad)], env=_sanitizer_env(), timeout=60)
    assert proc.returncode == 2 and "do not match" in proc.stderr


@pytest.fixture(scope="module")
def plain_harness(builds, manifest):
    """The non-sanitized harness, linked from the strictly compiled objects."""
    exes = {}
    for cfg in CONFIGS:
        objs = [builds["dir"] / f"harness_{cfg}.o"]
        objs += [builds["dir"] / f"{Path(s).stem}.o" for s in manifest.config(cfg)["c_sources"]]
        exe = builds["dir"] / f"harness_{cfg}_plain"
        res = run([CC, *map(str, objs), "-o", str(exe), "-lm"])
        assert res.returncode == 0, res.stderr
        exes[cfg] = exe
    return exes


@pytest.mark.parametrize("cfg", CONFIGS)
def test_plain_harness_matches_ctypes(plain_harness, cases, cfg):
    proc = run([str(plain_harness[cfg]), str(cases[cfg]["input"])], timeout=120)
    assert proc.returncode == 0, proc.stderr
    compare_with_ctypes(parse_output(proc.stdout), cases[cfg])


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind is not installed")
@pytest.mark.parametrize("cfg", CONFIGS)
def test_harness_under_valgrind(plain_harness, cases, cfg):
    proc = run(["valgrind", "--error-exitcode=3", "--leak-check=full", "--errors-for-leak-kinds=definite",
                "--track-origins=yes", "-q", str(plain_harness[cfg]), str(cases[cfg]["input"])],
               timeout=600)
    assert proc.returncode == 0, f"valgrind exited {proc.returncode}:\n{proc.stderr[-4000:]}"
    assert "ERROR SUMMARY" not in proc.stderr or "ERROR SUMMARY: 0 errors" in proc.stderr, proc.stderr[-4000:]
    compare_with_ctypes(parse_output(proc.stdout), cases[cfg])


# --- the laws' camera-rate loop under the sanitizers ------------------------------------------

LAW_SENSING_RUN = """
import ctypes as ct, sys
import numpy as np
from vsgen.runtime import scenario as sc
from vsgen.runtime.backends.c_law_sampled import CLawSampledLoop
from vsgen.runtime.backends.law_sampled import PythonLawSampledLoop
from vsgen.runtime.sim.simulation import Simulation
so, name = sys.argv[1], sys.argv[2]
over = {"integrator.T": 0.7, "monitors.on_fov_exit": "continue", "camera.distortion": [0.05, -0.01],
        "robot.joint_noise_rad": 1e-3, "robot.qd_max": 0.8, "robot.q_min": [-3.2] * 6,
        "robot.q_max": [3.2] * 6, "controller.excitation_s": 0.3, "controller.history_s": 0.58}
for law in ("hybrid", "dls_excite"):
    s = sc.with_overrides(sc.load(name), {**over, "controller.law": law})
    ctl = Simulation(s, backend="c").controller
    be = ctl.be
    plain = ct.CDLL(str(be.library_path), mode=ct.RTLD_GLOBAL)   # its functions for law_sensing
    sanitized = ct.CDLL(so)

    class Both:
        def __getattr__(self, fn):
            return getattr(sanitized if "law_sensing" in fn else plain, fn)
    ref = ctl.loop()
    be.lib = Both()
    c = CLawSampledLoop(be, s, ref.plan, ref.opts)
    py = PythonLawSampledLoop(be, s, ref.plan, ref.opts)
    t, o = ref.plan.frame_steps * ctl.dt, ref.opts
    k = int(ref.plan.frame_steps[np.flatnonzero((t < o.history_s) & (o.history_s <= t + ref.plan.hold_s))[0]])
    a, la = c.run(ctl.initial_state(c), ctl.dt, k)
    b, lb = py.run(ctl.initial_state(py), ctl.dt, k)
    end, _ = c.run(a, ctl.dt, 700 - k)
    d = max(float(np.max(np.abs(la[key] - lb[key])) / np.max(np.abs(lb[key])))
            for key in ("q", "theta_hat", "u"))
    print(law, d, bool(np.isfinite(end.x).all()))
"""


@pytest.mark.parametrize("cfg", CONFIGS)
def test_law_sensing_run_under_asan_ubsan(manifest, tmp_path, cfg):
    """hybrid (the transpose flow's expm) and dls_excite (excitation, history, the recorded-data
    estimate) over 0.7 s with the camera, through the sanitized law_sensing_run: no report,
    and the rows before t_s those of the Python loop to 1e-9."""
    folder, c = manifest.root / cfg, manifest.config(cfg)
    src = folder / f"{c['c_prefix']}_law_sensing.c"
    so = tmp_path / "law_sensing_asan.so"
    res = run([CC, *STRICT, "-O1", "-fPIC", "-shared", *SANITIZE, f"-I{folder}", str(src),
               "-o", str(so)])
    assert res.returncode == 0, res.stderr
    libasan = run([CC, "-print-file-name=libasan.so"]).stdout.strip()
    if not Path(libasan).is_file():
        pytest.skip("no libasan.so to preload")
    script = tmp_path / "run.py"
    script.write_text(LAW_SENSING_RUN)
    env = dict(_sanitizer_env(), LD_PRELOAD=libasan,
               ASAN_OPTIONS="detect_leaks=0:abort_on_error=0:halt_on_error=1")
    name = {"camera_in_hand": "S1_CAMERA", "fixed_camera": "S2_CAMERA"}[cfg]
    proc = run([sys.executable, str(script), str(so), name], env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert not SANITIZER_REPORT.search(proc.stderr), proc.stderr[-4000:]
    rows = [line.split() for line in proc.stdout.splitlines()]
    assert [r[0] for r in rows] == ["hybrid", "dls_excite"]
    for law, diff, finite in rows:
        assert float(diff) < 1e-9 and finite == "True", (law, diff)
