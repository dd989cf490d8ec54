"""Scenario tables from Corke's toolbox objects (the ``robots`` extra): a roboticstoolbox
``DHRobot`` as a ``[robot]`` table, a machinevision-toolbox ``CentralCamera`` as ``[camera]``
keys. Errors are ScenarioError naming ``robot`` or ``camera``."""
from __future__ import annotations

from typing import Any

from vsgen.runtime.model.toolboxes import ToolboxError, camera_intrinsics, camera_pose, dh_from_rtb
from vsgen.runtime.scenario.arm import arm_record
from vsgen.runtime.scenario.fields import ScenarioError

__all__ = ["robot_table", "camera_table"]


def robot_table(robot: Any) -> dict[str, Any]:
    """The ``[robot]`` table of a DHRobot: its dh or mdh table, base, tool and limits; a name
    string or a table passes through."""
    if isinstance(robot, (str, dict)):
        return {"name": robot} if isinstance(robot, str) else dict(robot)
    try:
        arm = dh_from_rtb(robot)
    except ToolboxError as e:
        raise ScenarioError("robot", str(e)) from None
    return arm_record(arm, str(getattr(robot, "name", "") or "custom"))


def camera_table(camera: Any, configuration: str, pose: bool = True) -> dict[str, Any]:
    """``[camera]`` keys of a CentralCamera: Ā from K, width and height, and with ``pose``
    R_c, p_c from its pose (on the flange for a camera in hand, in the base frame for a fixed
    camera; see :func:`~vsgen.runtime.model.toolboxes.camera_pose`). A dict passes through."""
    if isinstance(camera, dict):
        return dict(camera)
    try:
        A, w, h = camera_intrinsics(camera)
        R_c, t = camera_pose(camera)
    except ToolboxError as e:
        raise ScenarioError("camera", str(e)) from None
    out: dict[str, Any] = {"width": w, "height": h}
    if A[0, 1] == 0.0:
        out.update(fku=float(A[0, 0]), fkv=float(A[1, 1]), u0=float(A[0, 2]),
                   v0=float(A[1, 2]), phi_deg=90.0)
    else:
        out["A_bar"] = A.tolist()
    if pose:
        out["R_c"] = R_c.tolist()
        out["p_c"] = (-t if configuration == "camera_in_hand" else t).tolist()
    return out
