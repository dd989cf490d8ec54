"""The sensing and actuation model: its scenario keys, the camera-rate loop on the numpy route
(frames, latency, noise, limits, the exact Γ update) and the monitors it feeds."""
from __future__ import annotations

import numpy as np
import pytest

from vsgen.runtime import scenario as sc
from vsgen.runtime.backends.closed_loop import PythonClosedLoop
from vsgen.runtime.backends.sampled import PythonSampledLoop, exact_gamma_update
from vsgen.runtime.backends.sampling import distort, make_plan, visible
from vsgen.runtime.scenario import ScenarioError
from vsgen.runtime.sim.monitors import HealthMonitor, final_status
from vsgen.runtime.sim.simulation import Simulation, simulate

CAMERA = {"camera.rate_hz": 30, "camera.latency_s": 0.033, "camera.noise_px": 0.5}


def s1(**over):
    return sc.with_overrides(sc.load("S1"), {"integrator.T": 1.0, **over})


@pytest.mark.parametrize("field, value", [
    ("camera.rate_hz", 0), ("camera.rate_hz", 2000.0), ("camera.rate_hz", "fast"),
    ("camera.latency_s", -0.01), ("camera.latency_s", 1.0), ("camera.noise_px", -1),
    ("camera.quantization_px", float("nan")), ("camera.distortion", [0.1]),
    ("camera.distortion", ["a", 0]), ("robot.q_min", [0.0] * 5), ("robot.q_max", [1, 2, 3, 4, 5, "x"]),
    ("robot.qd_max", 0), ("robot.qd_max", [1.0, 1, 1, 1, 1, -1]), ("robot.joint_noise_rad", -0.1),
    ("sensing.seed", -1), ("sensing.seed", 1.5), ("monitors.on_fov_exit", "ignore"),
])
def test_bad_values_name_the_field(field, value):
    with pytest.raises(ScenarioError) as e:
        s1(**{field: value})
    assert e.value.field == field


def test_limits_are_checked_against_each_other_and_the_start():
    with pytest.raises(ScenarioError) as e:
        s1(**{"robot.q_min": [-1.0] * 6, "robot.q_max": [1, 1, 1, 1, 1, -2]})
    assert e.value.field == "robot.q_max" and "joint 6" in e.value.detail
    with pytest.raises(ScenarioError) as e:
        s1(**{"robot.q_min": [-3.0] * 6, "robot.q_max": [3, 3, 3, 3, 3, 0.6]})   # q0[5] = 0.78
    assert e.value.field == "start.q0"
    with pytest.raises(ScenarioError) as e:   # limits come in pairs
        s1(**{"robot.q_max": [3.0] * 6})
    assert e.value.field == "robot.q_min"
    with pytest.raises(ScenarioError) as e:
        s1(**{"sensing.sede": 1})
    assert "did you mean 'seed'" in e.value.detail


def test_absent_keys_keep_the_ideal_loop_and_round_trip():
    s = sc.load("S1")
    assert not s.sensing.active and "sensing" not in s.to_dict()
    sim = Simulation(s, backend="numpy")
    assert isinstance(sim.controller.loop(), PythonClosedLoop)
    m = s1(**CAMERA, **{"robot.qd_max": 0.5})
    assert m.sensing.active and m.sensing.qd_max == (0.5,) * 6
    assert sc.from_dict(m.to_dict()) == m
    assert isinstance(Simulation(m, backend="numpy").controller.loop(), PythonSampledLoop)


def test_frames_and_noise_are_planned_once_from_the_seed():
    s = s1(**CAMERA)
    a, b = make_plan(s, 1000, 1e-3), make_plan(s, 1000, 1e-3)
    assert np.array_equal(a.pixel_noise, b.pixel_noise)
    assert a.frame_steps[:4].tolist() == [0, 33, 67, 100] and a.latency_steps == 33
    assert np.allclose(a.hold_s[:3], [0.033, 0.034, 0.033])
    c = make_plan(s1(**CAMERA, **{"sensing.seed": 2}), 1000, 1e-3)
    assert not np.array_equal(a.pixel_noise, c.pixel_noise)
    assert abs(np.std(a.pixel_noise) - 0.5) < 0.05


