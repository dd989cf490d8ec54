"""The geometry behind the camera figures: camera poses against the projection's depths,
camera velocity against finite differences of the pose, conditioning against numpy."""
from __future__ import annotations

import numpy as np
import pytest

from vsgen.runtime import scenario as sc
from vsgen.runtime.io import plots
from vsgen.runtime.io.figures import geometry
from vsgen.runtime.model.kinematics import jacob0


def _motion(s, T: int = 41, dt: float = 0.01):
    rng = np.random.default_rng(3)
    u = rng.normal(0.0, 0.3, 6)
    t = np.arange(T) * dt
    q = s.q0[None, :] + t[:, None] * u[None, :]
    return t, q, np.repeat(u[None, :], T, axis=0)


def _skew_inv(S: np.ndarray) -> np.ndarray:
    return np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]]) / 2.0


@pytest.mark.parametrize("name", ["S1", "S2"])
def test_camera_twist_matches_finite_differences(name: str) -> None:
    s = sc.load(name)
    t, q, u = _motion(s)
    v, w = geometry.camera_twist(s, q, u)
    h = t[1] - t[0]
    if s.configuration == "camera_in_hand":
        R, c = geometry.camera_poses(s, q)          # base -> camera, centre in base
        k = 20
        v_fd = R[k] @ (c[k + 1] - c[k - 1]) / (2 * h)
        dRcb = (R[k + 1].T - R[k - 1].T) / (2 * h)  # camera -> base, differentiated
        w_fd = R[k] @ _skew_inv(dRcb @ R[k])
    else:                                           # the end effector seen from the camera
        from vsgen.runtime.model.kinematics import fkine
        k = 20
        (Rm, xm), (Rp, xp), (Rk, _) = fkine(q[k - 1], s.dh), fkine(q[k + 1], s.dh), fkine(q[k], s.dh)
        v_fd = s.R_c @ (xp - xm) / (2 * h)
        w_fd = s.R_c @ _skew_inv((Rp - Rm) / (2 * h) @ Rk.T)
    assert np.allclose(v[k], v_fd, atol=1e-4 * max(1.0, np.abs(v_fd).max()))
    assert np.allclose(w[k], w_fd, atol=1e-4 * max(1.0, np.abs(w_fd).max()))


def test_camera_pose_sees_the_points_at_their_depths() -> None:
    s = sc.load("S1")
    from vsgen.runtime.backends import load_backend
    be = load_backend(s.configuration, backend="numpy")
    R, c = geometry.camera_poses(s, s.q0[None, :])
    R_r, x_r = be.fkine(s.q0, s.dh)
    _, z = be.pixels(s.A_bar, s.R_c, s.p_c, s.x_p, R_r, x_r)
    m = R[0] @ (np.asarray(s.x_p) - c[0][:, None])   # camera coordinates of the points
    assert np.allclose(m[2], np.asarray(z).ravel(), rtol=1e-10)
    assert np.all(m[2] > 0)                          # in front of the camera: z axis at them


def test_conditioning_series() -> None:
    s = sc.load("S1")
    t, q, u = _motion(s, T=5)
    from vsgen.runtime.backends import load_backend
    be = load_backend(s.configuration, backend="numpy")
    theta = np.asarray(be.theta(s.A_bar, s.R_c, s.p_c, s.x_p))
    p = np.array([np.asarray(be.pixels(s.A_bar, s.R_c, s.p_c, s.x_p, *be.fkine(qk, s.dh))[0])
                  .ravel() for qk in q])
    d = plots.unpack({"t": t, "q": q, "u": u, "p": p, "theta_hat": np.repeat(theta[None], 5, 0)},
                     {"p_d": s.p_d})
    conds = geometry._conditions(d, s, np.arange(5))
    assert np.allclose(conds["J_r"], [np.linalg.cond(jacob0(qk, s.dh)) for qk in q])
    assert np.allclose(conds["Pi_hat"], conds["Pi"])          # Θ̂ = Θ: the same matrix
    assert np.all(conds["Pi"] > 1.0)


def test_geometry_figures_for_both_configurations() -> None:
    for name in ("S1", "S2"):
        s = sc.load(name)
        t, q, u = _motion(s, T=30)
        figs = plots.build_figures({"t": t, "q": q, "u": u, "e": np.zeros((30, 8))},
                                   {"p_d": s.p_d, "title": name}, s)
        assert {"camera_velocity", "camera_path_3d"} <= set(figs)
        ax3 = figs["camera_path_3d"].axes[0]
        labels = [x.get_text() for x in ax3.get_legend().get_texts()]
        assert any("arm at start" in x for x in labels) and any("arm at end" in x for x in labels)
        assert ax3.get_xlabel() == "x [m]"
        v_ax, w_ax = figs["camera_velocity"].axes
        assert v_ax.get_ylabel() == "linear [m/s]" and w_ax.get_ylabel() == "angular [rad/s]"


@pytest.mark.parametrize("arm", ["puma560", "ur5", "panda"])
def test_batched_kinematics_are_fkine_and_jacob0_per_sample(arm: str) -> None:
    from vsgen.runtime.model.kinematics import fkine
    from vsgen.runtime.scenario.arm import arm_by_name
    from vsgen.runtime.sim.verdicts import as_chain
    chain = as_chain(arm_by_name(arm)[0])
    q = np.random.default_rng(5).uniform(-np.pi, np.pi, (7, chain.n))
    R, x, J = geometry.kinematics(chain, q)
    assert R.shape == (7, 3, 3) and x.shape == (7, 3) and J.shape == (7, 6, chain.n)
    for k, qk in enumerate(q):
        R_k, x_k = fkine(qk, chain)
        assert np.allclose(R[k], R_k, atol=1e-13) and np.allclose(x[k], x_k, atol=1e-13)
        assert np.allclose(J[k], jacob0(qk, chain), atol=1e-13)
    # mutation: one joint angle off moves the tool and the Jacobian
    q2 = q.copy()
    q2[:, 1] += 1e-3
    assert not np.allclose(geometry.kinematics(chain, q2)[2], J, atol=1e-6)
