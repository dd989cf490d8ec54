"""The input schema of a scenario file and its typed field readers: every reader names the
dotted field it reads and what is allowed, so that a bad input fails before any run."""
from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsgen.errors import FieldError
from vsgen.runtime.laws.options import LAW_FIELDS
from vsgen.runtime.laws.registry import DEFAULT_LAW
from vsgen.runtime.model.camera import is_rotation

ROT_TOL = 1e-6

_KEYS: dict[str, tuple[str, ...]] = {
    "": ("name", "description", "configuration", "robot", "camera", "points", "estimate",
         "start", "goal", "controller", "integrator", "sensing", "monitors"),
    "robot": ("name", "dh", "mdh", "chain", "urdf", "base_link", "tip_link", "base", "tool",
              "qlim", "q_min", "q_max", "qd_max", "joint_noise_rad"),
    "robot.dh": ("a", "d", "alpha", "offset"),
    "robot.mdh": ("a", "d", "alpha", "offset"),
    "robot.chain": ("pre", "post", "offset"),
    "robot.base": ("xyz", "rpy"),
    "robot.tool": ("xyz", "rpy"),
    "camera": ("fku", "fkv", "u0", "v0", "phi_deg", "A_bar", "width", "height", "R_c",
               "R_c_axis", "R_c_angle_deg", "p_c",
               "rate_hz", "latency_s", "noise_px", "quantization_px", "distortion"),
    "points": ("x_p",),
    "estimate": ("fku_scale", "fkv_scale", "u0_offset", "v0_offset", "A_bar", "R_c_axis",
                 "R_c_angle_deg", "R_c", "p_c_offset", "p_c", "x_p_offset", "x_p_noise", "seed",
                 "x_p"),
    "start": ("q0",),
    "goal": ("q_d", "p_d"),
    "controller": ("law", "k", "alpha", "epsilon", "gamma0", "gamma0_target", "u_max",
                   "ibvs_gain", "sign_guard", *LAW_FIELDS),   # the laws' own: laws/options.py
    "integrator": ("method", "dt", "T"),
    "sensing": ("seed",),
    "monitors": ("on_fov_exit",),
}
# mutually exclusive groups of keys inside a table
_ALTERNATIVES: dict[str, list[tuple[tuple[str, ...], ...]]] = {
    "robot": [(("name",), ("dh",), ("mdh",), ("chain",), ("urdf", "base_link", "tip_link")),
              (("qlim",), ("q_min", "q_max"))],
    "camera": [(("fku", "fkv", "u0", "v0", "phi_deg"), ("A_bar",)),
               (("R_c",), ("R_c_axis", "R_c_angle_deg"))],
    "estimate": [(("fku_scale", "fkv_scale", "u0_offset", "v0_offset"), ("A_bar",)),
                 (("R_c_axis", "R_c_angle_deg"), ("R_c",)),
                 (("p_c_offset",), ("p_c",)),
                 (("x_p_offset", "x_p_noise", "seed"), ("x_p",))],
    "goal": [(("q_d",), ("p_d",))],
}
_CONTROLLER_DEFAULTS: dict[str, Any] = dict(
    law=DEFAULT_LAW, k=1e-4, alpha="auto", epsilon=0.05, gamma0="group", gamma0_target=0.1,
    u_max="none", ibvs_gain=1.0, sign_guard=True)
_INTEGRATOR_DEFAULTS: dict[str, Any] = dict(method="rk4", dt=1e-3, T=10.0)


class ScenarioError(FieldError):
    """Invalid scenario; ``field`` is the dotted name of the offending input field."""

    kind = "scenario field"


# ---------------------------------------------------------------- typed field readers
def _plain(x: Any, path: str = "") -> Any:
    """Numpy values and tuples to plain Python (so overrides may pass numpy); an integer too
    large for a float is refused here, naming its field."""
    if isinstance(x, np.ndarray):
        return _plain(x.tolist(), path)
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Mapping):
        return {str(k): _plain(v, f"{path}.{k}".strip(".")) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v, path) for v in x]
    if isinstance(x, int) and not isinstance(x, bool) and abs(x) > 1e300:
        raise ScenarioError(path or "file", f"the integer {str(x)[:12]}... is too large "
                                            "(beyond the floating-point range)")
    return x


