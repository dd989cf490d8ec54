"""The kernel against the machine's floor, for ``vsgen bench``: the core's FMA peak measured
here, the FLOP counts of ``controller_step`` and of one RK4 ``sim_step`` from the algorithm, the
floors they give and the measured figures' ratios to them, and the RK4 step at more points.

FLOP counts (a multiply-add is 2 FLOPs; N points, p parameters, NR = 2N pixel rows, NJ joints;
``wb``, ``w3`` the nonzeros of the derived W̄ and W3; for camera_in_hand p = 12 + 27N, wb = 52N,
w3 = 48N), as the kernel's loops compute them:

* a stage: e = p − p_d and p̃ = p − p̂ (2NR), g = αW̄ᵀp̃ + W3ᵀe (2wb + 2w3 + p), Θ̂̇ = Γg (2p²),
  Y = W̄Γ (2wb·p); at the RK4 stages 2–4 the low-rank part of Γ_s = Γ − c·Y'ᵀY' adds Y'g and
  Θ̂̇ −= (NR(2p + 1) + 2NR·p), W̄Y'ᵀ (2wb·NR + NR²) and Y −= (W̄Y'ᵀ)Y' (2NR²·p);
* ``controller_step`` (:func:`step_flops`): one stage and Γ̇ = −2YᵀY on the upper triangle
  (2NR·p(p + 1)/2, and NR·p for −2Y);
* one RK4 ``sim_step`` (:func:`sim_step_flops`): four stages, the rate of s at each
  (4p + 2wb + 3NR), the stage points and the RK4 sum (14(p + NJ + 1) + 4NR + 3), and
  Γ_next = Γ + Σ c_r Y_rᵀY_r over the 4NR stage rows on the upper triangle
  (2·4NR·p(p + 1)/2 + 4NR·p + p(p + 1)/2).

At N = 4 (p = 120) that is 196,776 FLOPs for the step and 867,657 for the RK4 step. The kernel
computes whole 8 x 4 tiles (a few entries below the diagonal: 7,680 instead of 7,260 at p = 120)
over rows padded to a multiple of 24 and adds partial sums (:func:`_stage`); ``executed=True``
counts that, and a saturated control
adds :func:`saturation_flops` per stage. tests/generated/test_kernel_fast.py holds the executed
count to the kernel compiled with a counting ``double`` (tests/generated/flop_counter.cpp).

The floor of a figure is its FLOPs at the measured peak plus the measured time of the CasADi
core it calls (once per controller step, four times per RK4 step), the part the kernel does not
write. The projection is not counted (inactive at the benchmark's state).
"""
from __future__ import annotations

import subprocess
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vsgen.studies.bench_util import _log

if TYPE_CHECKING:
    from vsgen.studies.bench import Bench

# the kernel's performance targets (key -> upper limit), reported in extra.kernel_targets
TARGETS = {"c_step_floor_ratio": 1.8, "c_sim_step_floor_ratio": 2.0,
           "sim_step_N12_us": 250.0, "sim_step_N16_us": 500.0}

# independent FMA chains on the widest vectors the compiler enables (GCC/Clang vector
# extensions; the chains outnumber latency x throughput of two FMA pipes on any current core)
FMA_C = r"""/* vsgen bench: the core's FMA peak (written by vsgen bench). */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#if defined(__AVX512F__)
#define WIDTH 8
#elif defined(__AVX__)
#define WIDTH 4
#else
#define WIDTH 2
#endif
#define CHAINS 12
typedef double vec __attribute__((vector_size(WIDTH * 8)));

static double cpu_s(void) {
  struct timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int main(int argc, char** argv) {
  vec acc[CHAINS], m, c;
  long n, i, b, n_batch;
  int k;
  double sink = 0.0;
  if (argc != 3) { fprintf(stderr, "usage: %s n_inner n_batches\n", argv[0]); return 2; }
  n = atol(argv[1]);
  n_batch = atol(argv[2]);
  m = (vec){0} + 0.999999;
  c = (vec){0} + 1e-7;
  printf("width %d\n", WIDTH);
  for (b = 0; b < n_batch; ++b) {
    double t0, t1;
    for (k = 0; k < CHAINS; ++k) acc[k] = (vec){0} + 1e-3 * (double)(k + 1);
    t0 = cpu_s();
    for (i = 0; i < n; ++i)
      for (k = 0; k < CHAINS; ++k) acc[k] = acc[k] * m + c;
    t1 = cpu_s();
    for (k = 0; k < CHAINS; ++k) sink += acc[k][0];
    printf("%.9g\n", 2.0 * WIDTH * CHAINS * (double)n / (t1 - t0) * 1e-9);
  }
  fprintf(stderr, "sink %g\n", sink);
  return 0;
}
"""


