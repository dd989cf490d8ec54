"""The camera-rate loop on an arm that is not six-jointed: a Franka Panda (7 joints, modified DH)
with the realistic camera, every loop family (the paper's law, the laws beyond it, IBVS) on the
C route against the numpy and CasADi routes, and the extra state laid out for 7 joints."""
from __future__ import annotations

import numpy as np
import pytest

from vsgen.runtime import scenario as sc
from vsgen.runtime.scenario.builder import new_input
from vsgen.runtime.sim.simulation import simulate

pytestmark = pytest.mark.integration      # derives the 7-joint code once (into the cache)

Q_D = [0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.8]
CAMERA = {"integrator.T": 0.5, "camera.rate_hz": 30.0, "camera.latency_s": 0.033,
          "camera.noise_px": 0.5, "camera.quantization_px": 1.0, "robot.joint_noise_rad": 1e-4,
          "monitors.on_fov_exit": "continue"}


@pytest.fixture(scope="module")
def panda() -> sc.Scenario:
    return sc.with_overrides(sc.from_input(new_input("panda", Q_D)), CAMERA)


def _tight_limits(s: sc.Scenario) -> sc.Scenario:
    """Joint limits 5 mrad either side of the start: every joint reaches one within the run."""
    q0 = np.asarray(s.q0, float)
    return sc.with_overrides(s, {"robot.q_min": (q0 - 5e-3).tolist(),
                                 "robot.q_max": (q0 + 5e-3).tolist()})


@pytest.mark.parametrize("limits", [False, True])
@pytest.mark.parametrize("law", ["adaptive", "dls", "hybrid", "ibvs_wrong"])
def test_a_seven_joint_arm_runs_the_camera_loop_on_every_route(panda, law, limits) -> None:
    case = _tight_limits(panda) if limits else panda
    runs = {be: simulate(case, backend=be, controller=law) for be in ("c", "numpy", "casadi")}
    c = runs["c"].trajectory
    assert c["q"].shape[1] == 7 and runs["c"].summary["sensing"]["camera"]["rate_hz"] == 30.0
    moved = float(np.max(np.abs(c["q"][-1] - c["q"][0])))
    assert moved > (1e-3 if not limits else 4e-3)                # the arm moved
    if limits:                       # the seventh joint's limit flag and command are its own
        assert runs["c"].summary["joint_limit_hits"] > 0
        assert np.all(np.abs(c["q"] - c["q"][0]) <= 5e-3 + 1e-12)
    for other in ("numpy", "casadi"):
        o = runs[other].trajectory
        assert runs[other].summary["status"] == runs["c"].summary["status"]
        assert o["t"].shape == c["t"].shape
        np.testing.assert_allclose(o["q"], c["q"], rtol=0, atol=1e-9 * moved, err_msg=other)
        np.testing.assert_array_equal(o["p_meas"], c["p_meas"])
        assert runs[other].summary.get("joint_limit_hits") == runs["c"].summary.get("joint_limit_hits")
