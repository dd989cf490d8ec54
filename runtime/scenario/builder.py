"""A new scenario for any arm, built the way the reference scenarios are (numpy only).

Camera in hand (as S1): with the camera at q_d, the target's points in camera coordinates are
m_i = [0, 0, distance] + Rx(tilt)·Rz(spin)·[x_i, y_i, 0], mapped to the base frame by
x_pi = R_r(q_d) R_cᵀ m_i + x_r(q_d) − R_r(q_d) p_c (eq. 29 solved for x_p).

Fixed camera (as S2): the points s_i = [x_i, y_i, marker_offset] sit on the flange; the camera
frame has the base-frame rotation R_cb = R_r(q_d)·Ry(180°)·Rx(tilt)·Rz(spin) (R_c = R_cbᵀ) and
its centre x_c = (marker centre at q_d) − distance·(third column of R_cb): it looks at the
marker from ``distance``.

(x_i, y_i): the corners (−,−), (+,−), (+,+), (−,+) of a square of side ``size``; a fifth point
and more go evenly round a concentric square of half that side, starting at its (−,−) corner.
The start is q0 = q_d + ``start_offset`` (default: the reference scenario's; for n ≠ 6 joints its
first five entries (fewer if n < 6), 0.05 rad for each joint past the sixth, and its last entry
(the wrist roll) on the last joint). The true camera's intrinsics, the wrong calibration, the controller and
the integrator default to the reference scenario's (S1 in hand, S2 fixed).
"""
from __future__ import annotations

import copy
import math
import tomllib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsgen.runtime import scenario as sc
from vsgen.runtime.model.camera import CONFIGURATIONS, rotx, roty, rotz
from vsgen.runtime.model.kinematics import fkine
from vsgen.runtime.scenario.arm import read_arm
from vsgen.runtime.scenario.fields import _ALTERNATIVES, _KEYS, ScenarioError, _unknown
from vsgen.runtime.scenario.tables import read_camera

__all__ = ["REFERENCE", "DEFAULTS", "target_layout", "new_input"]

REFERENCE = {"camera_in_hand": "S1", "fixed_camera": "S2"}
# distance (m), tilt and spin (deg) of the reference scenarios' construction
DEFAULTS = {"camera_in_hand": {"distance": 0.5, "tilt_deg": 15.0, "spin_deg": 10.0},
            "fixed_camera": {"distance": 0.8, "tilt_deg": 15.0, "spin_deg": 0.0}}
EXTRA_OFFSET = 0.05  # rad: start offset of joints past the reference's six
POSE_KEYS = ("R_c", "R_c_axis", "R_c_angle_deg", "p_c")


def target_layout(n_points: int, size: float) -> NDArray[np.float64]:
    """(2, N) in-plane coordinates of the target's points (see the module docstring)."""
    h = size / 2
    corners = [(-h, -h), (h, -h), (h, h), (-h, h)]
    extra = n_points - 4
    inner = []
    for j in range(extra):  # evenly round the half-size square's perimeter
        t = 4.0 * j / extra
        k, f = int(t), t - int(t)
        (x0, y0), (x1, y1) = corners[k], corners[(k + 1) % 4]
        inner.append((0.5 * (x0 + f * (x1 - x0)), 0.5 * (y0 + f * (y1 - y0))))
    return np.array(corners + inner).T


def _merge(table: dict[str, Any], changes: Mapping[str, Any], path: str) -> dict[str, Any]:
    """``table`` with ``changes``; a key of one alternative drops the others (as overrides)."""
    out = dict(table)
    for k, v in changes.items():
        if k not in _KEYS[path]:
            raise ScenarioError(path, _unknown(k, path))
        for alts in _ALTERNATIVES.get(path, []):
            for group in alts:
                if k in group:
                    for other in alts:
                        if other is not group:
                            for o in other:
                                out.pop(o, None)
        out[k] = v
    return out


def _check_options(arm: Any, q_d: NDArray, n_points: int, size: float, distance: float) -> None:
    if q_d.size != arm.n:
        raise ScenarioError("q_d", f"needs {arm.n} values (one per joint of the robot), got "
                                   f"{q_d.size}")
    if not np.all(np.isfinite(q_d)):
        raise ScenarioError("q_d", f"must be finite numbers, got {q_d.tolist()}")
    if arm.qlim is not None:
        out = np.flatnonzero((q_d < arm.qlim[0]) | (q_d > arm.qlim[1]))
        if out.size:
            j = int(out[0])
            raise ScenarioError("q_d", f"joint {j + 1} = {q_d[j]:g} rad is outside its limits "
                                       f"[{arm.qlim[0, j]:g}, {arm.qlim[1, j]:g}]")
    if isinstance(n_points, bool) or not isinstance(n_points, int) or n_points < 4:
        raise ScenarioError("points", f"must be an integer >= 4, got {n_points!r}")
    for name, val in (("size", size), ("distance", distance)):
        if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
            raise ScenarioError(name, f"must be a positive number of metres, got {val!r}")


