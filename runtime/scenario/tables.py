"""Readers of a scenario's geometric tables: ``[camera]``, ``[estimate]``, ``[points]``,
``[start]`` and ``[goal]``. Each takes the INPUT-form dict, names the dotted field it reads when
the value is not allowed, and returns read-only numpy arrays (the table keys are documented in
:mod:`vsgen.runtime.scenario.scenario`)."""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsgen.runtime.model.camera import A_bar as make_A_bar
from vsgen.runtime.model.camera import mbar, project, rotation
from vsgen.runtime.model.kinematics import DH, Chain, fkine
from vsgen.runtime.scenario.fields import (
    ScenarioError,
    _array,
    _num,
    _points,
    _pos_int,
    _ro,
    _rot,
    _table,
    _vec,
)

Array = NDArray[np.float64]
GOAL_TOL_PX = 1e-6   # goal.p_d given with goal.q_d must be their projection to this


def read_camera(d: Mapping[str, Any]) -> tuple[Array, Array, Array, int, int]:
    """The true camera: (Ā, R_c, p_c, width, height) from ``[camera]``."""
    c = _table(d, "camera")
    if "A_bar" in c:
        A = _array(c["A_bar"], "camera.A_bar", (2, 3), "a 2x3 list of lists")
        for (i, j), nm in (((0, 0), "A_bar[0][0] (f*k_u)"), ((1, 1), "A_bar[1][1]")):
            if not A[i, j] > 0:
                raise ScenarioError("camera.A_bar", f"{nm} must be positive, got {A[i, j]!r}")
    else:
        vals = {}
        for k in ("fku", "fkv", "u0", "v0"):
            if k not in c:
                raise ScenarioError(f"camera.{k}", "missing (give fku, fkv, u0, v0 or A_bar)")
            vals[k] = _num(c[k], f"camera.{k}", ">0" if k.startswith("fk") else "")
        phi = _num(c.get("phi_deg", 90.0), "camera.phi_deg")
        if not 0.0 < phi < 180.0:
            raise ScenarioError("camera.phi_deg", f"must be in (0, 180) degrees, got {phi!r}")
        A = _ro(make_A_bar(phi=math.radians(phi), **vals))
    w = _pos_int(c.get("width"), "camera.width")
    h = _pos_int(c.get("height"), "camera.height")
    if "R_c" in c:
        R = _rot(c["R_c"], "camera.R_c")
    elif "R_c_axis" in c or "R_c_angle_deg" in c:
        R = axis_angle(c, "camera", np.eye(3))
    else:
        raise ScenarioError("camera.R_c", "missing (give R_c or R_c_axis + R_c_angle_deg)")
    if "p_c" not in c:
        raise ScenarioError("camera.p_c", "missing")
    return A, R, _vec(c["p_c"], "camera.p_c", 3), w, h


def axis_angle(t: Mapping[str, Any], path: str, R0: Array, required: bool = True) -> Array:
    """R0·Rot(R_c_axis, R_c_angle_deg) from the table at ``path`` (R0 when optional and absent)."""
    if "R_c_angle_deg" not in t and not required:
        return _ro(R0)
    for k in ("R_c_axis", "R_c_angle_deg"):
        if k not in t:
            raise ScenarioError(f"{path}.{k}", "missing (R_c_axis and R_c_angle_deg go together)")
    axis = _vec(t["R_c_axis"], f"{path}.R_c_axis", 3)
    if not np.linalg.norm(axis) > 0:
        raise ScenarioError(f"{path}.R_c_axis", "must be a nonzero 3-vector")
    ang = _num(t["R_c_angle_deg"], f"{path}.R_c_angle_deg")
    return _ro(R0 @ rotation(axis, math.radians(ang)))


def read_points(d: Mapping[str, Any]) -> Array:
    """The true feature points x_p (3, N) from ``[points]``, distinct."""
    X = _points(_table(d, "points").get("x_p"), "points.x_p")
    check_distinct(X, "points.x_p")
    return X


