"""``vsgen scenario new`` and its builder: S1 and S2 rebuilt by it, any arm's scenario valid and
re-projecting with the numpy model, bad options named with exit code 2."""
from __future__ import annotations

import io
import tomllib

import numpy as np
import pytest

from vsgen.runtime import scenario as sc
from vsgen.runtime.io.scenario_cli import new_main
from vsgen.runtime.io.simulate_cli import scenario_main
from vsgen.runtime.model.camera import mbar, project
from vsgen.runtime.model.kinematics import fkine
from vsgen.runtime.scenario.builder import target_layout

PUMA_Q = "0.25,-0.59,0.24,-0.29,-1.20,0.53"
UR5_Q = "0.3,-1.3,1.6,-1.9,-1.4,0.3"
PANDA_Q = "0,-0.3,0,-2.2,0,2.0,0.8"


def _run(argv, tmp_path=None):
    out, err = io.StringIO(), io.StringIO()
    code = scenario_main(["new", *argv], out, err)
    return code, out.getvalue(), err.getvalue()


def _scenario(argv, tmp_path):
    code, text, err = _run(argv)
    assert code == 0, err
    path = tmp_path / "case.toml"
    path.write_text(text)
    return sc.load(path), text


@pytest.mark.parametrize("conf, ref", [("camera_in_hand", "S1"), ("fixed_camera", "S2")])
def test_rebuilds_the_reference_scenarios(conf, ref, tmp_path):
    s, _ = _scenario(["--robot", "puma560", "--configuration", conf, "--q-d", PUMA_Q], tmp_path)
    r = sc.load(ref)
    for k in ("x_p", "R_c", "p_c", "A_bar", "x_p_hat", "R_c_hat", "p_c_hat", "A_bar_hat",
              "q0", "q_d", "p_d"):
        np.testing.assert_allclose(getattr(s, k), getattr(r, k), rtol=0, atol=1e-12, err_msg=k)
    assert s.controller == r.controller and s.integrator == r.integrator


def test_layout_corners_then_an_inner_square():
    L = target_layout(8, 0.2)
    np.testing.assert_array_equal(L[:, :4].T, [[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1],
                                              [-0.1, 0.1]])
    assert np.allclose(np.max(np.abs(L[:, 4:]), axis=0), 0.05)
    assert len({tuple(p) for p in L.T.round(12)}) == 8


def _check_geometry(s, distance, size):
    R_r, x_r = fkine(s.q_d, s.arm)
    m = mbar(s.configuration, s.R_c, s.p_c, s.x_p, R_r, x_r)
    centre = m[:, :4].mean(axis=1)   # the corners' centre is on the optical axis
    np.testing.assert_allclose(centre, [0, 0, distance], atol=1e-12)
    sides = np.linalg.norm(np.diff(m[:, [0, 1, 2, 3, 0]], axis=1), axis=0)
    np.testing.assert_allclose(sides, size, atol=1e-12)
    p = project(s.configuration, s.A_bar, s.R_c, s.p_c, s.x_p, R_r, x_r)[0]
    np.testing.assert_allclose(p, s.p_d, atol=1e-9)


def test_panda_camera_in_hand_with_five_points(tmp_path):
    s, text = _scenario(["--robot", "panda", "--q-d", PANDA_Q, "--points", "5", "--size",
                         "0.12", "--distance", "0.6", "--tilt-deg", "5"], tmp_path)
    assert s.arm.n == 7 and s.arm.modified and s.n_points == 5 and s.q0.size == 7
    assert text.startswith("# Made by: vsgen scenario new") and "[points]" in text
    _check_geometry(s, 0.6, 0.12)


def test_ur5_fixed_camera_looks_at_the_marker(tmp_path):
    s, _ = _scenario(["--robot", "ur5", "--configuration", "fixed_camera", "--q-d", UR5_Q,
                      "--distance", "0.7"], tmp_path)
    _check_geometry(s, 0.7, 0.1)
    np.testing.assert_array_equal(s.x_p[2], 0.05)   # on the flange, 5 cm ahead


def test_camera_and_estimate_options(tmp_path):
    s, _ = _scenario(["--robot", "ur5", "--q-d", UR5_Q, "--camera", "fku=600",
                      "--camera", "p_c=[0, 0, -0.05]", "--estimate", "fku_scale=1.1",
                      "--start-offset", "0.01,0,0,0,0,-0.01"], tmp_path)
    assert s.A_bar[0, 0] == 600 and s.A_bar_hat[0, 0] == pytest.approx(660)
    np.testing.assert_array_equal(s.p_c, [0, 0, -0.05])
    np.testing.assert_allclose(s.q0 - s.q_d, [0.01, 0, 0, 0, 0, -0.01], atol=1e-12)
    _check_geometry(s, 0.5, 0.1)