def _start(arm: Any, q_d: NDArray, ref: dict[str, Any], offset: Sequence[float] | None):
    if offset is None:
        six = np.round(np.array(ref["start"]["q0"]) - np.array(ref["goal"]["q_d"]), 12)
        off = six if arm.n == six.size else np.concatenate(
            [six[:min(5, arm.n - 1)], np.full(max(arm.n - 6, 0), EXTRA_OFFSET), six[-1:]])
    else:
        off = np.asarray(offset, dtype=float).reshape(-1)
    if off.size != arm.n or not np.all(np.isfinite(off)):
        raise ScenarioError("start_offset", f"needs {arm.n} finite values (one per joint), "
                                            f"got {off.tolist()!r}")
    q0 = np.round(q_d + off, 12)
    if arm.qlim is not None and np.any((q0 < arm.qlim[0]) | (q0 > arm.qlim[1])):
        raise ScenarioError("start_offset", f"puts the start q0 = {q0.tolist()} outside the "
                                            "joint limits")
    return q0


def _place(conf: str, cam: dict[str, Any], arm: Any, q_d: NDArray, layout: NDArray,
           distance: float, tilt: float, spin: float, marker_offset: float) -> NDArray:
    """The target's points (N, 3) in the scenario's x_p convention; for a fixed camera also
    writes the camera's R_c and p_c into ``cam``."""
    R_r, x_r = fkine(q_d, arm)
    turn = rotx(math.radians(tilt)) @ rotz(math.radians(spin))
    plane = np.vstack([layout, np.zeros(layout.shape[1])])
    if conf == "camera_in_hand":
        _, R_c, p_c, _, _ = read_camera({"camera": cam})
        m = np.array([0.0, 0.0, distance])[:, None] + turn @ plane
        return (R_r @ R_c.T @ m + (x_r - R_r @ p_c)[:, None]).T
    R_cb = R_r @ roty(math.pi) @ turn
    centre = x_r + R_r @ np.array([0.0, 0.0, marker_offset])
    cam.update(R_c=R_cb.T.tolist(), p_c=(centre - distance * R_cb[:, 2]).tolist())
    return np.vstack([layout, np.full(layout.shape[1], marker_offset)]).T


def new_input(robot: str | Mapping[str, Any], q_d: Sequence[float], *,
              configuration: str = "camera_in_hand", points: int = 4, size: float = 0.1,
              distance: float | None = None, tilt_deg: float | None = None,
              spin_deg: float | None = None, marker_offset: float = 0.05,
              start_offset: Sequence[float] | None = None,
              camera: Mapping[str, Any] | None = None, estimate: Mapping[str, Any] | None = None,
              name: str | None = None) -> dict[str, Any]:
    """The INPUT form of a new, validated scenario (see the module docstring). ``robot`` is a
    robot name or a ``[robot]`` table; ``camera`` and ``estimate`` change keys of the reference
    scenario's [camera] and [estimate]. Errors name the parameter (``q_d``, ``points``, ...)."""
    if configuration not in CONFIGURATIONS:
        raise ScenarioError("configuration", f"must be one of {', '.join(CONFIGURATIONS)}, "
                                             f"got {configuration!r}")
    ref = tomllib.loads(sc.builtin_toml(REFERENCE[configuration]))
    table = {"name": robot} if isinstance(robot, str) else copy.deepcopy(dict(robot))
    arm, label = read_arm({"robot": table})
    qd = np.asarray(q_d, dtype=float).reshape(-1)
    dflt = DEFAULTS[configuration]
    distance = dflt["distance"] if distance is None else distance
    _check_options(arm, qd, points, size, distance)
    cam = _merge(ref["camera"], camera or {}, "camera")
    if configuration == "fixed_camera" and camera and any(k in camera for k in POSE_KEYS):
        raise ScenarioError("camera", "a fixed camera is placed by the builder: give its "
                                      "intrinsics only, not " + "/".join(POSE_KEYS))
    for k, v in (("tilt_deg", tilt_deg), ("spin_deg", spin_deg), ("marker_offset",
                                                                   marker_offset)):
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v)):
            raise ScenarioError(k, f"must be a finite number, got {v!r}")
    x_p = _place(configuration, cam, arm, qd, target_layout(points, size), distance,
                 dflt["tilt_deg"] if tilt_deg is None else tilt_deg,
                 dflt["spin_deg"] if spin_deg is None else spin_deg, marker_offset)
    d = {"name": name or f"{label}-{configuration}",
         "description": f"{label}, {configuration.replace('_', ' ')}, {points} points, "
                        f"{size:g} m target {distance:g} m from the camera",
         "configuration": configuration, "robot": table, "camera": cam,
         "points": {"x_p": x_p.tolist()},
         "estimate": _merge(ref["estimate"], estimate or {}, "estimate"),
         "start": {"q0": _start(arm, qd, ref, start_offset).tolist()},
         "goal": {"q_d": qd.tolist()},
         "controller": ref["controller"], "integrator": ref["integrator"]}
    sc.from_input(d)   # every check a file gets
    return d
