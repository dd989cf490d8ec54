"""The numpy kinematics of every built-in arm against Corke's Robotics Toolbox (fkine, jacob0 at
random q, 1e-12), and modified DH, base and tool transforms against finite differences."""
from __future__ import annotations

import copy

import numpy as np
import pytest

from vsgen.runtime.model.kinematics import DH, fkine, jacob0, skew
from vsgen.runtime.model.robots import ARMS

rtb = pytest.importorskip("roboticstoolbox", reason="the robots extra (roboticstoolbox-python)")

RNG = np.random.default_rng(7)


def _toolbox(name: str):
    if name == "puma560":
        r = copy.deepcopy(rtb.models.DH.Puma560())
        r.links[0].d = 0.0  # ours has no pedestal
        return r
    return {"ur5": rtb.models.DH.UR5, "panda": rtb.models.DH.Panda}[name]()


@pytest.mark.parametrize("name", sorted(ARMS))
def test_against_the_robotics_toolbox(name):
    ours, theirs = ARMS[name], _toolbox(name)
    assert ours.n == theirs.n and ours.modified == bool(theirs.mdh)
    lo, hi = ours.qlim
    for _ in range(20):
        q = RNG.uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi))
        R, x = fkine(q, ours)
        T = theirs.fkine(q).A
        assert np.allclose(R, T[:3, :3], atol=1e-12) and np.allclose(x, T[:3, 3], atol=1e-12)
        assert np.allclose(jacob0(q, ours), theirs.jacob0(q), atol=1e-12)


def test_limits_match_the_toolbox_where_it_gives_them():
    for name in ("puma560", "panda"):
        assert np.allclose(ARMS[name].qlim, _toolbox(name).qlim, atol=1e-12)


def _random_transform():
    w = RNG.normal(size=3)
    th = np.linalg.norm(w)
    K = skew(w / th)
    T = np.eye(4)
    T[:3, :3] = np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K
    T[:3, 3] = RNG.normal(size=3)
    return T


@pytest.mark.parametrize("modified", [False, True])
def test_jacobian_is_the_derivative_of_the_pose(modified):
    """Independent of the toolbox: J v = dx/dt and S(J ω) R = dR/dt by central differences, with
    a base and a tool transform, 7 joints, either convention."""
    arm = DH(a=RNG.normal(size=7) * 0.3, d=RNG.normal(size=7) * 0.3,
             alpha=RNG.uniform(-np.pi, np.pi, 7), offset=RNG.normal(size=7),
             modified=modified, base=_random_transform(), tool=_random_transform())
    q, qd, h = RNG.normal(size=7), RNG.normal(size=7), 1e-6
    (Rp, xp), (Rm, xm) = fkine(q + h * qd, arm), fkine(q - h * qd, arm)
    R, _ = fkine(q, arm)
    J = jacob0(q, arm)
    assert np.allclose(J[:3] @ qd, (xp - xm) / (2 * h), atol=1e-8)
    assert np.allclose(skew(J[3:] @ qd) @ R, (Rp - Rm) / (2 * h), atol=1e-8)


def test_a_modified_table_read_as_standard_gives_other_kinematics():
    """The two conventions differ: the Panda table read as standard DH moves the flange."""
    panda = ARMS["panda"]
    wrong = DH(a=panda.a, d=panda.d, alpha=panda.alpha, tool=panda.tool)
    q = np.array([0.1, -0.5, 0.2, -2.0, 0.3, 1.5, 0.4])
    assert np.linalg.norm(fkine(q, panda)[1] - fkine(q, wrong)[1]) > 0.05


def test_bad_tables_are_refused():
    with pytest.raises(ValueError, match="DH.base"):
        DH(a=[0.0], d=[0.0], alpha=[0.0], base=np.ones((4, 4)))
    with pytest.raises(ValueError, match="DH.qlim"):
        DH(a=[0.0], d=[0.0], alpha=[0.0], qlim=[[1.0], [0.0]])


def test_chain_form_equals_the_dh_frames():
    from vsgen.runtime.model.kinematics import fkine_all
    for arm in ARMS.values():
        q = RNG.normal(size=arm.n)
        R, x = fkine(q, arm)
        T = fkine_all(q, arm)[-1] @ arm.tool
        assert np.allclose(R, T[:3, :3], atol=1e-13) and np.allclose(x, T[:3, 3], atol=1e-13)


