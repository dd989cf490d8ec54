"""The paper's matrices from the geometry (derive/model.py): rates, depths, B1, C1, Π, N ≥ 4."""
import numpy as np
import pytest
import symengine as se

from vsgen.derive import verify
from vsgen.derive.errors import DerivationError
from vsgen.derive.geometry import CAMERA_IN_HAND, CONFIGURATIONS, FIXED_CAMERA
from vsgen.derive.model import Model, time_derivative
from vsgen.derive.sampling import random_rotation
from vsgen.derive.symbols import Signals, skew, vector

CONFIG_NAMES = list(CONFIGURATIONS)


def rodrigues(w: np.ndarray) -> np.ndarray:
    """exp(S(w)), the rotation by |w| about w."""
    th = np.linalg.norm(w)
    if th == 0:
        return np.eye(3)
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


# --- bad input -----------------------------------------------------------------------------

@pytest.mark.parametrize("n", [3, 0, -2, 4.0, True])
@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_too_few_points_rejected(name, n):
    with pytest.raises(DerivationError, match="n_points"):
        Model(CONFIGURATIONS[name], n)


# --- N >= 4 points without new code --------------------------------------------------------

@pytest.mark.integration
@pytest.mark.parametrize("n", [5, 6])
def test_more_points_need_no_new_code(n):
    m = Model(CAMERA_IN_HAND, n)
    par = m.param
    assert m.p == 12 + 27 * n
    assert len([e for e in par.entries if e.point is None]) == 12
    assert all(len(par.theta1[i]) == 26 and len(par.theta2[i]) == 13 for i in range(n))
    assert (m.W3.rows, m.Wbar.rows, m.B1.rows, m.C1.rows) == (2 * n,) * 4
    results = verify.check_model(m, n_states=5)
    failed = [(r.identity, r.method, r.residual) for r in results if not r.passed]
    assert not failed
    # the 2N×2N excitation row, the rank row (p − 1) and the W3 count row are there for N points
    assert any(r.identity.startswith(f"λmin/λmax of ∫_window Π̂Π̂ᵀ ({2 * n}×{2 * n})") for r in results)
    assert any(r.identity.startswith(f"rank ∫W̄ᵀW̄ = {m.p - 1} of {m.p}") for r in results)
    assert any(f"of p = {m.p} entries" in r.identity for r in results)
    fd = verify.finite_difference_check(m, n_configs=3)
    assert fd.passed, fd.residual


# --- the time derivative ------------------------------------------------------------------

def _ee_point_expr():
    s = Signals(4)
    x = vector(["y1", "y2", "y3"])       # a constant point in the base frame
    expr = s.R_r.T * (x - s.x_r)
    want = s.R_r.T * (skew(x - s.x_r) * s.omega - s.v)
    return s, x, expr, want


def test_time_derivative_symbolic_generic_R_r():
    """d/dt R_rᵀ(x − x_r) = R_rᵀ(S(x − x_r)ω − v) for a generic (not orthogonal) R_r."""
    s, x, expr, want = _ee_point_expr()
    for k in range(3):
        d = time_derivative(expr[k], s)
        assert se.expand(d - want[k]) == 0
    # and a wrong sign of ω would be caught
    wrong = s.R_r.T * (skew(s.omega) * (x - s.x_r) - s.v)
    assert any(se.expand(time_derivative(expr[k], s) - wrong[k]) != 0 for k in range(3))


def test_time_derivative_numeric_rotation():
    """At random states with R_r a rotation, against a finite difference along
    R_r(t) = exp(S(ω)t) R_r, x_r(t) = x_r + v t (base-frame ν, docs/conventions.md#frames-and-jacobian)."""
    s, x, expr, want = _ee_point_expr()
    syms = list(s.R_r) + list(s.x_r) + list(s.nu) + list(x)
    d = se.DenseMatrix(3, 1, [time_derivative(expr[k], s) for k in range(3)])
    f_d = se.Lambdify(syms, list(d))
    f_w = se.Lambdify(syms, list(want))
    rng = np.random.default_rng(5)
    h = 1e-5
    for _ in range(20):
        R, xr, nu, pt = random_rotation(rng), rng.normal(size=3), rng.normal(size=6), rng.normal(size=3)
        vec = np.concatenate([R.ravel(), xr, nu, pt])
        got = np.asarray(f_d(vec), dtype=float).ravel()
        np.testing.assert_allclose(got, np.asarray(f_w(vec), dtype=float).ravel(), atol=1e-12)

        def f(t):
            return (rodrigues(nu[3:] * t) @ R).T @ (pt - (xr + nu[:3] * t))
        fd = (f(h) - f(-h)) / (2 * h)
        np.testing.assert_allclose(got, fd, atol=1e-8)


# --- depths and offsets: errata 5 and 10 ---------------------------------------------------

