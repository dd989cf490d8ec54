"""The implemented update law against the printed equations (27), (44)–(49) with the corrected
(38), evaluated by an independent numpy model (``paper_law``) at random states.

The routes compared are the Python closed loop (numpy backend; the CasADi route shares its
code) and the generated C kernel's right-hand side. Mutations of the implementation (the sign
of W3ᵀe, of αW̄ᵀp̃, of Γ̇) must make the comparison fail: a sign error shared by the derivation
and the runtime would not survive this test.
"""
from __future__ import annotations

import numpy as np
import pytest

from vsgen.runtime.backends import closed_loop as closed_loop_module
from vsgen.runtime.backends import load_backend
from vsgen.runtime.backends.base import ClosedLoopState
from vsgen.runtime.model.kinematics import PUMA560

from .paper_law import dh_fkine, dh_jacob0, fit_pose_maps, paper_step, skew_exp

CONFIGS = ("camera_in_hand", "fixed_camera")
TOL = 1e-6          # the reference's own error (differences, fit) is below 1e-8
DH = (PUMA560.a, PUMA560.d, PUMA560.alpha, PUMA560.offset)


def _intrinsics(rng) -> np.ndarray:
    fku, fkv = rng.uniform(600, 1000, 2)
    phi = rng.uniform(np.radians(85), np.radians(95))
    return np.array([[fku, fku / np.tan(phi), rng.uniform(280, 360)],
                     [0.0, fkv / np.sin(phi), rng.uniform(200, 280)]])


def _random_phys(n: int):
    def draw(rng):
        return (_intrinsics(rng), skew_exp(rng.normal(size=3)), rng.uniform(-0.3, 0.3, 3),
                rng.uniform(-1, 1, (3, n)))
    return draw


def _case(config: str, be, rng) -> dict:
    """A pose, true unknowns with the points 0.5–1.5 m in front of the camera, a wrong Θ̂."""
    n = be.n_points
    while True:
        q = rng.uniform(-1.5, 1.5, 6)
        R_r, x_r = dh_fkine(q, *DH)
        A_bar, R_c, p_c = _intrinsics(rng), skew_exp(rng.normal(size=3)), rng.uniform(-0.1, 0.1, 3)
        m = np.vstack([rng.uniform(-0.2, 0.2, (2, n)), rng.uniform(0.5, 1.5, n)])
        if config == "camera_in_hand":
            x_p = x_r[:, None] + R_r @ (R_c.T @ m - p_c[:, None])
        else:   # x_c in p_c, the marker points s_i in x_p
            x_p = rng.uniform(-0.1, 0.1, (3, n))
            p_c = x_r + R_r @ x_p[:, 0] - R_c.T @ m[:, 0]
            if np.min((R_c @ (x_r[:, None] + R_r @ x_p - p_c[:, None]))[2]) < 0.3:
                continue
        wrong = (A_bar * rng.uniform(0.9, 1.1, (2, 3)), R_c @ skew_exp(rng.normal(0, 0.05, 3)),
                 p_c + rng.uniform(-0.02, 0.02, 3), x_p + rng.uniform(-0.02, 0.02, x_p.shape))
        theta_hat = be.theta(*wrong)
        z_hat = be.predict(R_r, x_r, theta_hat)[1]
        if np.min(z_hat) > 0.2:
            break
    p, _ = be.pixels(A_bar, R_c, p_c, x_p, R_r, x_r)
    A = rng.normal(size=(be.n_params, be.n_params))
    Gamma = 1e-4 * (A @ A.T / be.n_params + 0.1 * np.eye(be.n_params))
    return {"q": q, "R_r": R_r, "x_r": x_r, "truth": (A_bar, R_c, p_c, x_p),
            "p": p, "p_d": p + rng.normal(0, 20, 2 * n), "theta_hat": theta_hat, "Gamma": Gamma,
            "k": 1e-4, "alpha": float(rng.uniform(5, 20))}


