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

__all__ = ["simulate", "load_scenario", "scenarios", "load_run", "figures", "SimResult",
           "Scenario"]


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
    from vsgen.runtime.io.simulate_cli import load_source  # noqa: PLC0415
    return load_source(os.fspath(name_or_path))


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
    from vsgen.runtime.sim.simulation import Simulation  # noqa: PLC0415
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
    from vsgen.runtime.io.plots import result_figures  # noqa: PLC0415
    return result_figures(result)