def test_distortion_is_radial_about_the_principal_point():
    A = np.array(sc.load("S1").A_bar)
    centre = A[:, 2]
    p = np.r_[centre, centre + [100.0, 0.0]]
    d = distort(p, A, 0.1, 0.0)
    assert np.allclose(d[:2], centre)                       # the centre does not move
    r2 = (100.0 / A[0, 0]) ** 2
    assert d[2] - centre[0] == pytest.approx(100.0 * (1 + 0.1 * r2))
    assert np.array_equal(distort(p, A, 0.0, 0.0), p)


def test_exact_gamma_update_is_the_inverse_update():
    """Γ⁺ = (Γ⁻¹ + 2h W̄ᵀW̄)⁻¹, symmetric and positive definite even for a long frame."""
    rng = np.random.default_rng(0)
    B = rng.standard_normal((12, 12))
    G = B @ B.T + 12 * np.eye(12)
    W = rng.standard_normal((4, 12))
    for h in (1e-3, 0.5, 50.0):
        Gp = exact_gamma_update(G, W, h)
        assert np.array_equal(Gp, Gp.T)
        ref = np.linalg.inv(np.linalg.inv(G) + 2 * h * W.T @ W)
        assert np.max(np.abs(Gp - ref)) < 1e-10 * np.max(np.abs(G))
        assert np.min(np.linalg.eigvalsh(Gp)) > 0


def test_camera_rate_run_measures_at_frames_with_the_latency():
    """p_meas changes only at frame steps; what a frame holds is the true p of L steps earlier
    plus noise of the requested σ; u is held between frames."""
    s = s1(**CAMERA, **{"integrator.T": 2.0})
    r = simulate(s, backend="numpy")
    T = r.trajectory
    plan = make_plan(s, 2000, 1e-3)
    changed = np.flatnonzero(np.any(np.diff(T["p_meas"], axis=0) != 0, axis=1)) + 1
    assert set(changed) <= set(plan.frame_steps.tolist())
    assert np.all(np.any(np.diff(T["u"], axis=0) != 0, axis=1)[np.r_[changed] - 1])
    still = np.setdiff1d(np.arange(1, len(T["u"])), plan.frame_steps)
    assert np.array_equal(T["u"][still], T["u"][still - 1])
    frames = plan.frame_steps[plan.frame_steps < len(T["t"])]
    src = np.maximum(frames - 33, 0)
    resid = T["p_meas"][frames] - T["p"][src]
    assert np.allclose(resid, plan.pixel_noise[:len(frames)], atol=1e-9)
    assert abs(np.std(resid) - 0.5) < 0.06
    assert r.summary["sensing"]["camera"]["rate_hz"] == 30


def test_joint_limits_hold_and_are_counted():
    s = s1(**{"robot.q_min": [-3, -3, -3, -3, -3, 0.77], "robot.q_max": [3.0] * 6,
              "integrator.T": 0.2})
    r = simulate(s, backend="numpy")
    q = r.trajectory["q"]
    assert q[:, 5].min() >= 0.77 - 1e-12 and q[:, 5].min() == pytest.approx(0.77)
    assert r.summary["joint_limit_hits"] >= 1
    assert "joint_limit" in r.summary["event_counts"]
    free = simulate(s1(**{"camera.quantization_px": 1e-9, "integrator.T": 0.2}), backend="numpy")
    assert free.summary["joint_limit_hits"] == 0 and free.trajectory["q"][:, 5].min() < 0.77


def test_rate_limit_scales_the_command_uniformly():
    r = simulate(s1(**{"robot.qd_max": [0.05] * 6, "integrator.T": 0.2}), backend="numpy")
    u = r.trajectory["u"]
    assert np.max(np.abs(u)) <= 0.05 * (1 + 1e-12)
    assert r.summary["saturated_fraction"] > 0


def test_same_seed_same_run_other_seed_other_run():
    short = {**CAMERA, "integrator.T": 0.3}
    a = simulate(s1(**short), backend="numpy").trajectory["p_meas"]
    b = simulate(s1(**short), backend="numpy").trajectory["p_meas"]
    c = simulate(s1(**short, **{"sensing.seed": 9}), backend="numpy").trajectory["p_meas"]
    assert np.array_equal(a, b) and not np.array_equal(a, c)


