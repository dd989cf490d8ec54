"""Forward kinematics and the base-frame geometric Jacobian of the truth side."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vsgen.runtime.model.camera import is_rotation
from vsgen.runtime.model.kinematics import DH, PUMA560, ROBOTS, fkine, jacob0, link_transform

joint_vectors = st.lists(st.floats(-np.pi, np.pi, allow_nan=False), min_size=6, max_size=6)


def test_puma_at_zero_is_hand_checkable():
    # q = 0: all link x axes along base x, the arm stretched along x: x = a2 + a3,
    # the shoulder offset d3 along z1 = -y0, the forearm d4 along z0; R_r = I.
    R, x = fkine(np.zeros(6), PUMA560)
    np.testing.assert_allclose(x, [0.4318 + 0.0203, -0.15005, 0.4318], atol=1e-15)
    np.testing.assert_allclose(R, np.eye(3), atol=1e-15)


def test_waist_rotation_turns_the_arm_about_base_z():
    R, x = fkine([np.pi / 2, 0, 0, 0, 0, 0], PUMA560)
    np.testing.assert_allclose(x, [0.15005, 0.4521, 0.4318], atol=1e-15)
    np.testing.assert_allclose(R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)


def test_link_transform_is_standard_dh():
    th, d, a, al = 0.3, 0.2, 0.5, -0.7
    Rz = np.array([[np.cos(th), -np.sin(th), 0, 0], [np.sin(th), np.cos(th), 0, 0],
                   [0, 0, 1, 0], [0, 0, 0, 1]])
    Tz = np.eye(4)
    Tz[2, 3] = d
    Tx = np.eye(4)
    Tx[0, 3] = a
    Rx = np.array([[1, 0, 0, 0], [0, np.cos(al), -np.sin(al), 0],
                   [0, np.sin(al), np.cos(al), 0], [0, 0, 0, 1]])
    np.testing.assert_allclose(link_transform(th, d, a, al), Rz @ Tz @ Tx @ Rx, atol=1e-15)


@settings(max_examples=40, deadline=None)
@given(joint_vectors)
def test_jacob0_matches_central_differences(q):
    q = np.array(q)
    R, _ = fkine(q)
    assert is_rotation(R, 1e-12)
    J = jacob0(q)
    h = 1e-6
    Jfd = np.zeros((6, 6))
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = h
        Rp, xp = fkine(q + dq)
        Rm, xm = fkine(q - dq)
        Jfd[:3, j] = (xp - xm) / (2 * h)
        W = (Rp - Rm) / (2 * h) @ R.T  # = S(omega)
        Jfd[3:, j] = [W[2, 1], W[0, 2], W[1, 0]]
        np.testing.assert_allclose(W, -W.T, atol=1e-8)
    np.testing.assert_allclose(J, Jfd, atol=1e-7)


def test_dh_table_checks_lengths_and_is_frozen():
    with pytest.raises(ValueError, match="offset"):
        DH(a=[0, 1], d=[0, 0], alpha=[0, 0], offset=[0])
    dh = DH(a=[0, 1], d=[0, 0], alpha=[0, 0])
    np.testing.assert_array_equal(dh.offset, [0, 0])
    with pytest.raises(AttributeError):
        dh.a = np.zeros(2)  # type: ignore[misc]
    with pytest.raises(ValueError):
        dh.a[0] = 3.0
    assert ROBOTS["puma560"] == PUMA560 and PUMA560.n == 6


def test_joint_offset_shifts_the_joint_angle():
    dh = DH(a=PUMA560.a, d=PUMA560.d, alpha=PUMA560.alpha, offset=[0.1, 0, 0, 0, 0, 0])
    q = np.array([0.2, -0.3, 0.4, 0.1, 0.5, -0.6])
    R1, x1 = fkine(q, dh)
    R2, x2 = fkine(q + [0.1, 0, 0, 0, 0, 0], PUMA560)
    np.testing.assert_allclose(R1, R2, atol=1e-15)
    np.testing.assert_allclose(x1, x2, atol=1e-15)
    with pytest.raises(ValueError, match="joints"):
        fkine(np.zeros(5), PUMA560)
