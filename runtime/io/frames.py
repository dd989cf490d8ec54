"""A run's trajectory as a pandas data frame or an xarray dataset (both optional extras).

Column and variable names, with their units (:data:`UNITS`):

==================  ============================  =======  =====================================
frame column        xarray variable (dims)        unit     meaning
==================  ============================  =======  =====================================
``t`` (the index)   ``time`` (coordinate)         s        sample time n·dt
``q1`` … ``q6``     ``q`` (time, joint)           rad      joint angles
``u1`` … ``u6``     ``u`` (time, joint)           rad/s    applied joint rates q̇ (after saturation)
``p_u1``, ``p_v1``  ``p_u``, ``p_v`` (time, point) px      measured pixel coordinates of point i
``e_u1``, ``e_v1``  ``e_u``, ``e_v`` (time, point) px      pixel error p − p* of point i
``p_hat_u1`` …      ``p_hat_u``, ``p_hat_v``      px       predicted pixels p̂ of point i
``z1`` …            ``z`` (time, point)           m        true depth of point i
``z_hat1`` …        ``z_hat`` (time, point)       m        predicted depth ẑ of point i
``theta_hat[NAME]`` ``theta_hat`` (time, param)   —        estimate Θ̂, one entry per Θ name
``V``               ``V`` (time)                  px²·m    Lyapunov function (NaN for IBVS)
``scale``           ``scale`` (time)              —        saturation factor applied to u
``proj_active``     ``proj_active`` (time)        —        1 where the projection acted
``rms``             ``rms`` (time)                px       RMS pixel error per point
``pred_rms``        ``pred_rms`` (time)           px       RMS of p − p̂ per point
==================  ============================  =======  =====================================

The Θ names are those of the generated code's manifest for the run's configuration (for
example ``m12*x3_2``); pandas and xarray are imported only when a frame is asked for
(``pip install 'vsgen[frames]'``).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from vsgen.errors import UsageError

if TYPE_CHECKING:  # pragma: no cover
    from vsgen.runtime.sim.result import SimResult

__all__ = ["to_dataframe", "to_xarray", "theta_names", "UNITS"]

UNITS = {"t": "s", "time": "s", "q": "rad", "u": "rad/s", "p": "px", "e": "px", "p_hat": "px",
         "z": "m", "z_hat": "m", "theta_hat": "1", "V": "px^2 m", "scale": "1",
         "proj_active": "1", "rms": "px", "pred_rms": "px"}
_PIXEL_KEYS = ("p", "e", "p_hat")
_POINT_KEYS = ("z", "z_hat")
_JOINT_KEYS = ("q", "u")
_SCALAR_KEYS = ("V", "scale", "proj_active", "rms", "pred_rms")


def _need(module: str) -> Any:
    import importlib
    try:
        return importlib.import_module(module)
    except ImportError:
        raise UsageError(f"{module} is not installed: pip install 'vsgen[frames]'") from None


def theta_names(configuration: str, n_params: int) -> list[str]:
    """The ``n_params`` Θ names of ``configuration`` from the generated manifest.

    Falls back to ``theta0 …`` when the manifest's layout has another length (code generated
    for another number of points than the run's)."""
    from vsgen.runtime.backends.manifest import load_manifest
    try:
        names = load_manifest().layout(configuration).names
    except (KeyError, Exception):  # no manifest: numbered names still work
        names = []
    return list(names) if len(names) == n_params else [f"theta{k}" for k in range(n_params)]


def _columns(result: SimResult) -> dict[str, np.ndarray]:
    tr = result.trajectory
    cols: dict[str, np.ndarray] = {}
    for key in _JOINT_KEYS:
        if key in tr:
            for j in range(tr[key].shape[1]):
                cols[f"{key}{j + 1}"] = tr[key][:, j]
    for key in _PIXEL_KEYS:
        if key in tr:
            for i in range(tr[key].shape[1] // 2):
                cols[f"{key}_u{i + 1}"] = tr[key][:, 2 * i]
                cols[f"{key}_v{i + 1}"] = tr[key][:, 2 * i + 1]
    for key in _POINT_KEYS:
        if key in tr:
            for i in range(tr[key].shape[1]):
                cols[f"{key}{i + 1}"] = tr[key][:, i]
    if "theta_hat" in tr:
        names = theta_names(result.scenario.configuration, tr["theta_hat"].shape[1])
        for k, name in enumerate(names):
            cols[f"theta_hat[{name}]"] = tr["theta_hat"][:, k]
    for key in _SCALAR_KEYS:
        if key in tr:
            cols[key] = tr[key]
    return cols


def to_dataframe(result: SimResult) -> Any:
    """A ``pandas.DataFrame``, one row per logged sample, indexed by ``t`` [s].

    Parameters
    ----------
    result : SimResult
        A finished run (from :func:`vsgen.simulate` or :func:`vsgen.load_run`).

    Returns
    -------
    pandas.DataFrame
        Columns as in the module table; ``df.attrs`` holds the units and the run's names.
    """
    pd = _need("pandas")
    t = np.asarray(result.trajectory["t"], dtype=float)
    df = pd.DataFrame(_columns(result), index=pd.Index(t, name="t"))
    df.attrs.update(units=dict(UNITS), scenario=result.scenario.name, law=result.law,
                    backend=result.backend, configuration=result.scenario.configuration)
    return df


def to_xarray(result: SimResult) -> Any:
    """An ``xarray.Dataset`` with dimensions ``time``, ``joint``, ``point`` and ``param``.

    Parameters
    ----------
    result : SimResult
        A finished run.

    Returns
    -------
    xarray.Dataset
        Variables as in the module table, each with a ``units`` attribute; the ``param``
        coordinate holds the Θ names (also in ``ds.attrs["theta_names"]``).
    """
    xr = _need("xarray")
    tr = result.trajectory
    t = np.asarray(tr["t"], dtype=float)
    data: dict[str, Any] = {}
    for key in _JOINT_KEYS:
        if key in tr:
            data[key] = (("time", "joint"), np.asarray(tr[key]), {"units": UNITS[key]})
    for key in _PIXEL_KEYS:
        if key in tr:
            a = np.asarray(tr[key])
            data[f"{key}_u"] = (("time", "point"), a[:, 0::2], {"units": UNITS[key]})
            data[f"{key}_v"] = (("time", "point"), a[:, 1::2], {"units": UNITS[key]})
    for key in _POINT_KEYS:
        if key in tr:
            data[key] = (("time", "point"), np.asarray(tr[key]), {"units": UNITS[key]})
    names: list[str] = []
    if "theta_hat" in tr:
        names = theta_names(result.scenario.configuration, tr["theta_hat"].shape[1])
        data["theta_hat"] = (("time", "param"), np.asarray(tr["theta_hat"]),
                             {"units": UNITS["theta_hat"]})
    for key in _SCALAR_KEYS:
        if key in tr:
            data[key] = (("time",), np.asarray(tr[key]), {"units": UNITS[key]})
    n_joints = tr["q"].shape[1] if "q" in tr else 0
    n_points = result.scenario.n_points
    coords: dict[str, Any] = {"time": ("time", t, {"units": "s"}),
                              "joint": np.arange(1, n_joints + 1),
                              "point": np.arange(1, n_points + 1)}
    if names:
        coords["param"] = names
    return xr.Dataset(data, coords=coords, attrs={
        "scenario": result.scenario.name, "law": result.law, "backend": result.backend,
        "configuration": result.scenario.configuration, "theta_names": names})