def _numeric(m: Model, R_c, R_r, x_r, p_c, pt, expr):
    vals = dict(zip(list(m.x.R_c) + list(m.s.R_r) + list(m.s.x_r) + list(m.x.p_c) + list(m.x.points[0]),
                    list(R_c.ravel()) + list(R_r.ravel()) + list(x_r) + list(p_c) + list(pt), strict=False))
    return float(se.sympify(expr).subs(vals))


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_depth_is_third_coordinate_in_camera_frame(models, name):
    """Erratum 5: z_i is the 3rd coordinate of m̄_i in F (origin at the camera centre)."""
    m = models[name]
    for i in range(m.n_points):
        assert se.expand(m.z[i] - m.mbar[i][2]) == 0
    rng = np.random.default_rng(2)
    for _ in range(5):
        R_c, R_r = random_rotation(rng), random_rotation(rng)
        x_r, p_c = rng.normal(size=3), rng.normal(size=3)
        axis = (R_r @ R_c.T)[:, 2] if name == "camera_in_hand" else R_c.T[:, 2]   # optical axis, base
        centre = x_r - R_r @ p_c if name == "camera_in_hand" else p_c            # camera centre, base
        d = rng.uniform(0.2, 2.0)
        lateral = np.cross(axis, rng.normal(size=3))
        target = centre + d * axis + lateral                                     # a point, base frame
        pt = target if name == "camera_in_hand" else R_r.T @ (target - x_r)      # s_i in the EE frame
        assert _numeric(m, R_c, R_r, x_r, p_c, pt, m.z[0]) == pytest.approx(d, rel=1e-10)
        pt0 = centre if name == "camera_in_hand" else R_r.T @ (centre - x_r)
        for k in range(3):
            assert _numeric(m, R_c, R_r, x_r, p_c, pt0, m.mbar[0][k]) == pytest.approx(0, abs=1e-12)


def test_in_hand_pc_is_ee_frame_offset_of_camera_centre(models):
    """Erratum 10: in (29) p_c is constant in the EE frame (camera centre at −p_c there),
    not "the position of the origin of F with respect to W expressed in F"."""
    m = models["camera_in_hand"]
    rng = np.random.default_rng(4)
    R_c, p_c = random_rotation(rng), rng.normal(size=3)
    centres = []
    for _ in range(3):
        R_r, x_r = random_rotation(rng), rng.normal(size=3)
        # m̄ is affine in the point: m̄ = G x + b; the camera centre is where m̄ = 0
        b = np.array([_numeric(m, R_c, R_r, x_r, p_c, np.zeros(3), m.mbar[0][k]) for k in range(3)])
        G = np.column_stack([[_numeric(m, R_c, R_r, x_r, p_c, np.eye(3)[j], m.mbar[0][k]) for k in range(3)]
                             for j in range(3)]) - b[:, None]
        centre = np.linalg.solve(G, -b)
        np.testing.assert_allclose(R_r.T @ (centre - x_r), -p_c, atol=1e-12)
        centres.append(centre)
    assert np.linalg.norm(centres[0] - centres[1]) > 1e-3     # it moves in W


# --- the error system --------------------------------------------------------------------

@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_matrix_shapes(models, name):
    m = models[name]
    assert (m.B1.rows, m.B1.cols) == (8, 6)
    assert (m.C1.rows, m.C1.cols) == (8, 6)
    assert (m.E1.rows, m.E1.cols) == (8, 8)
    assert (m.Pi_nu.rows, m.Pi_nu.cols) == (8, 6)
    assert len(m.Pi_u) == 8
    for r in range(8):
        assert m.E1[r, r] == m.s.p[r] - m.s.p_d[r]
        # C1 repeats ż_i for the u and v rows (eq. 56)
        assert all(m.C1[r, c] == m.C1[2 * (r // 2), c] for c in range(6))
    F = m.F1(m.z)
    assert all(F[r, c] == (1 / m.z[r // 2] if r == c else 0) for r in range(8) for c in range(8))


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_B1_block_i_uses_A_ei(models, name):
    """Erratum 3: block i of B1 contains the pixels of point i only (Ā_ei, not Ā_e1)."""
    m = models[name]
    pix = {str(v) for v in m.s.p}
    for i in range(m.n_points):
        for a, c in enumerate("uv"):
            used = {str(v) for r in [2 * i + a] for col in range(6)
                    for v in m.B1[r, col].free_symbols} & pix
            assert used == {f"{c}_{i + 1}"}, (i, a, used)


def test_fixed_camera_has_no_printed_rate():
    """The paper prints no rate for the fixed camera; the engine derives it (docs/conventions.md#fixed-camera)."""
    assert FIXED_CAMERA.printed_rate is None and CAMERA_IN_HAND.printed_rate is not None
