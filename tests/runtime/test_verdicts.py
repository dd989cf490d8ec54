"""Verdicts beyond pixels: camera pose, retreat, progress-based stall, wrist flip."""
from __future__ import annotations

import numpy as np
import pytest

from vsgen.runtime import scenario as sc
from vsgen.runtime.model.camera import mbar
from vsgen.runtime.model.kinematics import fkine
from vsgen.runtime.sim.verdicts import (
    VerdictThresholds,
    camera_poses,
    progress_stalled,
    retreat_index,
    verdict_fields,
    wrap_angle,
)

TH = VerdictThresholds()


@pytest.mark.parametrize("name", ["S1", "S2"])
def test_camera_pose_is_where_the_projection_says(name):
    """The centre has m̄ = 0 and R_cam maps base directions to camera directions: m̄ of a point
    equals R_cam (x − c), both configurations."""
    s = sc.load(name)
    R_cam, c, target = camera_poses(s, np.asarray(s.q0)[None])
    R_r, x_r = fkine(s.q0, s.dh)
    m = mbar(s.configuration, s.R_c, s.p_c, s.x_p, R_r, x_r)
    world = s.x_p if s.configuration == "camera_in_hand" else x_r[:, None] + R_r @ s.x_p
    assert np.allclose(m, R_cam[0] @ (world - c[0][:, None]), atol=1e-12)
    assert np.allclose(target[0], world.mean(axis=1))


def test_wrap_angle():
    assert np.allclose(wrap_angle(np.array([0.0, 2 * np.pi, -3 * np.pi / 2, np.pi])),
                       [0.0, 0.0, np.pi / 2, np.pi])


def test_progress_rule_does_not_depend_on_the_horizon():
    """A run stuck at 124 px is stalled whether it is judged at 10 s or 60 s; a slow run that
    still makes progress (5 %/s) is not; nor is one that reached the goal."""
    for T in (10.0, 60.0):
        t = np.linspace(0.0, T, int(T * 100) + 1)
        stuck = 124.0 + 40.0 * np.exp(-t / 0.3)
        assert progress_stalled(t, stuck, TH)[0]
        assert not progress_stalled(t, 100.0 * np.exp(-0.05 * t), TH)[0]
        assert not progress_stalled(t, np.full_like(t, 0.2), TH)[0]
    t = np.linspace(0.0, 1.0, 101)  # shorter than the window: no verdict
    assert progress_stalled(t, np.full_like(t, 50.0), TH) == (False, None)


def test_retreat_needs_distance_and_a_stuck_error():
    d = np.r_[np.full(10, 0.5), np.linspace(0.5, 0.9, 20)]
    stuck = np.full(d.size, 200.0)
    assert retreat_index(d, stuck, TH) is not None
    falling = np.linspace(200.0, 1.0, d.size)  # the error falls: backing off on the way is fine
    assert retreat_index(d, falling, TH) is None
    assert retreat_index(np.full(d.size, 0.5), stuck, TH) is None


def test_summary_fields_on_a_constructed_trajectory():
    """At q = q_d the pose and joint errors are zero; the arm at q_d with joint 6 turned by π
    and the pixels declared converged raises a wrist-flip event."""
    s = sc.load("S1")
    n = 300
    t = np.arange(n) * 0.01
    q = np.tile(s.q_d, (n, 1))
    traj = {"t": t, "q": q, "rms": np.full(n, 0.1), "scale": np.ones(n)}
    f, ev = verdict_fields(s, traj)
    assert f["pose_error_m"] == pytest.approx(0.0, abs=1e-12)
    assert f["pose_error_deg"] == pytest.approx(0.0, abs=1e-5)
    assert f["joint_error_rad"] == 0.0 and f["saturated_fraction"] == 0.0 and ev == []
    q2 = q.copy()
    q2[:, 5] += np.pi
    f2, ev2 = verdict_fields(s, {**traj, "q": q2, "scale": np.r_[np.full(30, 0.5), np.ones(n - 30)]})
    assert f2["joint_error_rad"] == pytest.approx(np.pi)
    assert f2["saturated_fraction"] == pytest.approx(0.1)
    assert [e["kind"] for e in ev2] == ["wrist_flip"]


def test_fixed_camera_pose_error_is_the_targets():
    """The fixed camera never moves: its pose error is the target's (zero at q_d; a turn of
    joint 5 moves and turns the marker), not the camera's constant zero."""
    s = sc.load("S2")
    n = 300
    q = np.tile(s.q_d, (n, 1))
    traj = {"t": np.arange(n) * 0.01, "q": q, "rms": np.full(n, 5.0), "scale": np.ones(n)}
    f, _ = verdict_fields(s, traj)
    assert f["pose_error_m"] == pytest.approx(0.0, abs=1e-12)
    q2 = q.copy()
    q2[:, 4] += 0.3
    f2, _ = verdict_fields(s, {**traj, "q": q2})
    assert f2["pose_error_deg"] == pytest.approx(np.degrees(0.3), rel=1e-9)
    assert f2["pose_error_m"] > 1e-3