def read_estimate(d: Mapping[str, Any], A: Array, R_c: Array, p_c: Array,
                  X: Array) -> tuple[Array, Array, Array, Array]:
    """The estimate (Â, R̂_c, p̂_c, x̂_p) from ``[estimate]``, relative to the truth."""
    e = _table(d, "estimate", required=False)
    if "A_bar" in e:
        Ah = _array(e["A_bar"], "estimate.A_bar", (2, 3), "a 2x3 list of lists")
    else:
        su = _num(e.get("fku_scale", 1.0), "estimate.fku_scale", ">0")
        sv = _num(e.get("fkv_scale", 1.0), "estimate.fkv_scale", ">0")
        du = _num(e.get("u0_offset", 0.0), "estimate.u0_offset")
        dv = _num(e.get("v0_offset", 0.0), "estimate.v0_offset")
        Ah = _ro(np.column_stack([np.diag([su, sv]) @ A[:, :2], A[:, 2] + [du, dv]]))
    if "R_c" in e:
        Rh = _rot(e["R_c"], "estimate.R_c")
    else:
        Rh = axis_angle(e, "estimate", R_c, required="R_c_axis" in e)
    ph = _vec(e["p_c"], "estimate.p_c", 3) if "p_c" in e else \
        _ro(p_c + _vec(e.get("p_c_offset", [0.0] * 3), "estimate.p_c_offset", 3))
    if "x_p" in e:
        Xh = _points(e["x_p"], "estimate.x_p", X.shape[1])
    else:
        off = _vec(e.get("x_p_offset", [0.0] * 3), "estimate.x_p_offset", 3)
        noise = _num(e.get("x_p_noise", 0.0), "estimate.x_p_noise", ">=0")
        seed = _pos_int(e.get("seed", 0), "estimate.seed", 0)
        U = np.random.default_rng(seed).uniform(-noise, noise, size=(X.shape[1], 3))
        Xh = _ro(X + off[:, None] + U.T)
    return Ah, Rh, ph, Xh


def read_goal(d: Mapping[str, Any], conf: str, arm: DH | Chain, A: Array, R_c: Array,
              p_c: Array, X: Array) -> tuple[Array | None, Array]:
    """(q_d or None, p_d) from ``[goal]``: with q_d, p_d is the true projection there."""
    g = _table(d, "goal")
    q_d = read_joints(g["q_d"], "goal.q_d", arm.n) if "q_d" in g else None
    if q_d is None:
        if "p_d" not in g:
            raise ScenarioError("goal", "missing goal: give q_d or p_d")
        return None, _vec(g["p_d"], "goal.p_d", 2 * X.shape[1])
    R_rd, x_rd = fkine(q_d, arm)
    z = mbar(conf, R_c, p_c, X, R_rd, x_rd)[2]
    if np.any(z <= 0):
        i = int(np.argmax(z <= 0))
        raise ScenarioError("goal", f"true feature point {i + 1} is behind the camera at "
                                    f"q_d (z = {z[i]:.4g} m)")
    p_d = _ro(project(conf, A, R_c, p_c, X, R_rd, x_rd)[0])
    if "p_d" in g:
        given = _vec(g["p_d"], "goal.p_d", 2 * X.shape[1])
        if not np.allclose(given, p_d, rtol=0, atol=GOAL_TOL_PX):
            raise ScenarioError("goal.p_d", "disagrees with the projection at goal.q_d "
                                f"(max difference {np.max(np.abs(given - p_d)):.3g} px)")
    return q_d, p_d


def check_distinct(X: Array, field: str) -> None:
    """Refuse two feature points at the same place (their rows of the interaction matrix are
    equal, so the point set carries less information than its size says)."""
    scale = max(float(np.max(np.abs(X))), 1.0)
    for i in range(X.shape[1]):
        for j in range(i + 1, X.shape[1]):
            if float(np.linalg.norm(X[:, i] - X[:, j])) <= 1e-9 * scale:
                raise ScenarioError(field, f"points {i + 1} and {j + 1} are the same point "
                                    f"{X[:, i].tolist()}: feature points must be distinct")


def read_joints(x: Any, field: str, n: int) -> Array:
    """A joint vector of n numbers (``start.q0``, ``goal.q_d``)."""
    if x is None:
        raise ScenarioError(field, "missing")
    if not (isinstance(x, list) and len(x) == n):
        raise ScenarioError(field, f"must be a list of {n} numbers (one per joint of the "
                                   f"robot), got {x!r}")
    return _vec(x, field, n)
