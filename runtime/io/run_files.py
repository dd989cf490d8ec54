"""Reading a run folder back: ``trajectory.npz``, ``summary.json`` and ``scenario.json`` into a
:class:`~vsgen.runtime.sim.result.SimResult` (what ``vsgen simulate`` wrote, also a ``.partial``
folder of an interrupted run)."""
from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from vsgen.errors import OutputError
from vsgen.runtime import scenario as sc
from vsgen.runtime.scenario import ScenarioError
from vsgen.runtime.sim.result import SimResult

__all__ = ["load_run", "RUN_FILES"]

RUN_FILES = ("trajectory.npz", "summary.json", "scenario.json")
RUN_TABLE = "run"   # the extra table of scenario.json (backend, controller, version, status)


def _json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise OutputError(path, f"cannot be read as JSON ({e})") from None
    if not isinstance(data, dict):
        raise OutputError(path, "holds no JSON object")
    return data


def _trajectory(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as npz:
            traj = {k: np.asarray(npz[k]) for k in npz.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise OutputError(path, f"is not a readable .npz file ({e})") from None
    if "t" not in traj:
        raise OutputError(path, "has no 't' array: not a vsgen trajectory")
    return traj


def load_run(folder: os.PathLike[str] | str) -> SimResult:
    """The :class:`SimResult` stored in a run folder.

    Parameters
    ----------
    folder : path
        A folder written by ``vsgen simulate`` (or its ``.partial`` twin).

    Returns
    -------
    SimResult
        Trajectory, summary, events, the resolved scenario, the law and backend that ran;
        ``final_state`` is None.

    Raises
    ------
    OutputError
        The folder or one of :data:`RUN_FILES` is missing or unreadable (names the path).
    ScenarioError
        ``scenario.json`` does not validate (names the field).
    """
    root = Path(folder)
    if not root.is_dir():
        raise OutputError(root, "is not a run folder (no such folder)")
    missing = [name for name in RUN_FILES if not (root / name).is_file()]
    if missing:
        raise OutputError(root, f"is not a run folder: {', '.join(missing)} missing "
                                f"(a run folder holds {', '.join(RUN_FILES)})")
    summary = _json(root / "summary.json")
    data = _json(root / "scenario.json")
    run = data.pop(RUN_TABLE, None) or {}
    try:
        scenario = sc.load(data)
    except ScenarioError as e:
        raise ScenarioError(e.field, f"{e.detail} (in {str(root / 'scenario.json')!r})") from None
    law = str(run.get("controller") or summary.get("controller") or scenario.controller.law)
    backend = str(run.get("backend") or summary.get("backend") or "unknown")
    return SimResult(trajectory=_trajectory(root / "trajectory.npz"), summary=summary,
                     events=list(summary.get("events") or []), scenario=scenario, law=law,
                     backend=backend)
