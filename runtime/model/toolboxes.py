"""Arms and cameras from Corke's toolboxes (the ``robots`` extra), converted to this project's
models: a ``roboticstoolbox`` ``DHRobot`` to :class:`~vsgen.runtime.model.kinematics.DH`, a
machinevision-toolbox ``CentralCamera`` to the intrinsics Ā (eq. 5) and image size.

Nothing here imports a toolbox at module load: the objects are read by their attributes, so a
user who has the toolbox passes its objects and everyone else never needs it.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsgen.runtime.model.kinematics import DH

__all__ = ["ToolboxError", "dh_from_rtb", "rtb_model", "rtb_model_names", "camera_intrinsics",
           "camera_pose"]


class ToolboxError(ValueError):
    """The object cannot be used (not a revolute DHRobot, not a CentralCamera, ...)."""


def _matrix(x: Any) -> NDArray[np.float64]:
    """An SE3 (spatialmath) or a plain 4×4 array as a 4×4 float array."""
    return np.array(getattr(x, "A", x), dtype=float)


def dh_from_rtb(robot: Any) -> DH:
    """The :class:`DH` of a roboticstoolbox ``DHRobot`` (standard or modified, revolute joints):
    its a, d, alpha, offset, base, tool and, when every link has them, its joint limits."""
    links = getattr(robot, "links", None)
    if links is None or not hasattr(robot, "mdh") or not all(
            hasattr(lk, "alpha") and hasattr(lk, "a") for lk in links):
        raise ToolboxError(f"expected a roboticstoolbox DHRobot, got {type(robot).__name__} "
                           "(ETS and URDF models are not DH tables: give a urdf instead)")
    for j, lk in enumerate(links):
        if getattr(lk, "isprismatic", False) or getattr(lk, "sigma", 0) == 1:
            raise ToolboxError(f"joint {j + 1} of {getattr(robot, 'name', 'the robot')!r} is "
                               "prismatic: only revolute joints are supported")
        if getattr(lk, "flip", False):
            raise ToolboxError(f"joint {j + 1} of {getattr(robot, 'name', 'the robot')!r} is "
                               "flipped (turns about -z): not supported")
    lims = [getattr(lk, "qlim", None) for lk in links]
    qlim = None
    if all(lim is not None for lim in lims):
        qlim = np.array(lims, dtype=float).reshape(len(links), 2).T
    return DH(a=[float(lk.a) for lk in links], d=[float(lk.d) for lk in links],
              alpha=[float(lk.alpha) for lk in links],
              offset=[float(lk.offset) for lk in links], modified=bool(robot.mdh),
              base=_matrix(robot.base), tool=_matrix(robot.tool), qlim=qlim)


def rtb_model_names() -> list[str]:
    """The class names of ``roboticstoolbox.models.DH`` (needs the toolbox)."""
    import roboticstoolbox as rtb  # optional: the robots extra
    return sorted(n for n in dir(rtb.models.DH) if not n.startswith("_")
                  and isinstance(getattr(rtb.models.DH, n), type))


def rtb_model(name: str) -> Any:
    """An instance of ``roboticstoolbox.models.DH.<name>`` (case-insensitive name)."""
    try:
        import roboticstoolbox as rtb  # optional: the robots extra
    except ImportError:
        raise ToolboxError("rtb: models need roboticstoolbox: pip install 'vsgen[robots]'") \
            from None
    names = {n.lower(): n for n in rtb_model_names()}
    if name.lower() not in names:
        raise ToolboxError(f"roboticstoolbox.models.DH has no model {name!r}; it has: "
                           f"{', '.join(names.values())}")
    return getattr(rtb.models.DH, names[name.lower()])()


def camera_intrinsics(camera: Any) -> tuple[NDArray[np.float64], int, int]:
    """Ā (2×3) of eq. (5) and the image (width, height) of a machinevision-toolbox
    ``CentralCamera``: Ā = the first two rows of its K, i.e. f/ρ_u, f/ρ_v and the principal
    point (pixels)."""
    if not all(hasattr(camera, k) for k in ("K", "imagesize", "pose")):
        raise ToolboxError(f"expected a machinevisiontoolbox CentralCamera, got "
                           f"{type(camera).__name__}")
    if getattr(camera, "distortion", None) is not None and np.any(
            np.asarray(camera.distortion, float) != 0):
        raise ToolboxError("the camera has lens distortion: the model here is a pin-hole")
    K = np.array(camera.K, dtype=float)
    size = camera.imagesize
    if size is None:
        raise ToolboxError("the camera has no image size: give CentralCamera(imagesize=...)")
    return K[:2].copy(), int(size[0]), int(size[1])


def camera_pose(camera: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(R_c, p_c) in the paper's convention from the camera's pose T (the camera frame in the
    frame it is attached to: the flange for a camera in hand, the base for a fixed camera).

    A point y of that frame has camera coordinates Rᵀ(y − t), T = (R, t). Camera in hand (eq.
    29) m̄ = R_c (y + p_c), so R_c = Rᵀ and p_c = −t; fixed camera m̄ = R_c (x − x_c), so
    R_c = Rᵀ and p_c = x_c = t. This returns (Rᵀ, t); the camera-in-hand caller negates t.
    """
    T = _matrix(camera.pose)
    return T[:3, :3].T.copy(), T[:3, 3].copy()