@pytest.mark.parametrize("argv, option", [
    (["--robot", "ur5", "--q-d", "0.3,-1.3"], "--q-d"),
    (["--robot", "kuka", "--q-d", UR5_Q], "--robot"),
    (["--robot", "panda", "--q-d", "0,-0.3,0,0.5,0,2.0,0.8"], "--q-d"),
    (["--robot", "ur5", "--q-d", UR5_Q, "--points", "3"], "--points"),
    (["--robot", "ur5", "--q-d", UR5_Q, "--size", "0"], "--size"),
    (["--robot", "ur5", "--q-d", UR5_Q, "--size", "-0.1"], "--size"),
    (["--robot", "ur5", "--q-d", UR5_Q, "--distance", "0"], "--distance"),
    (["--robot", "ur5", "--q-d", "a,b"], "--q-d"),
    (["--robot", "ur5", "--q-d", UR5_Q, "--camera", "fkk=1"], "--camera"),
    (["--robot", "ur5", "--q-d", UR5_Q, "--start-offset", "0,0"], "--start-offset"),
    (["--robot", "ur5", "--q-d", UR5_Q, "--start-offset", "0,0,0,0,0,7"], "--start-offset"),
    (["--robot", "ur5", "--configuration", "fixed_camera", "--q-d", UR5_Q, "--camera",
      "p_c=[0,0,0]"], "--camera"),
    (["--robot", "ur5", "--configuration", "sideways", "--q-d", UR5_Q], "--configuration"),
    (["--q-d", UR5_Q], "--robot"),
])
def test_bad_options_one_line_naming_the_option(argv, option):
    code, out, err = _run(argv)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and option in err, err


def test_builtin_printing_still_works():
    out, err = io.StringIO(), io.StringIO()
    assert scenario_main(["S1"], out, err) == 0
    assert tomllib.loads(out.getvalue())["name"] == "S1"
    out = io.StringIO()
    assert new_main(["--help"], out, err) == 0 and "--tilt-deg" in out.getvalue()


@pytest.mark.integration
@pytest.mark.parametrize("argv", [
    ["--robot", "panda", "--q-d", PANDA_Q],
    ["--robot", "ur5", "--configuration", "fixed_camera", "--q-d", UR5_Q],
])
def test_closed_loop_reprojects_the_logged_q(argv, tmp_path):
    """On the C backend the logged pixels are the true projection of the logged q (1e-9); the
    7-joint Panda's code is found in (or derived into) the user cache."""
    from vsgen.runtime.sim.simulation import Simulation
    s, _ = _scenario(argv, tmp_path)
    s = sc.with_overrides(s, {"integrator.T": 0.05})
    result = Simulation(s, "c").run(interruptible=False)
    assert result.backend == "c" and result.trajectory["q"].shape[1] == s.arm.n
    tr = result.trajectory
    for q, p in zip(tr["q"], tr["p"], strict=True):
        expect = project(s.configuration, s.A_bar, s.R_c, s.p_c, s.x_p, *fkine(q, s.arm))[0]
        np.testing.assert_allclose(p, expect, rtol=0, atol=1e-9)


def test_toml_writer_round_trips_every_builtin():
    from vsgen.runtime.scenario.toml_text import to_toml
    for name in sc.BUILTIN:
        d = tomllib.loads(sc.builtin_toml(name))
        text = to_toml(d, {"points": "a comment\non two lines", "start.q0": "q0"}, "head")
        assert tomllib.loads(text) == d and "# a comment\n# on two lines\n[points]" in text
        assert sc.from_input(tomllib.loads(text)) == sc.load(name)


def test_vsgen_simulate_accepts_the_output(tmp_path):
    from vsgen.runtime.io.simulate_cli import simulate_main
    _, text, _ = _run(["--robot", "ur5", "--q-d", UR5_Q, "--points", "4"])
    (tmp_path / "case.toml").write_text(text)
    out, err = io.StringIO(), io.StringIO()
    code = simulate_main([str(tmp_path / "case.toml"), "--backend", "numpy", "--T", "0.005",
                          "--no-figures", "--quiet", "--out", str(tmp_path / "run")], out, err)
    assert code == 0, err.getvalue()
    from vsgen.runtime.io.simulate_cli import load_source
    ran = sc.with_overrides(sc.load(tmp_path / "case.toml"), {"integrator.T": 0.005})
    assert load_source(str(tmp_path / "run" / "scenario.json")) == ran
