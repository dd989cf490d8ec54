"""The [robot] table of a scenario: every source (built-in, rtb:, dh, mdh, chain, urdf), base
and tool frames, limits, n joints, bad input named, and the resolved form rebuilding an equal
scenario for each source."""
from __future__ import annotations

import json
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

from vsgen.runtime import scenario as sc
from vsgen.runtime.model.kinematics import DH, Chain, chain_of, fkine, jacob0
from vsgen.runtime.model.robots import ARMS
from vsgen.runtime.scenario import ScenarioError
from vsgen.runtime.scenario.arm import read_arm, rpy_to_matrix
from vsgen.runtime.scenario.builder import new_input

DATA = Path(__file__).parent / "data"
PANDA_Q = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]
UR5_Q = [0.3, -1.3, 1.6, -1.9, -1.4, 0.3]


def _s1(robot: dict) -> dict:
    d = tomllib.loads(sc.builtin_toml("S1"))
    d["robot"] = robot
    return d


def _round_trip(s: sc.Scenario, tmp_path: Path) -> None:
    path = tmp_path / "scenario.json"
    path.write_text(json.dumps(s.to_dict()))
    back = sc.load(path)
    assert back == s and back.arm == s.arm and type(back.arm) is type(s.arm)


def test_rpy_is_zyx():
    r, p, y = 0.3, -0.4, 1.1
    c, s_ = np.cos, np.sin
    Rx = np.array([[1, 0, 0], [0, c(r), -s_(r)], [0, s_(r), c(r)]])
    Ry = np.array([[c(p), 0, s_(p)], [0, 1, 0], [-s_(p), 0, c(p)]])
    Rz = np.array([[c(y), -s_(y), 0], [s_(y), c(y), 0], [0, 0, 1]])
    np.testing.assert_allclose(rpy_to_matrix([r, p, y]), Rz @ Ry @ Rx, atol=1e-15)


@pytest.mark.parametrize("name", sorted(ARMS))
def test_builtin_names_give_the_models_with_limits(name):
    arm, label = read_arm({"robot": {"name": name.upper()}})
    assert arm == ARMS[name] and label == name and arm.qlim is not None


def test_mdh_table_is_modified_and_differs_from_the_same_numbers_as_dh():
    p = ARMS["panda"]
    t = {k: getattr(p, k).tolist() for k in ("a", "d", "alpha")}
    mdh, _ = read_arm({"robot": {"mdh": t, "tool": p.tool.tolist()}})
    dh, _ = read_arm({"robot": {"dh": t, "tool": p.tool.tolist()}})
    assert mdh.modified and not dh.modified and mdh == DH(**t, modified=True, tool=p.tool)
    q = np.array(PANDA_Q)
    assert np.allclose(fkine(q, mdh)[1], fkine(q, p)[1], atol=1e-15)
    assert not np.allclose(fkine(q, dh)[1], fkine(q, p)[1], atol=1e-3)


def test_base_and_tool_as_matrix_or_xyz_rpy():
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rpy_to_matrix([0.1, 0.2, 0.3]), [0.5, -0.2, 0.1]
    a, _ = read_arm({"robot": {"name": "ur5", "base": T.tolist(),
                               "tool": {"xyz": [0, 0, 0.1], "rpy": [0.1, 0.2, 0.3]}}})
    b, _ = read_arm({"robot": {"name": "ur5", "base": {"xyz": [0.5, -0.2, 0.1],
                                                       "rpy": [0.1, 0.2, 0.3]}}})
    np.testing.assert_allclose(a.base, T, atol=1e-15)
    np.testing.assert_allclose(a.base, b.base, atol=1e-15)
    q = np.array(UR5_Q)
    R0, x0 = fkine(q, ARMS["ur5"])
    R, x = fkine(q, a)
    np.testing.assert_allclose(x, T[:3, :3] @ (x0 + R0 @ [0, 0, 0.1]) + T[:3, 3], atol=1e-14)
    np.testing.assert_allclose(R, T[:3, :3] @ R0 @ rpy_to_matrix([0.1, 0.2, 0.3]), atol=1e-14)


@pytest.mark.parametrize("robot, field", [
    ({"name": "kuka"}, "robot.name"),
    ({"name": "ur5", "dh": {"a": [0], "d": [0], "alpha": [0]}, "mdh": {}}, "robot.mdh"),
    ({"dh": {"a": [0] * 6, "d": [0] * 5, "alpha": [0] * 6}}, "robot.dh.d"),
    ({"mdh": {"a": [0] * 6, "d": [0] * 6}}, "robot.mdh.alpha"),
    ({"mdh": {"a": [0] * 6, "d": [0] * 6, "alpha": [0] * 6, "ofset": [0] * 6}}, "robot.mdh.ofset"),
    ({"name": "ur5", "base": np.ones((4, 4)).tolist()}, "robot.base"),
    ({"name": "ur5", "base": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]}, "robot.base"),
    ({"name": "ur5", "tool": {"xyz": [0, 0], "rpy": [0, 0, 0]}}, "robot.tool.xyz"),
    ({"name": "ur5", "tool": {"xyz": [0, 0, 0], "rpi": [0, 0, 0]}}, "robot.tool.rpi"),
    ({"name": "ur5", "qlim": [[0] * 6]}, "robot.qlim"),
    ({"name": "ur5", "q_min": [0] * 6}, "robot.q_max"),
    ({"name": "ur5", "q_min": [0] * 6, "q_max": [1] * 5}, "robot.q_max"),
    ({"name": "ur5", "q_min": [0] * 6, "q_max": [1, 1, 1, 0, 1, 1]}, "robot.q_max"),
    ({"name": "ur5", "qlim": [[0] * 6, [1] * 6], "q_min": [0] * 6}, "robot.qlim"),
    ({"name": "ur5", "base_link": "a"}, "robot.base_link"),
    ({"urdf": 3, "base_link": "a", "tip_link": "b"}, "robot.urdf"),
    ({"urdf": "nowhere.urdf", "base_link": "a", "tip_link": "b"}, "robot.urdf"),
    ({"chain": {"pre": [np.eye(4).tolist()], "post": [np.eye(4).tolist()] * 2,
                "offset": [0.0]}}, "robot.chain.post"),
    ({"name": "ur5", "dhh": {}}, "robot.dhh"),
])
def test_bad_robot_tables_name_the_field(robot, field):
    with pytest.raises(ScenarioError) as e:
        read_arm({"robot": robot})
    assert e.value.field == field, str(e.value)