@pytest.mark.integration
def test_every_step_frames_reproduce_the_ideal_run():
    """A frame at every step with no noise is the ideal law held over dt: close to the RK4 run
    (the zero-order hold differs from RK4 by O(dt))."""
    ideal = simulate(s1(), backend="numpy").trajectory
    held = simulate(s1(**{"camera.quantization_px": 1e-12}), backend="numpy").trajectory
    assert np.max(np.abs(ideal["rms"] - held["rms"])) < 0.05
    assert np.max(np.abs(ideal["q"] - held["q"])) < 1e-3


def test_visibility_and_features_lost():
    s = s1(**{"monitors.on_fov_exit": "continue"})
    plan = make_plan(s, 10, 1e-3)
    p = np.array([10.0, 10.0, -1.0, 5.0, 700.0, 5.0, 320.0, 480.0])
    assert visible(p, plan).tolist() == [True, False, False, True]
    assert visible(p, make_plan(s1(), 10, 1e-3)).all()    # "stop": the monitor stops the run
    mon = HealthMonitor(width=640, height=480, n_points=4, dt=1e-3, fov_continue=True)
    assert mon.sensing(0.1, 3, 0, np.zeros(6)) is None
    assert mon.sensing(0.2, 2, 0, np.zeros(6)) == "features_lost" and mon.stop == "features_lost"
    pix = np.array([100.0, 100, 200, 200, 300, 300, 700, 100])
    assert mon.sample(0.3, pix, np.ones(4), 1.0, np.ones(6), 1.0) is None    # continues
    assert [e["kind"] for e in mon.events].count("fov_exit") == 1
    stop = HealthMonitor(width=640, height=480, n_points=4, dt=1e-3)
    assert stop.sample(0.3, pix, np.ones(4), 1.0, np.ones(6), 1.0) == "fov_exit"


def test_status_order():
    assert final_status(0.4, None, True, retreated=True) == "converged"
    assert final_status(50.0, None, True, retreated=True) == "retreated"
    assert final_status(50.0, None, True) == "stalled"
    assert final_status(50.0, None, False) == "not_converged"
    assert final_status(50.0, "features_lost", False, retreated=True) == "features_lost"


def _push_out(monkeypatch, points, from_frame=0):
    """Frames from ``from_frame`` on see ``points`` (0-based) 10^4 px off the image."""
    import dataclasses

    from vsgen.runtime.laws import sampled as laws_sampled
    real = laws_sampled.make_plan

    def plan(*a, **k):
        p = real(*a, **k)
        noise = p.pixel_noise.copy()
        for i in points:
            noise[from_frame:, 2 * i] += 1e4
        return dataclasses.replace(p, pixel_noise=noise)
    monkeypatch.setattr(laws_sampled, "make_plan", plan)


def test_a_feature_outside_the_image_drops_out_of_the_control(monkeypatch):
    """With on_fov_exit = "continue" a feature the camera does not see has e = 0 in (27): u is
    the command with that feature at its goal."""
    _push_out(monkeypatch, [1])
    s = s1(**{"monitors.on_fov_exit": "continue", "integrator.T": 0.01})
    sim = Simulation(s, backend="numpy")
    loop = sim.controller.loop()
    state = sim.controller.initial_state(loop)
    _, info = loop.step(state, 1e-3)
    assert info["n_visible"] == 3
    be = sim.be
    R, x = be.fkine(s.q0, s.dh)
    p_use = np.array(info["p"], float)
    p_use[2:4] = s.p_d[2:4]
    u_ref = be.control(R, x, be.jacob0(s.q0, s.dh), p_use, s.p_d, sim.theta_hat0, s.controller.k)
    u_all = be.control(R, x, be.jacob0(s.q0, s.dh), info["p"], s.p_d, sim.theta_hat0, s.controller.k)
    u_ref = u_ref * min(1.0, s.controller.u_max / np.max(np.abs(u_ref)))
    assert np.allclose(info["u"], u_ref, rtol=1e-12) and not np.allclose(info["u"], u_all)


def test_features_lost_stops_the_run(monkeypatch):
    _push_out(monkeypatch, [0, 2], from_frame=3)
    s = s1(**{"monitors.on_fov_exit": "continue", "camera.rate_hz": 100, "integrator.T": 0.2})
    r = simulate(s, backend="numpy")
    assert r.summary["status"] == "features_lost"
    assert r.summary["t_end"] == pytest.approx(0.03)
