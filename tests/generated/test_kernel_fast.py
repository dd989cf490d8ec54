"""The fast kernel keeps the mathematics and the benchmark counts what it runs: the FLOP count
the floor is built on equals what a counting build of the generated C executes, and the Euler
step (its Γ update over NR rows only) agrees with the plain Euler step of the CasADi route.
Held elsewhere: the RK4 step against the plain RK4 of the CasADi route
(test_backends.py::test_c_closed_loop_matches_casadi_over_20_rk4_steps), and Γ̇ of the
upper-triangle tiles against numpy's −2YᵀY, exactly symmetric
(test_backends.py::test_kernel_controller_step_matches_numpy_update_terms)."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from vsgen.runtime.backends import load_backend
from vsgen.runtime.backends.manifest import load_manifest
from vsgen.runtime.sim.simulation import Simulation
from vsgen.studies.bench_kernel import (
    KernelSizes,
    _state_inputs,
    _tile_entries,
    saturation_flops,
    sim_step_flops,
    step_flops,
)

HERE = Path(__file__).resolve().parent
CONFIGS = ("camera_in_hand", "fixed_camera")


def test_tile_entries_cover_the_upper_triangle():
    for p in (3, 8, 24, 120, 147, 336):
        assert p * (p + 1) // 2 <= _tile_entries(p) <= p * (p + 1) // 2 + 32 * p // 4 + 32
    assert _tile_entries(120) == 7680


def test_counts_grow_as_the_algorithm_says():
    small, big = (KernelSizes(N=n, p=12 + 27 * n, nj=6, wb=52 * n, w3=48 * n) for n in (4, 16))
    assert step_flops(small) == 196776 and sim_step_flops(small) == 867657
    # the Γ update over the 4NR stage rows (4NR p(p + 1)) takes most of the RK4 step at large N
    assert 0.7 < 4 * big.nr * big.p * (big.p + 1) / sim_step_flops(big) < 1.0
    assert 0.5 < 4 * small.nr * small.p * (small.p + 1) / sim_step_flops(small) < 0.7


@pytest.mark.integration
@pytest.mark.skipif(shutil.which("g++") is None or shutil.which("gcc") is None,
                    reason="needs gcc and g++")
@pytest.mark.parametrize("cfg", CONFIGS)
def test_flop_count_matches_a_counting_build(cfg, tmp_path):
    """The kernel compiled as C++ with a counting double executes exactly the FLOPs of the
    benchmark's formula (executed form), saturation included when the control saturated."""
    man = load_manifest()
    spec = man.config(cfg)
    folder, prefix = man.root / cfg, spec["c_prefix"]
    be = load_backend(cfg, "c")
    inputs = tmp_path / "inputs.bin"
    _state_inputs(be, inputs, 5)
    fn_o, exe = tmp_path / "functions.o", tmp_path / "flop_counter"
    subprocess.run(["gcc", "-std=c99", "-O1", "-c", str(folder / f"{prefix}_functions.c"),
                    "-o", str(fn_o)], check=True, capture_output=True)
    subprocess.run(["g++", "-std=c++17", "-O1", f"-I{folder}",
                    f'-DKERNEL_C="{prefix}_kernel.c"', f"-DPREFIX={prefix}",
                    str(HERE / "flop_counter.cpp"), str(fn_o), "-o", str(exe)],
                   check=True, capture_output=True)
    out = subprocess.run([str(exe), str(inputs)], check=True, capture_output=True, text=True)
    counted = {k: float(v) for k, v in (line.split() for line in out.stdout.splitlines())}
    assert counted["projections"] == 0          # the formula leaves the projection out
    sizes = KernelSizes.of(spec, man.n_joints)
    sat = saturation_flops(sizes)
    step = step_flops(sizes, executed=True)
    assert counted["step"] in (step, step + sat), (counted["step"], step, sat)
    rk4 = sim_step_flops(sizes, executed=True)
    assert counted["sim_step"] in [rk4 + n * sat for n in range(5)], (counted["sim_step"], rk4)
    assert step_flops(sizes) < counted["step"] < 1.1 * step_flops(sizes) + sat


@pytest.mark.integration
@pytest.mark.parametrize("name, cfg", [("S1", "camera_in_hand"), ("S2", "fixed_camera")])
def test_euler_step_matches_the_plain_euler_step(name, cfg):
    c, cas = load_backend(cfg, "c"), load_backend(cfg, "casadi")
    sim = Simulation(name, backend=c)
    s, ctl = sim.scenario, sim.scenario.controller
    args = (s.A_bar, s.R_c, s.p_c, s.x_p, s.dh, s.p_d, ctl.k, sim.alpha, ctl.epsilon, ctl.u_max)
    loops = {b.name: b.closed_loop(*args, adapt=True, theta=sim.theta) for b in (c, cas)}
    G0 = np.diag(sim.gamma0_diag)
    st = {k: lp.initial_state(np.asarray(s.q0, float), sim.theta_hat0.copy(), G0)
          for k, lp in loops.items()}
    p = c.n_params
    for _ in range(10):
        for k in st:
            st[k], _info = loops[k].step(st[k], float(s.integrator.dt), method="euler")
    got, want = st["c"].x, st["casadi"].x
    G = slice(6 + p, 6 + p + p * p)
    assert np.max(np.abs(got[G] - want[G])) <= 1e-9 * np.max(np.abs(want[G]))
    assert np.max(np.abs(got - want)) <= 1e-9 * np.max(np.abs(want))
    assert not np.array_equal(got[G], np.asarray(G0).ravel(order="F"))   # Γ moved
    Gm = st["c"].Gamma
    assert np.array_equal(Gm, Gm.T)
