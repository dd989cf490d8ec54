"""The public Python API of vsgen, for notebooks and scripts.

>>> import vsgen
>>> result = vsgen.simulate("S1", backend="casadi")       # doctest: +SKIP
>>> result.status, result.to_dataframe().shape              # doctest: +SKIP

Every function validates its input before any work starts and raises a
:class:`~vsgen.errors.FieldError` subclass naming the bad field (``ScenarioError`` for a
scenario, a backend or a controller name).
"""
from __future__ import annotations

import os
from typing import Any

from vsgen.runtime import scenario as _sc
from vsgen.runtime.io.run_files import load_run
from vsgen.runtime.scenario import Scenario, ScenarioError
from vsgen.runtime.sim.result import SimResult

__all__ = ["simulate", "load_scenario", "scenarios", "new_scenario", "scenario_from",
           "load_run", "figures", "SimResult", "Scenario"]


def scenarios() -> tuple[str, ...]:
    """The names of the built-in scenarios.

    Returns
    -------
    tuple of str
        For example ``("S1", "S2")``: S1 camera-in-hand, S2 fixed camera.
    """
    return tuple(_sc.BUILTIN)


def load_scenario(name_or_path: str | os.PathLike[str]) -> Scenario:
    """A validated scenario.

    Parameters
    ----------
    name_or_path : str or path
        A built-in name (see :func:`scenarios`), a ``.toml`` input file, or the
        ``scenario.json`` of a run folder (its ``run`` table is ignored).

    Returns
    -------
    Scenario
        Fully resolved and read-only.

    Raises
    ------
    ScenarioError
        Unknown name, missing file or a bad field (the error's ``field`` names it).
    """
    from vsgen.runtime.io.simulate_cli import load_source
    return load_source(os.fspath(name_or_path))


def new_scenario(robot: Any, q_d: Any, *, configuration: str = "camera_in_hand",
                 camera: Any = None, points: int = 4, size: float = 0.1,
                 distance: float | None = None, tilt_deg: float | None = None,
                 spin_deg: float | None = None, marker_offset: float = 0.05,
                 start_offset: Any = None, estimate: dict[str, Any] | None = None,
                 name: str | None = None) -> Scenario:
    """A new scenario with the target placed in front of the camera at ``q_d`` (as
    ``vsgen scenario new``; docs/scenarios.md says how).

    Parameters
    ----------
    robot : str, dict or roboticstoolbox DHRobot
        ``"puma560"``, ``"ur5"``, ``"panda"``, ``"rtb:<Model>"``, a ``[robot]`` table, or a
        DHRobot (standard or modified DH, revolute; its base, tool, offsets and qlim are used).
    q_d : sequence of float
        Goal joint angles (rad), one per joint.
    configuration : {"camera_in_hand", "fixed_camera"}
    camera : dict or machinevisiontoolbox CentralCamera, optional
        The true camera: [camera] keys, or a CentralCamera (intrinsics from K and imagesize; in
        hand its ``pose`` is the camera frame on the flange). A fixed camera is placed
        ``distance`` from the marker, so only its intrinsics are used. Default S1's camera.
    points, size, distance, tilt_deg, spin_deg, marker_offset, start_offset
        Target and start, as the options of ``vsgen scenario new``.
    estimate : dict, optional
        [estimate] keys changing the reference scenario's wrong calibration.

    Raises
    ------
    ScenarioError
        A bad argument (``field`` is its name: ``"q_d"``, ``"points"``, ``"robot"``...).
    """
    from vsgen.runtime.scenario.builder import new_input
    from vsgen.runtime.scenario.interop import camera_table, robot_table
    cam = None if camera is None else camera_table(camera, configuration,
                                                   pose=configuration == "camera_in_hand")
    d = new_input(robot_table(robot), list(q_d), configuration=configuration, points=points,
                  size=size, distance=distance, tilt_deg=tilt_deg, spin_deg=spin_deg,
                  marker_offset=marker_offset, start_offset=start_offset, camera=cam,
                  estimate=estimate, name=name)
    return _sc.from_input(d)


def scenario_from(scenario: Scenario | str | os.PathLike[str], *, robot: Any = None,
                  camera: Any = None, overrides: dict[str, Any] | None = None) -> Scenario:
    """``scenario`` with its robot and/or true camera replaced, then dotted ``overrides``.

    ``robot`` and ``camera`` are as in :func:`new_scenario`, except that a CentralCamera's pose
    is always used: on the flange (camera in hand) or in the base frame (fixed camera). The
    wrong calibration keeps its stated errors relative to the new camera; the points, q0 and
    q_d are kept, so they must suit the new arm (see :func:`new_scenario` otherwise).
    """
    from vsgen.runtime.scenario.interop import camera_table, robot_table
    s = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    changes: dict[str, Any] = {}
    if robot is not None:
        changes["robot"] = robot_table(robot)
    if camera is not None:
        old = {k: v for k, v in s.inputs.get("camera", {}).items()}
        for k in ("fku", "fkv", "u0", "v0", "phi_deg", "A_bar", "R_c", "R_c_axis",
                  "R_c_angle_deg", "p_c"):
            old.pop(k, None)
        changes["camera"] = {**old, **camera_table(camera, s.configuration)}
    return _sc.with_overrides(s, {**changes, **(overrides or {})})


def simulate(scenario: Scenario | str | os.PathLike[str], *, backend: str = "c",
             controller: str | None = None, overrides: dict[str, Any] | None = None,
             progress: bool = False) -> SimResult:
    """Run a scenario in closed loop and return its :class:`SimResult`.

    Parameters
    ----------
    scenario : Scenario, str or path
        A Scenario, a built-in name or a scenario file (as :func:`load_scenario`).
    backend : {"c", "casadi", "numpy"}
        The generated code to run on; ``"c"`` needs a C compiler, ``"casadi"`` none.
    controller : str, optional
        ``"adaptive"``, ``"ibvs_true"``, ``"ibvs_wrong"`` or ``"transpose_frozen"``; default
        the scenario's ``controller.law``.
    overrides : dict, optional
        Dotted scenario fields and values, e.g. ``{"integrator.T": 2.0, "controller.k": 4e-4}``.
    progress : bool
        Show a progress bar (``tqdm.auto``: a widget in notebooks).

    Returns
    -------
    SimResult
        ``trajectory`` (arrays, one row a sample), ``summary`` (status, RMS figures, events),
        ``events``, ``scenario``; ``to_dataframe()`` and ``to_xarray()`` convert it.

    Raises
    ------
    ScenarioError
        A bad scenario, override, backend or controller, before anything runs.
    BackendError
        The generated code cannot be loaded (e.g. no C compiler for ``backend="c"``).
    """
    from vsgen.runtime.sim.simulation import Simulation
    if overrides is not None and not isinstance(overrides, dict):
        raise ScenarioError("overrides", f"must be a dict of dotted field names to values, got "
                                         f"{type(overrides).__name__}")
    s = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if overrides:
        s = _sc.with_overrides(s, overrides)
    return Simulation(s, backend, controller).run(progress=progress, interruptible=False)


def figures(result: SimResult) -> dict[str, Any]:
    """Every figure of a run as a ``matplotlib.figure.Figure`` (no backend is chosen).

    Parameters
    ----------
    result : SimResult
        From :func:`simulate` or :func:`load_run`.

    Returns
    -------
    dict
        File stem (``"image_plane"``, ``"feature_errors"``, ...) to Figure; a notebook shows
        one by evaluating it, a script saves it with ``fig.savefig(path)``.
    """
    from vsgen.runtime.io.plots import result_figures
    return result_figures(result)
