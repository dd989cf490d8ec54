"""The kernel's controller step against the derivation's own symbolic forms of the control law
(27) and of the update-law regressor of (44): u = −k J_rᵀ Π̂_νᵀ e and, with Γ = I, Θ̂̇ = αW̄ᵀp̃ + W3ᵀe."""
import ctypes as ct

import numpy as np
import pytest
import symengine as se

from vsgen.derive.geometry import CONFIGURATIONS
from vsgen.derive.model import Model
from vsgen.derive.sampling import Evaluator, random_rotation, sample_state
from vsgen.runtime.backends import load_backend

DP = ct.POINTER(ct.c_double)


@pytest.mark.parametrize("cfg", sorted(CONFIGURATIONS))
def test_kernel_step_equals_symbolic_control_and_update_regressor(models, cfg):
    m = models[cfg]
    ev = Evaluator(m)
    th = se.DenseMatrix(m.p, 1, list(m.theta_hat))
    alpha_sym = se.Symbol("alpha_")
    g_sym = m.update_regressor(th, alpha_sym)
    ctl_sym = m.control_factor(th)
    g_fn = se.Lambdify(ev.symbols + [alpha_sym], list(g_sym), real=True)
    be = load_backend(cfg, "c")
    lib, pre = be.lib, be.spec["c_prefix"]
    step = getattr(lib, f"{pre}_controller_step")
    step.argtypes = [DP] * 7 + [ct.c_double] * 3 + [DP] * 6 + [ct.POINTER(ct.c_longlong)]
    getattr(lib, f"{pre}_work_size").restype = ct.c_int
    getattr(lib, f"{pre}_iwork_size").restype = ct.c_int
    work = np.zeros(getattr(lib, f"{pre}_work_size")())
    iwork = np.zeros(getattr(lib, f"{pre}_iwork_size")(), dtype=np.int64)
    rng = np.random.default_rng(7)
    n, p, k, alpha = m.n_points, m.p, 3e-4, 1.7
    for _ in range(10):
        st = sample_state(m, ev, rng, R_r=random_rotation(rng), nu=np.zeros(6))
        vec = st["vector"]
        R_r = vec[ev.symbols.index(m.s.R_r[0, 0]):][:9].reshape(3, 3)
        x_r = vec[ev.symbols.index(m.s.x_r[0]):][:3]
        J = rng.normal(size=(6, 6))
        p_pix, p_d, theta_hat = st["p"], st["p_d"], st["theta_hat"]
        out = {"u": np.zeros(6), "p_hat": np.zeros(2 * n), "z_hat": np.zeros(n),
               "td": np.zeros(p), "Gd": np.zeros(p * p)}
        ins = [np.ascontiguousarray(a, dtype=float) for a in
               (R_r.ravel(order="F"), x_r, J.ravel(order="F"), p_pix, p_d, theta_hat, np.eye(p).ravel())]
        step(*[a.ctypes.data_as(DP) for a in ins], k, alpha, 0.0,
             *[o.ctypes.data_as(DP) for o in out.values()], work.ctypes.data_as(DP),
             iwork.ctypes.data_as(ct.POINTER(ct.c_longlong)))
        # the symbolic control law: ν-space factor, then u = −k J_rᵀ (Π̂_νᵀ e)
        u_sym = -k * J.T @ ev(ctl_sym, st)
        assert np.max(np.abs(out["u"] - u_sym)) <= 1e-11 * np.max(np.abs(u_sym))
        # the symbolic regressor at the applied u (W3 depends on ν = J_r u)
        i_nu = ev.symbols.index(m.s.nu[0])
        v = vec.copy()
        v[i_nu:i_nu + 6] = J @ out["u"]
        g = np.asarray(g_fn(np.concatenate([v, [alpha]])), dtype=float).ravel()
        assert np.max(np.abs(out["td"] - g)) <= 1e-10 * np.max(np.abs(g))
