"""The ``[robot]`` table of a scenario: which arm, its base and tool frames, its joint limits,
and the arm's resolved record (numpy only; the toolboxes and yourdfpy only when named).

Sources, exactly one: ``name`` of a built-in arm (:data:`~vsgen.runtime.model.robots.ARMS`) or
``"rtb:<Model>"`` (a ``roboticstoolbox.models.DH`` class); a ``[robot.dh]`` (standard) or
``[robot.mdh]`` (modified, Craig) table of n-entry lists ``a, d, alpha`` and ``offset``; a
``[robot.chain]`` (``pre``, ``post``: n 4×4 matrices, ``offset``; the resolved form of an arm
with no DH table, see :class:`~vsgen.runtime.model.kinematics.Chain`); ``urdf`` (a path,
relative to the scenario file) with ``base_link`` and ``tip_link``. With a table or a URDF,
``name`` is only a label. ``base`` and ``tool`` (4×4, or ``{xyz = [x, y, z], rpy = [r, p, y]}``
with R = Rz(y)·Ry(p)·Rx(r), radians: the convention of Corke's ``rpy2r`` and of URDF) replace
the model's own; limits are ``qlim`` (2×n) or ``q_min`` and ``q_max`` (n each), default the
model's.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeAlias

import numpy as np
from numpy.typing import NDArray

from vsgen.runtime.model.kinematics import DH, Chain
from vsgen.runtime.model.robots import ARMS
from vsgen.runtime.scenario.fields import ScenarioError, _array, _check_keys, _table

__all__ = ["RTB_PREFIX", "SOURCES", "read_arm", "arm_record", "rpy_to_matrix", "arm_by_name"]

RTB_PREFIX = "rtb:"
SOURCES = ("dh", "mdh", "chain", "urdf")
DEFAULT = "puma560"
Arm: TypeAlias = DH | Chain


def rpy_to_matrix(rpy: Any) -> NDArray[np.float64]:
    """R = Rz(y) Ry(p) Rx(r) for rpy = [r, p, y] (radians; Corke's and URDF's ZYX)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p),
                              math.cos(y), math.sin(y))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _transform(x: Any, field: str) -> NDArray[np.float64]:
    """A rigid 4×4 transform from a matrix or an ``{xyz, rpy}`` table."""
    if isinstance(x, Mapping):
        _check_keys(x, field)
        xyz = _array(x.get("xyz", [0.0] * 3), f"{field}.xyz", (3,), "a list of 3 numbers (m)")
        rpy = _array(x.get("rpy", [0.0] * 3), f"{field}.rpy", (3,),
                     "a list of 3 angles [roll, pitch, yaw] (rad)")
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = rpy_to_matrix(rpy), xyz
        return T
    T = _array(x, field, (4, 4), "a 4x4 list of lists or a table {xyz = [...], rpy = [...]}")
    R = T[:3, :3]
    if not np.allclose(T[3], [0, 0, 0, 1], atol=0) or not np.allclose(
            R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) <= 0:
        raise ScenarioError(field, "must be a rigid transform: last row [0, 0, 0, 1] and a "
                                   "rotation (R^T R = I within 1e-9, det +1) in the upper-left 3x3")
    return np.array(T)


def arm_by_name(name: Any) -> tuple[Arm, str]:
    """A built-in arm or ``rtb:<Model>`` by name; errors name ``robot.name``."""
    if isinstance(name, str) and name.lower().startswith(RTB_PREFIX):
        from vsgen.runtime.model.toolboxes import ToolboxError, dh_from_rtb, rtb_model
        try:
            return dh_from_rtb(rtb_model(name[len(RTB_PREFIX):])), name
        except ToolboxError as e:
            raise ScenarioError("robot.name", str(e)) from None
    if not isinstance(name, str) or name.lower() not in ARMS:
        raise ScenarioError("robot.name", f"unknown robot {name!r}; built-in robots: "
                            f"{', '.join(ARMS)}, or 'rtb:<Model>' (a roboticstoolbox DH model), "
                            "or give a [robot.dh], [robot.mdh] table or a urdf")
    return ARMS[name.lower()], name.lower()


def _dh_table(rob: Mapping[str, Any], key: str) -> DH:
    t = _table(rob, f"robot.{key}")
    for k in ("a", "d", "alpha"):
        if k not in t:
            raise ScenarioError(f"robot.{key}.{k}", "missing (a, d, alpha are required)")
    n = _joint_list(t["a"], f"robot.{key}.a").size
    vals = {k: _joint_list(t[k], f"robot.{key}.{k}", n) for k in ("a", "d", "alpha", "offset")
            if k in t}
    return DH(**vals, modified=key == "mdh")


def _joint_list(x: Any, field: str, n: int = -1) -> NDArray[np.float64]:
    what = f"a list of {n} numbers (one per joint)" if n > 0 else "a list of numbers, one per joint"
    return _array(x, field, (n,), what)


def _chain_table(rob: Mapping[str, Any]) -> Chain:
    t = _table(rob, "robot.chain")
    for k in ("pre", "post", "offset"):
        if k not in t:
            raise ScenarioError(f"robot.chain.{k}", "missing (pre, post, offset are required)")
    off = _joint_list(t["offset"], "robot.chain.offset")
    mats = {}
    for k in ("pre", "post"):
        A = _array(t[k], f"robot.chain.{k}", (off.size, 4, 4),
                   f"{off.size} 4x4 matrices (one per joint)")
        mats[k] = np.array([_transform(A[j].tolist(), f"robot.chain.{k}.{j}")
                            for j in range(off.size)])
    return Chain(pre=mats["pre"], post=mats["post"], offset=off)


