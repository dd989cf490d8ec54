"""Corke's toolboxes in scenarios (the robots extra): rtb: model names, DHRobot and
CentralCamera through the Python API, refusals with a message."""
from __future__ import annotations

import json

import numpy as np
import pytest

import vsgen
from vsgen.runtime import scenario as sc
from vsgen.runtime.model.camera import project
from vsgen.runtime.model.kinematics import fkine, jacob0
from vsgen.runtime.scenario import ScenarioError
from vsgen.runtime.scenario.arm import read_arm

rtb = pytest.importorskip("roboticstoolbox", reason="the robots extra (roboticstoolbox-python)")
mvtb = pytest.importorskip("machinevisiontoolbox", reason="the robots extra")
from spatialmath import SE3  # noqa: E402 (installed with the toolboxes)

PANDA_Q = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]
RNG = np.random.default_rng(3)


def _camera(pose=None):
    return mvtb.CentralCamera(f=0.008, rho=10e-6, pp=(320, 240), imagesize=(640, 480),
                              pose=SE3() if pose is None else pose)


@pytest.mark.parametrize("model", ["UR5", "Panda", "Puma560", "KR5"])
def test_rtb_names_give_the_toolbox_kinematics(model):
    arm, label = read_arm({"robot": {"name": f"rtb:{model}"}})
    theirs = getattr(rtb.models.DH, model)()
    assert label == f"rtb:{model}" and arm.modified == bool(theirs.mdh)
    for _ in range(5):
        q = RNG.uniform(-np.pi, np.pi, theirs.n)
        np.testing.assert_allclose(np.vstack([np.column_stack(fkine(q, arm)), [0, 0, 0, 1]]),
                                   theirs.fkine(q).A, atol=1e-12)
        np.testing.assert_allclose(jacob0(q, arm), theirs.jacob0(q), atol=1e-12)


def test_rtb_name_round_trips_without_the_toolbox_on_reload(tmp_path):
    from vsgen.runtime.scenario.builder import new_input
    s = sc.from_input(new_input("rtb:UR5", [0.3, -1.3, 1.6, -1.9, -1.4, 0.3]))
    d = s.to_dict()
    assert d["robot"]["name"] == "rtb:UR5" and "dh" in d["robot"]   # rebuilt from the table
    (tmp_path / "scenario.json").write_text(json.dumps(d))
    assert sc.load(tmp_path / "scenario.json") == s


def test_prismatic_and_unknown_models_are_refused():
    for name, match in (("rtb:Stanford", "prismatic"), ("rtb:NoSuchArm", "has no model")):
        with pytest.raises(ScenarioError, match=match) as e:
            read_arm({"robot": {"name": name}})
        assert e.value.field == "robot.name"
    with pytest.raises(ScenarioError, match="prismatic") as e:
        vsgen.new_scenario(rtb.models.DH.Stanford(), [0.0] * 6)
    assert e.value.field == "robot"
    with pytest.raises(ScenarioError, match="DHRobot") as e:
        vsgen.new_scenario(rtb.models.ETS.Panda(), PANDA_Q)
    with pytest.raises(ScenarioError, match="CentralCamera") as e:
        vsgen.new_scenario("ur5", [0.3, -1.3, 1.6, -1.9, -1.4, 0.3], camera=object())
    assert e.value.field == "camera"


def test_dhrobot_with_base_tool_and_camera_pixels_match_the_toolbox(tmp_path):
    robot = rtb.models.DH.Panda()
    robot.base = SE3.Trans(0.1, -0.2, 0.3) * SE3.Rz(0.4)
    cam = _camera(SE3.Trans(0.02, -0.01, 0.06) * SE3.Rz(np.pi / 2))
    s = vsgen.new_scenario(robot, PANDA_Q, camera=cam, points=6)
    assert s.arm.n == 7 and s.arm.modified and np.allclose(s.arm.base, robot.base.A)
    np.testing.assert_allclose(s.arm.qlim, robot.qlim, atol=0)
    for q in (s.q0, s.q_d):
        seen = _camera(robot.fkine(q) * cam.pose).project_point(s.x_p)  # (2, N)
        ours = project(s.configuration, s.A_bar, s.R_c, s.p_c, s.x_p, *fkine(q, s.arm))[0]
        np.testing.assert_allclose(ours, seen.T.reshape(-1), atol=1e-9)
    path = tmp_path / "scenario.json"
    path.write_text(json.dumps(s.to_dict()))
    assert sc.load(path) == s


def test_scenario_from_swaps_the_camera_in_the_papers_convention():
    ref = sc.load("S1")
    # S1's camera: R_c = Rz(90°)ᵀ-free form: camera frame on the flange at -R_cᵀ p_c
    pose = SE3.Rt(ref.R_c.T, -ref.R_c.T @ ref.R_c @ ref.p_c)
    s = vsgen.scenario_from("S1", camera=_camera(SE3(np.round(pose.A, 15))))
    np.testing.assert_allclose(s.R_c, ref.R_c, atol=1e-15)
    np.testing.assert_allclose(s.p_c, ref.p_c, atol=1e-15)
    np.testing.assert_allclose(s.A_bar, ref.A_bar, atol=1e-9)
    # the stated calibration errors stay relative to the new camera
    np.testing.assert_allclose(s.p_c_hat - s.p_c, ref.p_c_hat - ref.p_c, atol=1e-15)
    fixed = vsgen.scenario_from("S2", camera=_camera(SE3.Rt(sc.load("S2").R_c.T,
                                                            sc.load("S2").p_c)))
    np.testing.assert_allclose(fixed.p_c, sc.load("S2").p_c, atol=1e-15)


def test_scenario_from_takes_a_dhrobot():
    robot = rtb.models.DH.Puma560()
    robot.links[0].d = 0.0   # the built-in puma560 has no pedestal
    s = vsgen.scenario_from("S1", robot=robot)
    assert s.robot_name == robot.name and s.arm.a.tolist() == sc.load("S1").arm.a.tolist()
    np.testing.assert_allclose(s.p_d, sc.load("S1").p_d, atol=1e-9)