def _is_num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _num(x: Any, field: str, cond: str = "", allow: tuple[str, ...] = ()) -> float | str:
    """A finite number; ``cond`` in {"", ">0", ">=0"}; strings in ``allow`` pass through."""
    if isinstance(x, str) and x in allow:
        return x
    what = {"": "a finite number", ">0": "a positive number", ">=0": "a number >= 0"}[cond]
    if allow:
        what += " or " + " or ".join(repr(a) for a in allow)
    if not _is_num(x) or not math.isfinite(x) or (cond == ">0" and not x > 0) \
            or (cond == ">=0" and not x >= 0):
        raise ScenarioError(field, f"must be {what}, got {x!r}")
    return float(x)


def _pos_int(x: Any, field: str, minimum: int = 1) -> int:
    if isinstance(x, bool) or not isinstance(x, int) or x < minimum:
        raise ScenarioError(field, f"must be an integer >= {minimum}, got {x!r}")
    return x


def _array(x: Any, field: str, shape: tuple[int, ...], what: str) -> NDArray[np.float64]:
    """A finite float array of the given shape (-1 = any length >= 1)."""
    ok = isinstance(x, list)
    if ok:
        try:
            a = np.array(x, dtype=float)
        except (TypeError, ValueError):
            ok = False
        else:
            flat = np.array(x, dtype=object).reshape(-1) if a.ndim == len(shape) else []
            ok = (a.ndim == len(shape) and all(s in (-1, t) for s, t in zip(shape, a.shape, strict=False))
                  and all(_is_num(v) for v in flat) and a.size > 0)
    if not ok:
        raise ScenarioError(field, f"must be {what}, got {x!r}")
    if not np.all(np.isfinite(a)):
        raise ScenarioError(field, f"all entries must be finite, got {x!r}")
    a.setflags(write=False)
    return a


def _vec(x: Any, field: str, n: int) -> NDArray[np.float64]:
    return _array(x, field, (n,), f"a list of {n} numbers")


def _rot(x: Any, field: str) -> NDArray[np.float64]:
    R = _array(x, field, (3, 3), "a 3x3 list of lists (rotation matrix)")
    if not is_rotation(R, ROT_TOL):
        err = np.max(np.abs(R.T @ R - np.eye(3)))
        raise ScenarioError(field, f"must be a rotation matrix (R^T R = I and det R = +1 within "
                                   f"{ROT_TOL:g}); |R^T R - I|max = {err:.3g}, "
                                   f"det = {np.linalg.det(R):.6g}")
    return R


def _choice(x: Any, field: str, allowed: tuple[str, ...]) -> str:
    if not isinstance(x, str) or x not in allowed:
        raise ScenarioError(field, f"must be one of {', '.join(map(repr, allowed))}, got {x!r}")
    return x


def _table(d: Mapping[str, Any], key: str, required: bool = True) -> dict[str, Any]:
    """Sub-table ``key`` of ``d`` with its keys checked against the schema."""
    path = key
    val = d.get(key.rsplit(".", 1)[-1])
    if val is None:
        if required:
            raise ScenarioError(path, f"missing table [{path}]")
        val = {}
    if not isinstance(val, Mapping):
        raise ScenarioError(path, f"must be a table, got {val!r}")
    _check_keys(val, path)
    for alts in _ALTERNATIVES.get(path, []):
        present = [g for g in alts if any(k in val for k in g)]
        if len(present) > 1 and path not in ("robot", "goal"):
            raise ScenarioError(f"{path}.{present[1][0]}", "give either "
                                + " or ".join("/".join(g) for g in alts) + ", not both")
    return dict(val)


def _unknown(key: str, path: str) -> str:
    allowed = _KEYS[path]
    near = difflib.get_close_matches(key, allowed, n=1)
    hint = f" (did you mean '{near[0]}'?)" if near else ""
    where = f"[{path}]" if path else "the top level"
    return f"unknown key {key!r}{hint}; allowed keys in {where}: {', '.join(allowed)}"


def _check_keys(d: Mapping[str, Any], path: str) -> None:
    for k in d:
        if k not in _KEYS[path]:
            raise ScenarioError(f"{path}.{k}" if path else k, _unknown(k, path))


def _points(x: Any, field: str, n: int = -1) -> NDArray[np.float64]:
    what = f"a list of {n if n > 0 else 'N >= 4'} points [x, y, z]"
    P = _array(x, field, (n, 3), what)
    if P.shape[0] < 4:
        raise ScenarioError(field, f"needs at least 4 points, got {P.shape[0]}")
    out = np.ascontiguousarray(P.T)
    out.setflags(write=False)
    return out


def _ro(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a
