"""Pin-hole projection (eq. 5, 29, fixed camera) and rotation helpers."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vsgen.runtime.model.camera import A_bar, is_rotation, mbar, project, rotation, rotx, roty, rotz


def random_rotation(rng):
    return rotation(rng.normal(size=3), rng.uniform(-np.pi, np.pi))


def test_A_bar_without_skew():
    A = A_bar(800.0, 700.0, 320.0, 240.0, np.pi / 2)
    np.testing.assert_allclose(A, [[800, 0, 320], [0, 700, 240]], atol=1e-12)
    np.testing.assert_allclose(A_bar(800.0, 700.0, 320.0, 240.0), A)


@pytest.mark.parametrize("phi_deg", [60.0, 80.0, 100.0, 135.0])
def test_A_bar_skew_formula(phi_deg):
    phi = np.radians(phi_deg)
    A = A_bar(800.0, 700.0, 320.0, 240.0, phi)
    assert A[0, 0] == 800.0 and A[1, 0] == 0.0 and A[0, 2] == 320.0 and A[1, 2] == 240.0
    assert A[0, 1] == pytest.approx(800.0 / np.tan(phi), rel=1e-12)
    assert A[1, 1] == pytest.approx(700.0 / np.sin(phi), rel=1e-12)


def test_point_on_optical_axis_hits_principal_point():
    A = A_bar(800.0, 800.0, 320.0, 240.0)
    p, z = project("camera_in_hand", A, np.eye(3), np.zeros(3), np.array([[0.0], [0.0], [2.0]]),
                   np.eye(3), np.zeros(3))
    np.testing.assert_allclose(p, [320.0, 240.0])
    np.testing.assert_allclose(z, [2.0])


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_camera_in_hand_matches_camera_pose_pipeline(seed):
    rng = np.random.default_rng(seed)
    A = A_bar(*rng.uniform(500, 900, 2), *rng.uniform(200, 400, 2), rng.uniform(1.2, 1.9))
    R_c, R_r = random_rotation(rng), random_rotation(rng)
    p_c, x_r = rng.normal(size=3) * 0.1, rng.normal(size=3)
    # camera pose in the base frame: axes R_r R_c^T, centre at -p_c in the EE frame
    R_bc, c = R_r @ R_c.T, x_r - R_r @ p_c
    m_cam = rng.uniform(-0.3, 0.3, (3, 5))
    m_cam[2] = rng.uniform(0.3, 2.0, 5)
    x_p = R_bc @ m_cam + c[:, None]
    p, z = project("camera_in_hand", A, R_c, p_c, x_p, R_r, x_r)
    np.testing.assert_allclose(z, m_cam[2], atol=1e-12)
    for i in range(5):
        np.testing.assert_allclose(p[2 * i:2 * i + 2], A @ m_cam[:, i] / m_cam[2, i], rtol=1e-12, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_fixed_camera_matches_homogeneous_pipeline(seed):
    rng = np.random.default_rng(seed)
    A = A_bar(800.0, 780.0, 320.0, 240.0, np.radians(85.0))
    R_c, R_r = random_rotation(rng), random_rotation(rng)
    x_c, x_r = rng.normal(size=3), rng.normal(size=3)
    s = rng.normal(size=(3, 4)) * 0.1
    T_r = np.eye(4)
    T_r[:3, :3], T_r[:3, 3] = R_r, x_r
    T_cb = np.eye(4)  # base -> camera
    T_cb[:3, :3], T_cb[:3, 3] = R_c, -R_c @ x_c
    m = (T_cb @ T_r @ np.vstack([s, np.ones(4)]))[:3]
    np.testing.assert_allclose(mbar("fixed_camera", R_c, x_c, s, R_r, x_r), m, atol=1e-12)
    p, z = project("fixed_camera", A, R_c, x_c, s, R_r, x_r)
    np.testing.assert_allclose(z, m[2], atol=1e-12)
    np.testing.assert_allclose(p.reshape(4, 2).T, (A @ m) / m[2], rtol=1e-11,
                               atol=1e-9)   # pixels near 0: a relative check alone fails


def test_project_rejects_bad_input():
    with pytest.raises(ValueError, match="configuration"):
        project("eye_to_hand", np.eye(2, 3), np.eye(3), np.zeros(3), np.ones((3, 4)),
                np.eye(3), np.zeros(3))
    with pytest.raises(ValueError, match="shape"):
        project("fixed_camera", np.eye(2, 3), np.eye(3), np.zeros(3), np.ones((4, 3)),
                np.eye(3), np.zeros(3))


def test_elementary_rotations_agree_with_rodrigues():
    for ang in (-2.0, 0.3, np.pi / 2):
        np.testing.assert_allclose(rotation([1, 0, 0], ang), rotx(ang), atol=1e-15)
        np.testing.assert_allclose(rotation([0, 2, 0], ang), roty(ang), atol=1e-15)
        np.testing.assert_allclose(rotation([0, 0, -1], -ang), rotz(ang), atol=1e-15)
    np.testing.assert_allclose(rotz(np.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    axis = np.array([1.0, 1.0, 0.0])
    R = rotation(axis, 0.7)
    np.testing.assert_allclose(R @ axis, axis, atol=1e-15)
    assert np.trace(R) == pytest.approx(1 + 2 * np.cos(0.7))
    with pytest.raises(ValueError):
        rotation([0, 0, 0], 1.0)


def test_is_rotation():
    rng = np.random.default_rng(3)
    assert all(is_rotation(random_rotation(rng)) for _ in range(20))
    assert not is_rotation(np.diag([1.0, 1.0, -1.0]))            # reflection
    assert not is_rotation(np.diag([1.0, 1.0, 1.0 + 1e-6]))      # not orthonormal
    assert is_rotation(np.diag([1.0, 1.0, 1.0 + 1e-6]), tol=1e-5)
    assert not is_rotation(np.eye(2)) and not is_rotation(np.full((3, 3), np.nan))