def test_urdf_chain_agrees_with_the_same_arm_as_dh():
    pytest.importorskip("yourdfpy")
    from pathlib import Path

    from vsgen.runtime.model.urdf import chain_from_urdf
    chain = chain_from_urdf(Path(__file__).parent / "data" / "puma560.urdf", "link0", "link7")
    puma = ARMS["puma560"]
    assert chain.n == 6 and np.allclose(chain.qlim, [[-3.0] * 6, [3.0] * 6])
    for _ in range(10):
        q = RNG.uniform(-3, 3, 6)
        assert np.allclose(fkine(q, chain)[0], fkine(q, puma)[0], atol=1e-12)
        assert np.allclose(fkine(q, chain)[1], fkine(q, puma)[1], atol=1e-12)
        assert np.allclose(jacob0(q, chain), jacob0(q, puma), atol=1e-12)


def test_urdf_joints_with_any_axis_follow_the_derivative():
    from vsgen.runtime.model.urdf import chain_from_joints
    n = 5
    chain = chain_from_joints(["revolute", "fixed", "revolute", "continuous", "revolute",
                               "revolute", "fixed"],
                              [_random_transform() for _ in range(n + 2)],
                              [RNG.normal(size=3) for _ in range(n + 2)],
                              [None] * (n + 2), [f"j{i}" for i in range(n + 2)])
    q, qd, h = RNG.normal(size=n), RNG.normal(size=n), 1e-6
    (Rp, xp), (Rm, xm) = fkine(q + h * qd, chain), fkine(q - h * qd, chain)
    J = jacob0(q, chain)
    assert np.allclose(J[:3] @ qd, (xp - xm) / (2 * h), atol=1e-8)
    assert np.allclose(skew(J[3:] @ qd) @ fkine(q, chain)[0], (Rp - Rm) / (2 * h), atol=1e-8)


def test_urdf_errors_name_the_joint_or_link(tmp_path):
    pytest.importorskip("yourdfpy")
    from pathlib import Path

    from vsgen.runtime.model.urdf import URDFError, chain_from_joints, chain_from_urdf
    fixture = Path(__file__).parent / "data" / "puma560.urdf"
    with pytest.raises(URDFError, match="tip_link 'nope'"):
        chain_from_urdf(fixture, "link0", "nope")
    with pytest.raises(URDFError, match="not below"):
        chain_from_urdf(fixture, "link3", "link1")
    with pytest.raises(URDFError, match="'slide' is prismatic"):
        chain_from_joints(["prismatic"], [np.eye(4)], [[0, 0, 1]], [None], ["slide"])
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot><link></robot>")
    with pytest.raises(URDFError, match="cannot read"):
        chain_from_urdf(bad, "a", "b")


def test_chain_checks_its_shape_and_compares_by_value():
    from vsgen.runtime.model.kinematics import Chain, chain_of, fkine_all
    c = chain_of(ARMS["panda"])
    same = Chain(np.array(c.pre), np.array(c.post), np.array(c.offset), c.qlim)
    assert same == c and hash(same) == hash(c) and not c.plain and c.pre.flags.writeable is False
    pre = np.array(c.pre)
    pre[2, 0, 3] += 1e-3
    assert Chain(pre, c.post, c.offset, c.qlim) != c
    with pytest.raises(ValueError, match="Chain.post"):
        Chain(c.pre, c.post[:6], c.offset)
    bad = np.array(c.pre)
    bad[1] = np.ones((4, 4))
    with pytest.raises(ValueError, match=r"Chain.pre\[1\]"):
        Chain(bad, c.post, c.offset)
    with pytest.raises(ValueError, match="Chain.qlim"):
        Chain(c.pre, c.post, c.offset, qlim=np.zeros((2, 7)))
    q = RNG.normal(size=7)
    T = fkine_all(q, c)
    R, x = fkine(q, ARMS["panda"])
    assert len(T) == 8 and np.allclose(T[-1][:3, :3], R, atol=1e-13) and np.allclose(
        T[-1][:3, 3], x, atol=1e-13)
