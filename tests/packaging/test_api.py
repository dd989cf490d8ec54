"""The public Python API: simulate, load_scenario, scenarios, load_run, data frames, errors."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import vsgen
from vsgen.errors import FieldError
from vsgen.runtime.backends.manifest import load_manifest
from vsgen.runtime.io.simulate_cli import simulate_main
from vsgen.runtime.scenario import ScenarioError

SHORT = {"integrator.T": 0.05}


@pytest.fixture(scope="module")
def run():
    return vsgen.simulate("S1", overrides=SHORT)


def test_scenarios_and_load_scenario(tmp_path: Path) -> None:
    assert vsgen.scenarios()[:2] == ("S1", "S2") and "S1_ROT180" in vsgen.scenarios()
    s = vsgen.load_scenario("S2")
    assert s.configuration == "fixed_camera" and s.n_points == 4
    f = tmp_path / "my.toml"
    from vsgen.runtime.scenario import builtin_toml
    f.write_text(builtin_toml("S1"))
    assert vsgen.load_scenario(f) == vsgen.load_scenario("S1")


def test_simulate_returns_the_result(run) -> None:
    assert isinstance(run, vsgen.SimResult)
    assert run.backend == "c" and run.law == "adaptive" and run.scenario.name == "S1"
    assert run.trajectory["t"].size == 51 and run.summary["T"] == pytest.approx(0.05)


@pytest.mark.parametrize("call, field", [
    (lambda: vsgen.simulate("S9"), "file"),
    (lambda: vsgen.simulate("S1", overrides={"controller.kk": 1.0}), "controller.kk"),
    (lambda: vsgen.simulate("S1", overrides={"integrator.dt": -1.0}), "integrator.dt"),
    (lambda: vsgen.simulate("S1", backend="fortran"), "backend"),
    (lambda: vsgen.simulate("S1", controller="pid"), "controller.law"),
    (lambda: vsgen.simulate("S1", overrides=[("integrator.T", 1)]), "overrides"),
    (lambda: vsgen.load_scenario("nowhere.toml"), "file"),
])
def test_bad_input_names_the_field(call, field) -> None:
    with pytest.raises(FieldError) as ei:
        call()
    assert isinstance(ei.value, ScenarioError) and ei.value.field == field
    assert field in str(ei.value)


def test_dataframe_columns_and_values(run) -> None:
    pytest.importorskip("pandas")
    df = run.to_dataframe()
    tr = run.trajectory
    names = load_manifest().layout("camera_in_hand").names
    assert df.shape == (tr["t"].size, 6 + 6 + 3 * 8 + 2 * 4 + len(names) + 5)
    assert df.index.name == "t" and np.array_equal(df.index.to_numpy(), tr["t"])
    assert np.array_equal(df["u1"].to_numpy(), tr["u"][:, 0])
    assert np.array_equal(df["e_u3"].to_numpy(), tr["e"][:, 4])
    assert np.array_equal(df["e_v3"].to_numpy(), tr["e"][:, 5])
    k = names.index("m12*x3_2")
    assert np.array_equal(df["theta_hat[m12*x3_2]"].to_numpy(), tr["theta_hat"][:, k])
    assert df.attrs["units"]["u"] == "rad/s" and df.attrs["units"]["e"] == "px"


def test_xarray_dimensions_units_and_names(run) -> None:
    pytest.importorskip("xarray")
    ds = run.to_xarray()
    assert dict(ds.sizes) == {"time": 51, "joint": 6, "point": 4, "param": 120}
    assert ds["u"].attrs["units"] == "rad/s" and ds["z"].attrs["units"] == "m"
    assert ds["time"].attrs["units"] == "s"
    names = load_manifest().layout("camera_in_hand").names
    assert list(ds["param"].values) == names == ds.attrs["theta_names"]
    assert np.array_equal(ds["e_u"].sel(point=3).values, run.trajectory["e"][:, 4])
    th = ds["theta_hat"].sel(param="m12*x3_2").values
    assert np.array_equal(th, run.trajectory["theta_hat"][:, names.index("m12*x3_2")])


def test_load_run_round_trip(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    assert simulate_main(["S2", "--T", "0.05", "--out", str(out), "--no-figures", "--quiet"]) == 0
    capsys.readouterr()
    back = vsgen.load_run(out)
    again = vsgen.simulate("S2", overrides=SHORT)
    assert back.scenario == again.scenario and back.law == "adaptive" and back.backend == "c"
    assert back.status == again.status
    for key, arr in again.trajectory.items():
        assert np.array_equal(back.trajectory[key], arr, equal_nan=True), key


def test_load_run_of_a_bad_folder(tmp_path: Path) -> None:
    from vsgen.errors import OutputError
    with pytest.raises(OutputError, match="no such folder"):
        vsgen.load_run(tmp_path / "none")
    (tmp_path / "summary.json").write_text("{}")
    with pytest.raises(OutputError, match="trajectory.npz, scenario.json missing"):
        vsgen.load_run(tmp_path)


def test_figures_are_figures_and_pyplot_free(run) -> None:
    import sys

    from matplotlib.figure import Figure
    figs = vsgen.figures(run)
    assert {"image_plane", "feature_errors", "camera_velocity", "camera_path_3d",
            "conditioning", "lyapunov"} <= set(figs)
    assert all(isinstance(f, Figure) for f in figs.values())
    if "matplotlib.pyplot" in sys.modules:
        import matplotlib.pyplot as plt
        assert plt.get_fignums() == []