def test_unknown_robot_key_suggests_the_near_one():
    with pytest.raises(ScenarioError, match="did you mean 'tool'"):
        read_arm({"robot": {"name": "ur5", "tol": np.eye(4).tolist()}})


def test_joint_lists_follow_the_arm():
    d = new_input("panda", PANDA_Q)
    s = sc.from_input(d)
    assert s.n_joints == 7 and s.q0.size == 7
    d["start"]["q0"] = d["start"]["q0"][:6]
    with pytest.raises(ScenarioError, match="7 numbers") as e:
        sc.from_input(d)
    assert e.value.field == "start.q0"


def test_limits_default_to_the_model_and_can_be_given():
    s = sc.from_input(new_input("ur5", UR5_Q))
    np.testing.assert_array_equal(s.arm.qlim, ARMS["ur5"].qlim)
    s2 = sc.with_overrides(s, {"robot.q_min": [-3.0] * 6, "robot.q_max": [3.0] * 6})
    np.testing.assert_array_equal(s2.arm.qlim, [[-3.0] * 6, [3.0] * 6])
    s3 = sc.with_overrides(s2, {"robot.qlim": [[-2.0] * 6, [2.0] * 6]})  # drops q_min/q_max
    np.testing.assert_array_equal(s3.arm.qlim, [[-2.0] * 6, [2.0] * 6])


def test_override_of_one_entry_of_a_builtin_keeps_its_tool_and_limits():
    s = sc.from_input(new_input("panda", PANDA_Q))
    r = sc.with_overrides(s, {"robot.mdh.d.0": 0.34})
    assert r.arm.modified and r.arm.d[0] == 0.34 and r.robot_name == "panda"
    np.testing.assert_array_equal(r.arm.tool, ARMS["panda"].tool)
    np.testing.assert_array_equal(r.arm.qlim, ARMS["panda"].qlim)
    with pytest.raises(ScenarioError, match="no dh table"):
        sc.with_overrides(s, {"robot.dh.d.0": 0.34})


def test_resolved_form_round_trips_a_builtin_with_a_base(tmp_path):
    robot = {"name": "ur5", "base": {"xyz": [0.1, 0, 0.2], "rpy": [0, 0, 0.5]}}
    s = sc.from_input(new_input(robot, UR5_Q))
    assert not np.array_equal(s.arm.base, np.eye(4))
    _round_trip(s, tmp_path)


@pytest.mark.parametrize("robot", [
    {"name": "puma560"},
    {"dh": {k: getattr(ARMS["puma560"], k).tolist() for k in ("a", "d", "alpha")},
     "tool": {"xyz": [0, 0, 0.01]}},
])
def test_resolved_form_round_trips_dh(robot, tmp_path):
    s = sc.from_input(_s1(robot))
    rec = s.to_dict()["robot"]
    assert set(rec) >= {"dh", "base", "tool"} and np.array(rec["base"]).shape == (4, 4)
    _round_trip(s, tmp_path)


def test_resolved_form_round_trips_mdh(tmp_path):
    s = sc.from_input(new_input("panda", PANDA_Q))
    rec = s.to_dict()["robot"]
    assert "mdh" in rec and rec["tool"] == ARMS["panda"].tool.tolist()
    assert rec["qlim"][0] == ARMS["panda"].qlim[0].tolist()
    _round_trip(s, tmp_path)


def test_chain_table_is_the_arm_it_records():
    arm = chain_of(ARMS["panda"])
    back, _ = read_arm({"robot": {"chain": {"pre": arm.pre.tolist(), "post": arm.post.tolist(),
                                            "offset": arm.offset.tolist()}}})
    assert isinstance(back, Chain) and back == Chain(arm.pre, arm.post, arm.offset)
    q = np.array(PANDA_Q)
    np.testing.assert_allclose(jacob0(q, back), jacob0(q, ARMS["panda"]), atol=1e-14)


def test_urdf_scenario_is_relative_to_its_file_and_round_trips(tmp_path):
    pytest.importorskip("yourdfpy")
    shutil.copy(DATA / "puma560.urdf", tmp_path / "arm.urdf")
    d = _s1({"urdf": "arm.urdf", "base_link": "link0", "tip_link": "link7"})
    from vsgen.runtime.scenario.toml_text import to_toml
    (tmp_path / "case.toml").write_text(to_toml(d))
    s = sc.load(tmp_path / "case.toml")
    ref = sc.load("S1")
    assert isinstance(s.arm, Chain) and s.robot_name == "arm" and s.arm.n == 6
    for q in (s.q0, s.q_d):
        np.testing.assert_allclose(jacob0(q, s.arm), jacob0(q, ref.arm), atol=1e-12)
    np.testing.assert_allclose(s.p_d, ref.p_d, atol=1e-9)
    assert "chain" in s.to_dict()["robot"]
    _round_trip(s, tmp_path)
    assert sc.with_overrides(s, {"controller.k": 2e-4}).arm == s.arm  # the path stays valid