def _urdf(rob: Mapping[str, Any], base_dir: Path | None) -> tuple[Chain, str]:
    from vsgen.runtime.model.urdf import URDFError, chain_from_urdf
    path = rob["urdf"]
    if not isinstance(path, str) or not path:
        raise ScenarioError("robot.urdf", f"must be a path to a URDF file, got {path!r}")
    for k in ("base_link", "tip_link"):
        if not isinstance(rob.get(k), str):
            raise ScenarioError(f"robot.{k}", f"missing or not a link name (a urdf needs "
                                              f"base_link and tip_link), got {rob.get(k)!r}")
    full = Path(path) if base_dir is None or Path(path).is_absolute() else base_dir / path
    if not full.is_file():
        raise ScenarioError("robot.urdf", f"no such file {str(full)!r} (a relative path is "
                                          "taken from the scenario file's folder)")
    try:
        return chain_from_urdf(full, rob["base_link"], rob["tip_link"]), Path(path).stem
    except URDFError as e:
        raise ScenarioError("robot.urdf", str(e)) from None


def _source(rob: Mapping[str, Any], base_dir: Path | None) -> tuple[Arm, str]:
    given = [k for k in SOURCES if k in rob]
    if len(given) > 1:
        raise ScenarioError(f"robot.{given[1]}", f"give one of {', '.join(SOURCES)} (or a "
                            f"name), not both {given[0]} and {given[1]}")
    for k in ("base_link", "tip_link"):
        if k in rob and given != ["urdf"]:
            raise ScenarioError(f"robot.{k}", "only goes with robot.urdf")
    label = rob.get("name")
    if given and label is not None and not isinstance(label, str):
        raise ScenarioError("robot.name", f"must be a string, got {label!r}")
    if not given:
        return arm_by_name(rob.get("name", DEFAULT))
    if given[0] in ("dh", "mdh"):
        return _dh_table(rob, given[0]), label or "custom"
    if given[0] == "chain":
        return _chain_table(rob), label or "custom"
    arm, stem = _urdf(rob, base_dir)
    return arm, label or stem


def _frames(arm: Arm, rob: Mapping[str, Any]) -> Arm:
    base = _transform(rob["base"], "robot.base") if "base" in rob else None
    tool = _transform(rob["tool"], "robot.tool") if "tool" in rob else None
    if base is None and tool is None:
        return arm
    if isinstance(arm, DH):
        return dataclasses.replace(arm, base=arm.base if base is None else base,
                                   tool=arm.tool if tool is None else tool)
    pre, post = np.array(arm.pre), np.array(arm.post)
    if base is not None:
        pre[0] = base @ pre[0]
    if tool is not None:
        post[-1] = post[-1] @ tool
    return dataclasses.replace(arm, pre=pre, post=post)


def _limits(arm: Arm, rob: Mapping[str, Any]) -> Arm:
    n = arm.n
    if "qlim" in rob:
        if "q_min" in rob or "q_max" in rob:
            raise ScenarioError("robot.qlim", "give either qlim or q_min/q_max, not both")
        lim = _array(rob["qlim"], "robot.qlim", (2, n),
                     f"a 2x{n} list of lists [[lower...], [upper...]] (rad)")
        field = "robot.qlim"
    elif "q_min" in rob or "q_max" in rob:
        given = {k: _joint_list(rob[k], f"robot.{k}", n) for k in ("q_min", "q_max") if k in rob}
        for k in ("q_min", "q_max"):
            if k not in given:
                raise ScenarioError(f"robot.{k}", "missing (q_min and q_max go together)")
        lim = np.array([given["q_min"], given["q_max"]])
        field = "robot.q_max"
    else:
        return arm
    bad = np.flatnonzero(lim[0] >= lim[1])
    if bad.size:
        j = int(bad[0])
        raise ScenarioError(field, f"joint {j + 1}: the lower limit {float(lim[0, j])!r} must be below "
                                   f"the upper {float(lim[1, j])!r}")
    return dataclasses.replace(arm, qlim=lim)


def read_arm(d: Mapping[str, Any], base_dir: Path | None = None) -> tuple[Arm, str]:
    """The arm and its label from the ``[robot]`` table of an INPUT-form scenario ``d``."""
    rob = _table(d, "robot", required=False) or {"name": DEFAULT}
    arm, label = _source(rob, base_dir)
    try:
        return _limits(_frames(arm, rob), rob), label
    except ScenarioError:
        raise
    except ValueError as e:  # the model's own checks (e.g. an arm refused by DH or Chain)
        raise ScenarioError("robot", str(e)) from None


def arm_record(arm: Arm, label: str) -> dict[str, Any]:
    """The RESOLVED ``robot`` table: a ``dh``/``mdh`` table with ``base``/``tool`` 4×4, or a
    ``chain`` (pre, post, offset; base and tool folded in), and the model's limits as ``qlim``
    (enforced limits are ``q_min``/``q_max``, written by the sensing model).
    ``read_arm`` of it rebuilds an equal arm."""
    out: dict[str, Any] = {"name": label}
    if isinstance(arm, DH):
        out["mdh" if arm.modified else "dh"] = {k: getattr(arm, k).tolist()
                                                for k in ("a", "d", "alpha", "offset")}
        out["base"], out["tool"] = arm.base.tolist(), arm.tool.tolist()
    else:
        out["chain"] = {"pre": arm.pre.tolist(), "post": arm.post.tolist(),
                        "offset": arm.offset.tolist()}
    if arm.qlim is not None:
        out["qlim"] = arm.qlim.tolist()
    return out