@dataclass(frozen=True)
class KernelSizes:
    """The sizes the FLOP counts depend on (from a configuration's manifest entry)."""

    N: int
    p: int
    nj: int
    wb: int
    w3: int

    @property
    def nr(self) -> int:
        return 2 * self.N

    @classmethod
    def of(cls, spec: dict[str, Any], n_joints: int) -> KernelSizes:
        nnz = {o["name"]: int(o["nnz"]) for o in spec["functions"]["core"]["outputs"]}
        return cls(N=int(spec["sizes"]["N"]), p=int(spec["sizes"]["p"]), nj=n_joints,
                   wb=nnz["Wbar"], w3=nnz["W3"])


def _tile_entries(p: int) -> int:
    """Entries the kernel's 8 x 4 tiles compute for the upper triangle of a p x p product
    (whole tiles: a few below the diagonal too); p(p + 1)/2 are needed."""
    return sum(4 * 8 * (jb // 8 + 1) for jb in range(0, p, 4))


def _syrk(s: KernelSizes, k: int, executed: bool) -> int:
    """out = (B +) A'Y over k rows, upper triangle: 2k FLOPs an entry, and A = diag(c)·Y."""
    p = s.p
    entries = _tile_entries(p) if executed else p * (p + 1) // 2
    width = -(-p // 24) * 24 if executed else p          # the padded rows of A
    return 2 * k * entries + k * width


def _stage(s: KernelSizes, low_rank: bool, executed: bool = False) -> int:
    """One stage: e and p̃, g, Θ̂̇ = Γ_s g, Y = W̄Γ_s (with the low-rank part of Γ_s or not).
    ``executed``: the kernel's combinations of rows add their two sets of partial sums (one add
    an entry of each of the NR + 1 outputs) and Y'g's dots their 8 partial sums (7 adds)."""
    p, nr, wb = s.p, s.nr, s.wb
    flops = 2 * nr + 2 * (wb + s.w3) + p + 2 * p * p + 2 * wb * p
    if low_rank:
        flops += nr * (2 * p + 1) + 2 * nr * p + 2 * wb * nr + nr * nr + 2 * nr * nr * p
    if executed:
        flops += (nr + 1) * p + (7 * nr if low_rank else 0)
    return flops


def step_flops(s: KernelSizes, executed: bool = False) -> int:
    """FLOPs of controller_step's Γ algebra: g, Γg, W̄Γ and Γ̇ = −2YᵀY on the upper triangle.
    ``executed``: as the kernel's loops run them (whole tiles, padded rows), for the counted
    cross-check; otherwise the upper triangle exactly (the floor)."""
    return _stage(s, False, executed) + _syrk(s, s.nr, executed)


def sim_step_flops(s: KernelSizes, executed: bool = False) -> int:
    """FLOPs of one RK4 sim_step outside the CasADi functions (the module docstring's count)."""
    p, nr, ns = s.p, s.nr, s.p + s.nj + 1
    sdot = 4 * p + 2 * s.wb + 3 * nr
    stages = (4 * (_stage(s, False, executed) + sdot)
              + 3 * (_stage(s, True, executed) - _stage(s, False, executed)))
    points = 3 * 2 * ns + 8 * ns + 4 * nr + 3          # stage points, RK4 sum, weights
    return stages + points + _syrk(s, 4 * nr, executed) + p * (p + 1) // 2


def saturation_flops(s: KernelSizes) -> int:
    """What a saturated control adds at a stage (the scale, u and W3 rescaled)."""
    return 1 + s.nj + s.w3


def dense_step_flops(s: KernelSizes) -> int:
    """controller_step's FLOPs with Γ̇ formed in full (2NR·p², no symmetry): the count of the
    kernel before it used symmetry, kept for comparison."""
    return _stage(s, False) + 2 * s.nr * s.p * s.p


# --- the FMA peak ---------------------------------------------------------------------------

def fma_program(build: Path, quick: bool) -> tuple[Callable[[], float], int, str]:
    """The FMA microbenchmark compiled with the kernel's flags: a sampler (GFLOP/s of one
    batch, run in the step section's interleaved rounds so that the peak and the kernel's
    times see the same machine), the vector width in doubles, and the command that built it."""
    from vsgen.runtime.backends.compile import CFLAGS, compiler
    src = build / "vsgen_bench_fma.c"
    src.write_text(FMA_C)
    exe = build / "vsgen_bench_fma"
    # the kernel's flags; -std=c99 turns off contraction of a * b + c, so ask for it: this
    # program measures fused multiply-adds (the kernel asks for them through C99's fma)
    flags = [f for f in CFLAGS if f not in ("-shared", "-fPIC")] + ["-ffp-contract=fast"]
    cmd = [compiler(), *flags, str(src), "-o", str(exe)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"building the FMA benchmark failed ({' '.join(cmd)}):\n{proc.stderr}")
    n = 2_000_000 if quick else 20_000_000

    def batch() -> list[str]:
        return subprocess.run([str(exe), str(n), "1"], capture_output=True, text=True,
                              check=True).stdout.split()
    width = int(batch()[1])                                        # and a warm-up
    return lambda: float(batch()[2]), width, " ".join(cmd)


# --- the RK4 step at more points -------------------------------------------------------------

def _state_inputs(be: Any, path: Path, steps: int) -> None:
    """The timing program's inputs at N points: S1's targets plus points near their centroid,
    a perturbed estimate, Γ(0) = 1e-6·I, after ``steps`` RK4 steps (Γ dense)."""
    from vsgen.runtime import scenario as sc
    from vsgen.runtime.model import kinematics
    s = sc.load("S1")
    n = be.n_points
    rng = np.random.default_rng(1)
    extra = s.x_p.mean(axis=1)[:, None] + rng.uniform(-0.03, 0.03, (3, max(0, n - 4)))
    x_p = np.column_stack([s.x_p, extra])[:, :n]
    x_p_hat = np.column_stack([s.x_p_hat, extra + 0.01])[:, :n]
    R, x = kinematics.fkine(s.q_d, s.dh)
    th = be.theta(s.A_bar, s.R_c, s.p_c, x_p)
    p_d, _ = be.pixels(s.A_bar, s.R_c, s.p_c, x_p, R, x)
    loop = be.closed_loop(s.A_bar, s.R_c, s.p_c, x_p, s.dh, p_d, 1e-4, 11.0, 0.05, 1.0, theta=th)
    st = loop.initial_state(s.q0, be.theta(s.A_bar_hat, s.R_c_hat, s.p_c_hat, x_p_hat),
                            1e-6 * np.eye(be.n_params))
    for _ in range(steps):
        st, _info = loop.step(st, 1e-3)
    q = st.q
    R, x = be.fkine(q, s.dh)
    J = be.jacob0(q, s.dh)
    p, _z = be.pixels(s.A_bar, s.R_c, s.p_c, x_p, R, x)
    F = lambda a: np.asarray(a, float).ravel(order="F")  # noqa: E731
    np.concatenate([F(R), F(x), F(J), F(p), F(p_d), F(st.theta_hat), F(st.Gamma),
                    [1e-4, 11.0, 1.0], st.x, loop.params]).astype(np.float64).tofile(path)


def sim_step_at(n_points: int, bench: Bench) -> tuple[list[float], KernelSizes]:
    """Samples (µs) of one RK4 sim_step in C at ``n_points`` points (code derived on demand)
    and the sizes of that code."""
    from vsgen.runtime.backends.c_backend import CBackend
    from vsgen.runtime.backends.locate import find_manifest
    from vsgen.studies.bench_timing import TimingProgram
    m = find_manifest(n_points, 6)
    be = CBackend(m, "camera_in_hand")
    folder = m.root / "camera_in_hand"
    inputs = bench.tmp / f"inputs_N{n_points}.bin"
    _state_inputs(be, inputs, 20 if bench.quick else 200)
    prog = TimingProgram(folder, be.prefix, be.library_path, bench.tmp, f"N{n_points}")
    n = 20 if bench.quick else max(20, 40000 // n_points ** 2)
    prog.run("sim", n, 1, inputs)                                    # warm-up
    return prog.run("sim", n, bench.batches, inputs)[0], KernelSizes.of(
        m.config("camera_in_hand"), m.n_joints)


# --- the section ----------------------------------------------------------------------------

def kernel_figures(bench: Bench) -> None:
    """fma_gflops, the floors and their ratios (c_step_us, c_core_us, c_sim_step_us of this
    run), sim_step_N12_us and sim_step_N16_us, into ``bench``."""
    from vsgen.runtime.backends import load_manifest
    if bench.median("fma_gflops") is None:
        raise RuntimeError("kernel_figures needs the step section's fma_gflops samples")
    man = load_manifest()
    sizes = KernelSizes.of(man.config("camera_in_hand"), man.n_joints)
    flops = {"step": step_flops(sizes), "sim_step": sim_step_flops(sizes)}
    bench.extra["flops_controller_step"] = flops["step"]
    bench.extra["flops_sim_step"] = flops["sim_step"]
    bench.extra["flops_controller_step_dense_gamma_dot"] = dense_step_flops(sizes)
    peak, core = bench.median("fma_gflops"), bench.median("c_core_us")
    for key, fl, cores in (("c_step", flops["step"], 1), ("c_sim_step", flops["sim_step"], 4)):
        if peak and core is not None and bench.median(f"{key}_us") is not None:
            floor = fl / (peak * 1e3) + cores * core
            bench.record(f"{key}_floor_us", [floor],
                         f"{fl} FLOP at {peak:.3g} GFLOP/s + {cores} x c_core_us")
            bench.ratio(f"{key}_floor_ratio", f"{key}_us", f"{key}_floor_us")
    # --quick is a smoke test: N = 5 runs the same code path without deriving the large trees
    for n in (5,) if bench.quick else (12, 16):
        _log(f"kernel: one RK4 step at N = {n} (derives and compiles the code once)")
        try:
            samples, at_n = sim_step_at(n, bench)
        except Exception as exc:
            bench.notes.append(f"sim_step_N{n}_us: {type(exc).__name__}: {exc}")
            continue
        bench.record(f"sim_step_N{n}_us", samples, f"C loop of sim_step, RK4, N = {n}, p = {at_n.p}")
        bench.extra[f"flops_sim_step_N{n}"] = sim_step_flops(at_n)
        if peak:   # the Γ algebra alone at the peak (the CasADi functions are not timed there)
            bench.extra[f"sim_step_N{n}_flop_floor_us"] = sim_step_flops(at_n) / (peak * 1e3)
    bench.extra["kernel_targets"] = {
        key: {"value": v, "limit": limit, "met": v <= limit}
        for key, limit in TARGETS.items()
        if (v := bench.ratios.get(key, bench.median(key))) is not None}
