"""The laws beyond the paper's against the targets of docs/laws.md, measured by the run itself
(C backend, the built-in uncalibrated cases), and their command line."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from vsgen.runtime import scenario as sc
from vsgen.runtime.sim.simulation import Simulation


def _residual(theta_hat: np.ndarray, theta: np.ndarray) -> float:
    c = theta_hat @ theta / (theta @ theta)
    return float(np.linalg.norm(theta_hat - c * theta) / np.linalg.norm(theta))


@pytest.mark.e2e
@pytest.mark.parametrize(("case", "law"), [("S1", "dls"), ("S2", "dls"),
                                           ("S1_ROT90", "dls_frozen")])
def test_the_dls_step_reaches_the_targets(case, law):
    s = sc.with_overrides(sc.load(case), {"integrator.T": 5.5 if case != "S1_ROT90" else 10.0})
    summary = Simulation(s, "c", controller=law).run().summary
    limit = 5.0 if case in ("S1", "S2") else 10.0
    key = "t_01px" if case in ("S1", "S2") else "t_1px"
    assert summary[key] is not None and summary[key] < limit, summary[key]


@pytest.mark.e2e
def test_the_excitation_phase_puts_theta_hat_on_the_ray():
    s = sc.with_overrides(sc.load("S2"), {"integrator.T": 2.0})
    sim = Simulation(s, "c", controller="dls_excite")
    res = sim.run()
    th = np.asarray(res.trajectory["theta_hat"])
    assert _residual(th[0], sim.theta) > 0.2
    assert _residual(th[-1], sim.theta) < 0.01
    assert res.summary["excitation"] == {"amplitude_rad": 0.02, "duration_s": 1.0}


@pytest.mark.integration
def test_a_law_runs_from_the_command_line(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "vsgen", "simulate", "S1", "--controller",
                           "dls_frozen", "--T", "0.3", "--out", str(out), "--no-figures",
                           "--set", "controller.mu=2"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["controller"] == "dls_frozen"
    assert summary["law_options"]["mu"] == 2.0 and summary["law_options"]["estimator"] == "frozen"
    bad = subprocess.run([sys.executable, "-m", "vsgen", "simulate", "S1", "--controller", "dls",
                          "--set", "controller.estimator=kalman", "--out", str(tmp_path / "b")],
                         capture_output=True, text=True, timeout=600)
    assert bad.returncode == 2 and "controller.estimator" in bad.stderr
