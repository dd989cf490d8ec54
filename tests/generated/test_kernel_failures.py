"""The kernel reports failures: a CasADi function that returns an error (forced by a macro in a
copy of the kernel) stops every entry point with the stage's code, and the C backend raises
BackendError naming the function; unknown integration methods are refused in the kernel and in
Python before the call."""
from __future__ import annotations

import ctypes as ct
import shutil

import numpy as np
import pytest

from vsgen.runtime import scenario as sc
from vsgen.runtime.backends import BackendError
from vsgen.runtime.backends.c_backend import CBackend
from vsgen.runtime.backends.casadi_backend import CasadiBackend
from vsgen.runtime.backends.manifest import generated_dir, load_manifest

CFG = "camera_in_hand"


def _tree_with_failing(tmp_path, function: str):
    """A copy of generated/ whose kernel sees ``function`` always return 1."""
    tree = tmp_path / "generated"
    shutil.copytree(generated_dir(), tree, ignore=shutil.ignore_patterns("__pycache__"))
    kernel = tree / CFG / f"vsgen_{CFG}_kernel.c"
    text = kernel.read_text()
    lines = text.splitlines(keepends=True)
    last = max(i for i, line in enumerate(lines) if line.startswith("#include"))
    lines.insert(last + 1, f"#define vsgen_{CFG}_{function}(arg, res, iw, w, mem) 1\n")
    kernel.write_text("".join(lines))
    return load_manifest(tree)


def _loop(be):
    s = sc.load("S1")
    th = be.theta(s.A_bar, s.R_c, s.p_c, s.x_p)
    loop = be.closed_loop(s.A_bar, s.R_c, s.p_c, s.x_p, s.dh, s.p_d, 1e-4, 11.0, 0.05, 1.0, theta=th)
    return loop, loop.initial_state(s.q0, th, 1e-6 * np.eye(be.n_params))


@pytest.mark.integration
@pytest.mark.parametrize("function", ["pixels", "core", "fkine"])
def test_failing_casadi_function_is_reported_by_every_entry_point(tmp_path, monkeypatch, function):
    monkeypatch.setenv("VSGEN_CACHE", str(tmp_path / "cache"))
    be = CBackend(_tree_with_failing(tmp_path, function), CFG)
    loop, st = _loop(be)
    name = f"vsgen_{CFG}_{function}"
    for call, entry in ((lambda: loop.step(st, 1e-3), "sim_step"),
                        (lambda: loop.step(st, 1e-3, "euler"), "sim_step"),
                        (lambda: loop.run(st, 1e-3, 3), "sim_run"),
                        (lambda: loop.evaluate(st), "rhs")):
        with pytest.raises(BackendError, match=rf"kernel {entry} failed .*{name}"):
            call()
    if function == "core":                       # controller_step calls only core
        fn = getattr(be.lib, f"vsgen_{CFG}_controller_step")
        fn.restype = ct.c_int
        p, nr = be.n_params, 2 * be.n_points
        bufs = [np.zeros(n) for n in (9, 3, 36, nr, nr, p, p * p, 6, nr, be.n_points, p, p * p)]
        work, iwork = np.zeros(loop.work.size), np.zeros(loop.iwork.size, dtype=np.int64)
        ptr = [b.ctypes.data_as(ct.POINTER(ct.c_double)) for b in bufs]
        status = fn(*ptr[:7], ct.c_double(1e-4), ct.c_double(1.0), ct.c_double(0.0), *ptr[7:],
                    work.ctypes.data_as(ct.POINTER(ct.c_double)),
                    iwork.ctypes.data_as(ct.POINTER(ct.c_longlong)))
        assert status == int(next(k for k, e in be.spec["kernel"]["errors"].items()
                                  if e["name"] == "core"))


@pytest.mark.integration
def test_unknown_method_is_refused_in_python_and_in_the_kernel(tmp_path, monkeypatch):
    monkeypatch.setenv("VSGEN_CACHE", str(tmp_path / "cache"))
    m = load_manifest()
    be = CBackend(m, CFG)
    loop, st = _loop(be)
    for bad in ("midpoint", "RK4"):
        with pytest.raises(BackendError, match=f"'{bad}' is not known"):
            loop.step(st, 1e-3, bad)
        with pytest.raises(BackendError, match=f"'{bad}' is not known"):
            loop.run(st, 1e-3, 2, bad)
    cas_loop, cas_st = _loop(CasadiBackend(m, CFG))
    with pytest.raises(BackendError, match="'midpoint' is not known"):
        cas_loop.step(cas_st, 1e-3, "midpoint")
    # the kernel itself: method 7 returns the method error and leaves x_next untouched
    x_next = np.full(loop.n_state, 123.0)
    info = np.zeros(loop.n_info)
    x = np.ascontiguousarray(st.x)
    status = loop._step(x.ctypes.data, loop._pp, 1e-3, 7, x_next.ctypes.data, info.ctypes.data,
                        loop._pw, loop._piw)
    assert status == 5 and be.spec["kernel"]["errors"]["5"]["name"] == "method"
    assert np.all(x_next == 123.0)
