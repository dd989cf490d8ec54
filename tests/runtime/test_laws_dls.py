"""The laws beyond the paper's (runtime/laws/dls.py): their [controller] fields, validated when
the scenario is read, and their loop on the numpy route (no compiler); with a camera model
they run the camera-rate loop (tests/runtime/test_law_sampled.py)."""
from __future__ import annotations

import numpy as np
import pytest

from vsgen.runtime import laws
from vsgen.runtime import scenario as sc
from vsgen.runtime.backends.law_loop import PythonLawLoop
from vsgen.runtime.backends.law_sampled import PythonLawSampledLoop
from vsgen.runtime.backends.sampled import SAMPLED_ROW_KEYS
from vsgen.runtime.laws.options import LAW_FIELDS
from vsgen.runtime.scenario import ScenarioError
from vsgen.runtime.sim.simulation import Simulation


def _with(**controller: object) -> sc.Scenario:
    return sc.with_overrides(sc.load("S1"), {f"controller.{k}": v for k, v in controller.items()})


@pytest.mark.parametrize(("field", "value", "allowed"), [
    ("mu", -1.0, "a number >= 0"), ("dls_gain", 0, "a positive number"),
    ("estimator", "kalman", "'frozen', 'paper', 'prediction', 'history'"),
    ("matrix", "J", "'Pi', 'L'"), ("gauge", 1, "'none', 'norm'"),
    ("history_s", "forever", '"all"'), ("excitation_amplitude", float("nan"), ">= 0"),
    ("switch_px", True, ">= 0"),
])
def test_a_bad_law_field_is_refused_naming_it_and_what_is_allowed(field, value, allowed):
    with pytest.raises(ScenarioError) as err:
        _with(**{field: value})
    assert err.value.field == f"controller.{field}"
    assert allowed in str(err.value)


def test_the_excitation_needs_a_duration_inside_the_run():
    with pytest.raises(ScenarioError, match="controller.excitation_s"):
        _with(excitation_amplitude=0.1, excitation_s=0)
    # not given: the law's default duration decides (dls has none, dls_excite one second)
    with pytest.raises(ScenarioError, match="controller.excitation_s"):
        Simulation(_with(excitation_amplitude=0.1), "numpy", controller="dls")
    assert Simulation(_with(excitation_amplitude=0.1), "numpy",
                      controller="dls_excite").controller.law_options().excitation_s == 1.0
    with pytest.raises(ScenarioError, match="integrator.T"):
        _with(excitation_amplitude=0.1, excitation_s=10.0)
    assert _with(excitation_amplitude=0.1, excitation_s=1.0).controller.options["excitation_s"] == 1.0


def test_law_fields_are_known_keys_and_survive_the_resolved_form():
    s = _with(mu=3, estimator="history", history_s="all")
    assert s.controller.options == {"mu": 3.0, "estimator": "history", "history_s": "all"}
    back = sc.from_dict(s.to_dict())
    assert back.controller == s.controller
    with pytest.raises(ScenarioError, match="did you mean 'mu'"):
        sc.from_dict({**s.to_dict(), "controller": {**s.to_dict()["controller"], "muu": 1}})
    assert set(LAW_FIELDS) <= set(laws.get("dls").defaults)


def test_scenario_fields_override_the_law_defaults():
    ctl = Simulation(_with(estimator="frozen", mu=5), "numpy", controller="dls").controller
    o = ctl.law_options()
    assert (o.estimator, o.mu, o.gauge, o.k) == ("frozen", 5.0, "none", 2.0)
    assert laws.get("dls_excite")(ctl.scenario, ctl.be, ctl.start, ctl.dt).law_options().excitation_s == 1.0


def test_the_numpy_loop_steps_the_dls_command_and_keeps_the_gauge():
    sim = Simulation(_with(estimator="prediction", gauge="norm"), "numpy", controller="dls")
    loop = sim.controller.loop()
    assert isinstance(loop, PythonLawLoop)
    st = sim.controller.initial_state(loop)
    info = loop.evaluate(st)
    e = info["p"] - sim.scenario.p_d
    M = sim.be.Pi(sim.start.R_r, sim.start.x_r, sim.start.J, info["p"], sim.scenario.p_d,
                  st.theta_hat)
    # u solves the damped normal equations (before the |u| limit scaled it)
    residual = (M.T @ M + 1.0 * np.eye(6)) @ (info["u"] / info["scale"]) + 2.0 * M.T @ e
    assert np.max(np.abs(residual)) < 1e-8 * np.max(np.abs(2.0 * M.T @ e))
    dx = loop.rhs(st.x)[0]
    n = sim.be.n_joints + 1
    assert abs(st.theta_hat @ dx[n:n + sim.be.n_params]) < 1e-9 * np.linalg.norm(st.theta_hat) \
        * np.linalg.norm(dx[n:n + sim.be.n_params])
    end, logs = loop.run(st, 1e-3, 3)
    assert logs["q"].shape == (3, 6) and np.isnan(logs["v_theta"]).all()
    assert np.linalg.norm(end.theta_hat) == pytest.approx(np.linalg.norm(st.theta_hat), rel=1e-9)


@pytest.mark.parametrize("law", ["dls", "dls_excite", "hybrid"])
def test_a_law_with_a_camera_model_runs_the_camera_loop(law):
    camera = sc.with_overrides(sc.load("S1_CAMERA"), {"controller.law": law})
    assert camera.sensing.active and camera.controller.law == law
    sim = Simulation(camera, "numpy")
    loop = sim.controller.loop()
    assert isinstance(loop, PythonLawSampledLoop) and not isinstance(loop, PythonLawLoop)
    end, logs = loop.run(sim.controller.initial_state(loop), sim.dt, 40)
    assert set(logs) == set(SAMPLED_ROW_KEYS)
    assert np.array_equal(logs["u"][1], logs["u"][0])       # held: 30 Hz frames, dt = 1 ms
    assert not np.array_equal(logs["p_meas"][0], logs["p"][0])   # noise and quantization