def reference(config: str, be, case: dict, rng) -> dict:
    maps, resid = fit_pose_maps(config, be.theta, _random_phys(be.n_points), case["R_r"],
                                case["x_r"], rng, n_samples=2 * be.n_params)
    assert resid < 1e-9, f"the numerators and depths are not linear in Θ: residual {resid:.2e}"
    return paper_step(maps, dh_jacob0(case["q"], DH), case["p"], case["p_d"], case["theta_hat"],
                      case["Gamma"], case["k"], case["alpha"])


def _split(dx: np.ndarray, p: int) -> dict:
    return {"u": dx[:6], "theta_dot": dx[6:6 + p],
            "Gamma_dot": dx[6 + p:6 + p + p * p].reshape(p, p, order="F")}


def implemented_step(be, case: dict) -> dict:
    """u, Θ̂̇ and Γ̇ from the backend's closed loop (no saturation, projection inactive)."""
    loop = be.closed_loop(*case["truth"], PUMA560, case["p_d"], case["k"], case["alpha"], 1e-3,
                          0.0, adapt=True)
    x = ClosedLoopState.pack(case["q"], case["theta_hat"], case["Gamma"], float("nan")).x
    if be.name == "c":
        dx, info = np.empty(loop.n_state), np.empty(loop.n_info)
        x = np.ascontiguousarray(x)
        loop._rhs(x.ctypes.data, loop._pp, dx.ctypes.data, info.ctypes.data, loop._pw, loop._piw)
        out = _split(dx, be.n_params)
        out["proj_active"] = int(info[7 + 6 * be.n_points])
    else:
        dx, info = loop._rhs(x)
        out = _split(dx, be.n_params)
        out["proj_active"] = info["proj_active"]
    return out


def _rel(got, want) -> float:
    return float(np.max(np.abs(np.asarray(got) - want)) / np.max(np.abs(want)))


def _errors(be, config: str, seed: int, n_cases: int = 3) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    worst = {"u": 0.0, "theta_dot": 0.0, "Gamma_dot": 0.0}
    for _ in range(n_cases):
        case = _case(config, be, rng)
        want, got = reference(config, be, case, rng), implemented_step(be, case)
        assert got["proj_active"] == 0
        for key in worst:
            worst[key] = max(worst[key], _rel(got[key], want[key]))
    return worst


@pytest.fixture(scope="module", params=CONFIGS)
def numpy_route(request):
    return request.param, load_backend(request.param, "numpy")


def test_python_route_follows_the_printed_equations(numpy_route):
    config, be = numpy_route
    err = _errors(be, config, seed=1)
    assert max(err.values()) < TOL, err


def _flip_W3e(Gamma, W3, Wbar, e, p_tilde, alpha):
    g = alpha * Wbar.T @ p_tilde - W3.T @ e
    Y = Wbar @ Gamma
    return Gamma @ g, -2.0 * Y.T @ Y, g


def _flip_Wp(Gamma, W3, Wbar, e, p_tilde, alpha):
    g = -alpha * Wbar.T @ p_tilde + W3.T @ e
    Y = Wbar @ Gamma
    return Gamma @ g, -2.0 * Y.T @ Y, g


def _flip_Gamma_dot(Gamma, W3, Wbar, e, p_tilde, alpha):
    td, Gd, g = closed_loop_module.__dict__["_original_update_terms"](Gamma, W3, Wbar, e, p_tilde,
                                                                       alpha)
    return td, -Gd, g


@pytest.mark.parametrize("mutant, key", [(_flip_W3e, "theta_dot"), (_flip_Wp, "theta_dot"),
                                         (_flip_Gamma_dot, "Gamma_dot")])
def test_mutated_update_law_fails_the_reference(numpy_route, monkeypatch, mutant, key):
    config, be = numpy_route
    monkeypatch.setitem(closed_loop_module.__dict__, "_original_update_terms",
                        closed_loop_module.update_terms)
    monkeypatch.setattr(closed_loop_module, "update_terms", mutant)
    err = _errors(be, config, seed=2, n_cases=1)
    assert err[key] > 100 * TOL, (mutant.__name__, err)


@pytest.mark.integration
@pytest.mark.parametrize("config", CONFIGS)
def test_c_kernel_follows_the_printed_equations(config):
    be = load_backend(config, "c")
    err = _errors(be, config, seed=3)
    assert max(err.values()) < TOL, err
