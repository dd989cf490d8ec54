"""The camera-rate loop in the generated C entry point: the same run as the numpy and CasADi
routes for the same seed, and the camera-rate command on the C backend (compiles: integration)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from vsgen.runtime import scenario as sc
from vsgen.runtime.backends.sampling import make_plan
from vsgen.runtime.io.simulate_cli import simulate_main
from vsgen.runtime.sim.simulation import Simulation, simulate

pytestmark = pytest.mark.integration

EVERYTHING = {"camera.rate_hz": 30, "camera.latency_s": 0.033, "camera.noise_px": 0.5,
              "camera.quantization_px": 1.0, "camera.distortion": [0.05, -0.01],
              "robot.joint_noise_rad": 1e-3, "robot.qd_max": 0.8, "sensing.seed": 3,
              "robot.q_min": [-3, -3, -3, -3, -3, 0.75], "robot.q_max": [3.0] * 6,
              "integrator.T": 0.6}


def test_c_runs_the_sampled_loop_in_its_entry_point():
    s = sc.with_overrides(sc.load("S1"), EVERYTHING)
    loop = Simulation(s, backend="c").controller.loop()
    assert type(loop).__name__ == "CSampledLoop"


@pytest.mark.parametrize("name", ["S1", "S2"])
def test_c_numpy_and_casadi_agree_for_the_same_seed(name):
    over = dict(EVERYTHING)
    if name == "S2":
        over.pop("robot.q_min"), over.pop("robot.q_max")
    s = sc.with_overrides(sc.load(name), over)
    runs = {be: simulate(s, backend=be) for be in ("c", "numpy", "casadi")}
    ref = runs["c"].trajectory
    for be in ("numpy", "casadi"):
        t = runs[be].trajectory
        assert np.array_equal(ref["p_meas"], t["p_meas"])       # quantized: the same pixels
        assert np.max(np.abs(ref["q"] - t["q"])) < 1e-10
        assert np.max(np.abs(ref["theta_hat"] - t["theta_hat"])) < 1e-8 * np.max(np.abs(ref["theta_hat"]))
        assert np.allclose(ref["V"], t["V"], rtol=1e-7, equal_nan=True)
        assert runs[be].summary["joint_limit_hits"] == runs["c"].summary["joint_limit_hits"]
    if name == "S1":
        assert runs["c"].summary["joint_limit_hits"] >= 1
        assert ref["q"][:, 5].min() >= 0.75 - 1e-12


def test_the_camera_rate_command_on_the_c_backend(tmp_path):
    """`vsgen simulate S1 --set camera.rate_hz=30 --set camera.latency_s=0.033 --set
    camera.noise_px=0.5`: p_meas − p has σ = 0.5 px at the frames, changes only at frame
    times and lags by the latency; the summary carries the verdict fields."""
    out = tmp_path / "run"
    rc = simulate_main(["S1", "--set", "camera.rate_hz=30", "--set", "camera.latency_s=0.033",
                        "--set", "camera.noise_px=0.5", "--out", str(out), "--no-figures",
                        "--quiet"])
    assert rc in (0, 1)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["backend"] == "c" and summary["sensing"]["camera"]["rate_hz"] == 30
    # S1's gain is far above the stability limit of a 30 Hz loop: said before the run, and the
    # run, stuck far from the goal, is judged stalled (not merely slow)
    assert summary["status"] == "stalled" and not summary["success"]
    assert "gain_above_stability_limit" in summary["event_counts"]
    assert summary["stability_number"] > summary["stability_limit"]
    for key in ("pose_error_m", "pose_error_deg", "joint_error_rad", "max_retreat_m",
                "saturated_fraction", "joint_limit_hits"):
        assert key in summary
    T = np.load(out / "trajectory.npz")
    s = sc.with_overrides(sc.load("S1"), {"camera.rate_hz": 30, "camera.latency_s": 0.033,
                                          "camera.noise_px": 0.5})
    n = len(T["t"])
    plan = make_plan(s, n - 1, 1e-3)
    frames = plan.frame_steps[plan.frame_steps < n]
    changed = np.flatnonzero(np.any(np.diff(T["p_meas"], axis=0) != 0, axis=1)) + 1
    assert set(changed.tolist()) <= set(frames.tolist()) and len(changed) > 0.9 * len(frames)
    resid = T["p_meas"][frames] - T["p"][np.maximum(frames - 33, 0)]
    assert abs(float(np.std(resid)) - 0.5) < 0.03
    assert abs(float(np.mean(resid))) < 0.03
    early = frames[(frames > 33) & (frames < 1000)]      # without the lag: far off while moving
    lagless = T["p_meas"][early] - T["p"][early]
    assert np.std(lagless) > 2 * np.std(resid)
