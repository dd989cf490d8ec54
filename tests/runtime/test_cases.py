"""The built-in canonical cases: each TOML is what its description says (re-derived from the
camera poses), and the classical failures are reported with the honest status."""
from __future__ import annotations

import math

import numpy as np
import pytest

from vsgen.runtime import scenario as sc
from vsgen.runtime.io.simulate_cli import scenario_main
from vsgen.runtime.model.camera import mbar, rotz
from vsgen.runtime.model.kinematics import fkine
from vsgen.runtime.sim.simulation import simulate
from vsgen.runtime.sim.verdicts import camera_poses


def _pose(s, q):
    R, c, _ = camera_poses(s, np.asarray(q, float)[None])
    return R[0], c[0]


def test_list_has_one_line_per_case(capsys):
    assert scenario_main(["--list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [ln.split()[0] for ln in lines] == list(sc.BUILTIN)
    assert all(len(ln.split(None, 1)) == 2 for ln in lines)
    for name in sc.BUILTIN:
        assert sc.load(name).name == name


@pytest.mark.parametrize("deg", [45, 90, 180])
def test_rotation_cases_turn_the_camera_about_its_optical_axis(deg):
    s = sc.load(f"S1_ROT{deg}")
    base = sc.load("S1")
    assert np.array_equal(s.q_d, base.q_d) and np.array_equal(s.x_p, base.x_p)
    dq = np.asarray(s.q0) - np.asarray(s.q_d)
    assert np.allclose(dq[:5], 0.0) and dq[5] == pytest.approx(math.radians(deg))
    R0, _ = _pose(s, s.q0)
    Rd, _ = _pose(s, s.q_d)
    rel = R0 @ Rd.T                                  # a rotation about the camera's z axis
    assert np.allclose(rel, rotz(-math.radians(deg)), atol=1e-12) or \
        np.allclose(rel, rotz(math.radians(deg)), atol=1e-12)


def test_translation_case_starts_at_twice_the_goal_depth():
    s = sc.load("S1_TZ")
    R0, c0 = _pose(s, s.q0)
    Rd, cd = _pose(s, s.q_d)
    assert np.allclose(R0, Rd, atol=1e-12)
    step = Rd @ (c0 - cd)                            # the move in the goal camera's frame
    assert np.allclose(step[:2], 0.0, atol=1e-12) and step[2] == pytest.approx(-0.25)
    z0 = mbar(s.configuration, s.R_c, s.p_c, s.x_p, *fkine(s.q0, s.dh))[2]
    zd = mbar(s.configuration, s.R_c, s.p_c, s.x_p, *fkine(s.q_d, s.dh))[2]
    assert np.mean(z0) / np.mean(zd) == pytest.approx(2.0, rel=0.02)


def test_general_case_rotates_and_translates():
    s = sc.load("S1_GENERAL")
    R0, c0 = _pose(s, s.q0)
    Rd, cd = _pose(s, s.q_d)
    assert np.allclose(R0 @ Rd.T, rotz(math.radians(60)).T, atol=1e-12)
    assert np.allclose(Rd @ (c0 - cd), [0.05, -0.03, -0.2], atol=1e-12)


@pytest.mark.parametrize("name", ["S1", "S2"])
def test_camera_cases_are_the_references_with_a_real_camera(name):
    s, ref = sc.load(f"{name}_CAMERA"), sc.load(name)
    m = s.sensing
    assert (m.rate_hz, m.latency_s, m.noise_px, m.quantization_px) == (30.0, 0.033, 0.5, 1.0)
    assert sc.replace(s, camera__rate_hz=None, camera__latency_s=None, camera__noise_px=None,
                      camera__quantization_px=None, sensing__seed=None, name=name,
                      description=ref.description) == ref


@pytest.mark.integration
def test_calibrated_ibvs_retreats_at_180_degrees():
    r = simulate("S1_ROT180", backend="c", controller="ibvs_true")
    m = r.summary
    assert m["status"] == "retreated" and not m["success"]
    assert m["max_retreat_m"] > 0.3 and m["saturated_fraction"] > 0.9
    assert "retreated" in m["event_counts"]


@pytest.mark.integration
def test_a_stuck_adaptive_run_has_the_same_status_at_10_and_30_s():
    statuses = [simulate(sc.replace(sc.load("S1_ROT90"), integrator__T=T), backend="c").summary
                for T in (10.0, 30.0)]
    assert [m["status"] for m in statuses] == ["stalled", "stalled"]
    assert all(m["rms_final"] > 100 for m in statuses)
    assert statuses[0]["pose_error_deg"] > 30 and statuses[0]["joint_error_rad"] > 1.0
