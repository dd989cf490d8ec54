"""Scenario files: loading, validation, resolved form and dotted-name overrides (numpy only).

A scenario is written in the INPUT form (TOML, the shipped ``builtin/S1.toml`` is a full
example) and resolved into a :class:`Scenario` with every matrix explicit. Units: metres,
radians, pixels; keys ending in ``_deg`` are degrees. Point lists are rows ``[x, y, z]`` (one a
point) in the files and ``(3, N)`` arrays in :class:`Scenario`.

Tables and keys (``*`` = required; alternatives are separated by ``|``):

* top level: ``name*``, ``description`` (default ``""``), ``configuration*``
  (``"camera_in_hand"`` | ``"fixed_camera"``, see :mod:`vsgen.runtime.model.camera`).
* ``[robot]`` (default ``name = "puma560"``): ``name`` of a built-in robot ("puma560" | "ur5" |
  "panda") or ``"rtb:<Model>"`` | a ``[robot.dh]`` or ``[robot.mdh]`` table of n-entry lists
  ``a, d, alpha`` and optional ``offset`` (default zeros) | ``[robot.chain]`` | ``urdf`` +
  ``base_link`` + ``tip_link``; optional ``base``, ``tool`` and limits ``qlim`` | ``q_min`` +
  ``q_max`` (see :mod:`vsgen.runtime.scenario.arm`). With a table ``name`` is only a label
  (default ``"custom"``). Every joint list (``q0``, ``q_d``) has one entry per joint.
* ``[camera]*`` (true camera): ``fku, fkv, u0, v0`` and ``phi_deg`` (default 90) | ``A_bar``
  (2×3); ``width, height`` (positive ints); ``R_c`` (3×3) | ``R_c_axis`` + ``R_c_angle_deg``;
  ``p_c`` (3).
* ``[points]*``: ``x_p``, N >= 4 rows ``[x, y, z]``.
* ``[estimate]`` (every missing key means "no error" in that quantity):
  ``fku_scale, fkv_scale`` (default 1), ``u0_offset, v0_offset`` (default 0) | ``A_bar``;
  ``R_c_axis`` + ``R_c_angle_deg`` (R̂_c = R_c·Rot(axis/|axis|, angle); default angle 0) | ``R_c``;
  ``p_c_offset`` (default 0) | ``p_c``; ``x_p_offset`` (default 0), ``x_p_noise`` (default 0),
  ``seed`` (default 0) | ``x_p``. With scales Â = diag(fku_scale, fkv_scale)·Ā[:, :2] next to
  Ā[:, 2] + [u0_offset, v0_offset]; x̂_p = x_p + x_p_offset + noise, the noise drawn as
  ``default_rng(seed).uniform(-x_p_noise, x_p_noise, size=(N, 3))`` (rows are points).
* ``[start]*``: ``q0`` (n). ``[goal]*``: ``q_d`` (n) | ``p_d`` (2N) | both (they must agree to
  1e-6 px); with ``q_d``, ``p_d`` is the true projection at ``q_d``.
* ``[controller]``: ``law`` (a registered law, :func:`vsgen.runtime.laws.names`: "adaptive" |
  "ibvs_true" | "ibvs_wrong" | "transpose_frozen", default "adaptive"), ``k`` (1e-4), ``alpha``
  (> 0 or "auto", default "auto"), ``epsilon`` (0.05), ``gamma0`` ("group" or gamma > 0,
  default "group"), ``gamma0_target`` (0.1), ``u_max`` (> 0, or "none" for no limit, the
  default; 0 is refused), ``ibvs_gain`` (1.0), ``sign_guard`` (true).
* ``[integrator]``: ``method`` ("rk4" | "euler", default "rk4"), ``dt`` (1e-3), ``T`` (10.0).

The RESOLVED form (:meth:`Scenario.to_dict`, ``.json`` files) stores the truth and the estimate as
explicit ``A_bar, R_c, p_c, x_p``. :func:`with_overrides` edits the INPUT form by dotted names
(``"controller.k"``, ``"estimate.R_c_angle_deg"``, ``"start.q0.3"``; a value of None deletes the
key; setting one alternative drops the other) and re-validates everything. Errors always name
fields by their INPUT-form dotted names (a resolved dict is first converted: ``truth.A_bar/R_c/p_c``
-> ``camera.*``, ``truth.x_p`` -> ``points.x_p``, ``q0`` -> ``start.q0``, ``q_d/p_d`` -> ``goal.*``).
"""
from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from dataclasses import field as dc_field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsgen.runtime.laws.options import validate as validate_law_fields
from vsgen.runtime.model.camera import CONFIGURATIONS, mbar, project, rotation
from vsgen.runtime.model.camera import A_bar as make_A_bar
from vsgen.runtime.model.kinematics import DH, Chain, fkine
from vsgen.runtime.scenario.arm import arm_record, read_arm
from vsgen.runtime.scenario.fields import (  # noqa: F401  (ScenarioError is part of this module's API)
    _ALTERNATIVES,
    _CONTROLLER_DEFAULTS,
    _INTEGRATOR_DEFAULTS,
    _KEYS,
    ROT_TOL,
    ScenarioError,
    _array,
    _check_keys,
    _choice,
    _is_num,
    _num,
    _plain,
    _points,
    _pos_int,
    _ro,
    _rot,
    _table,
    _unknown,
    _vec,
)
from vsgen.runtime.scenario.sensing import SensingSettings, check_start_within_limits, parse_sensing

__all__ = ["ScenarioError", "ControllerSettings", "IntegratorSettings", "Scenario", "BUILTIN",
           "METHODS", "from_input", "check_start"]

BUILTIN = ("S1", "S2", "S1_ROT45", "S1_ROT90", "S1_ROT180", "S1_TZ", "S1_GENERAL", "S1_CAMERA",
           "S2_CAMERA")
METHODS = ("rk4", "euler")
UNLIMITED = "none"   # controller.u_max: no limit on |u|


def __getattr__(name: str) -> Any:
    """``LAWS``: the registered control laws (looked up when asked: the laws import this module)."""
    if name == "LAWS":
        from vsgen.runtime.laws import names  # noqa: PLC0415
        return names()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _law(x: Any) -> str:
    from vsgen.runtime.laws import names  # noqa: PLC0415 (see __getattr__)
    return str(_choice(x, "controller.law", names()))


def _u_max(x: Any) -> float | None:
    """A positive limit, or "none" (no limit). 0 is refused: it once meant "no limit"."""
    if isinstance(x, str) and x == UNLIMITED:
        return None
    if _is_num(x) and x == 0:
        raise ScenarioError("controller.u_max", 'must be a positive number or "none" (no '
                            'limit), got 0; write u_max = "none" for no limit')
    return float(_num(x, "controller.u_max", ">0", (UNLIMITED,)))
# ---------------------------------------------------------------- the resolved scenario
@dataclass(frozen=True)
class ControllerSettings:
    """Controller parameters (see the module docstring for meanings and defaults)."""
    law: str
    k: float
    alpha: float | str
    epsilon: float
    gamma0: float | str
    gamma0_target: float
    u_max: float | None   # None: no limit ("none" in files)
    ibvs_gain: float
    sign_guard: bool
    options: dict[str, Any] = dc_field(default_factory=dict)   # laws/options.py fields given


@dataclass(frozen=True)
class IntegratorSettings:
    """Fixed-step integration: ``method`` ("rk4" | "euler"), step ``dt`` and horizon ``T`` (s)."""
    method: str
    dt: float
    T: float


@dataclass(frozen=True, eq=False)
class Scenario:
    """A fully resolved, validated scenario (arrays are read-only)."""
    name: str
    description: str
    configuration: str
    arm: DH | Chain
    robot_name: str
    A_bar: NDArray[np.float64]
    R_c: NDArray[np.float64]
    p_c: NDArray[np.float64]
    x_p: NDArray[np.float64]
    width: int
    height: int
    A_bar_hat: NDArray[np.float64]
    R_c_hat: NDArray[np.float64]
    p_c_hat: NDArray[np.float64]
    x_p_hat: NDArray[np.float64]
    q0: NDArray[np.float64]
    q_d: NDArray[np.float64] | None
    p_d: NDArray[np.float64]
    controller: ControllerSettings
    integrator: IntegratorSettings
    inputs: dict[str, Any]  # the INPUT form it was built from (not compared)
    sensing: SensingSettings = SensingSettings()  # the camera and arm model (ideal by default)

    @property
    def dh(self) -> DH | Chain:
        """The arm (the older name of :attr:`arm`)."""
        return self.arm

    @property
    def n_joints(self) -> int:
        """Number of joints n."""
        return self.arm.n

    @property
    def n_points(self) -> int:
        """Number of feature points N."""
        return int(self.x_p.shape[1])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Scenario):
            return NotImplemented
        for f in fields(self):
            if f.name == "inputs":
                continue
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)
                        and np.array_equal(a, b)):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None  # type: ignore[assignment]

    def _robot_record(self) -> dict[str, Any]:
        rob = arm_record(self.arm, self.robot_name)
        if self.sensing.q_min is not None or self.sensing.q_max is not None:
            rob.pop("qlim", None)   # enforced limits: q_min/q_max, in the sensing tables
        return rob

    def to_dict(self) -> dict[str, Any]:
        """The RESOLVED form: JSON-serialisable, explicit matrices, x_p as N rows."""
        return {
            "name": self.name, "description": self.description,
            "configuration": self.configuration,
            "robot": self._robot_record(),
            "camera": {"width": self.width, "height": self.height},
            "truth": {"A_bar": self.A_bar.tolist(), "R_c": self.R_c.tolist(),
                      "p_c": self.p_c.tolist(), "x_p": self.x_p.T.tolist()},
            "estimate": {"A_bar": self.A_bar_hat.tolist(), "R_c": self.R_c_hat.tolist(),
                         "p_c": self.p_c_hat.tolist(), "x_p": self.x_p_hat.T.tolist()},
            "q0": self.q0.tolist(),
            "q_d": None if self.q_d is None else self.q_d.tolist(),
            "p_d": self.p_d.tolist(),
            "controller": {**{f.name: _resolved(getattr(self.controller, f.name))
                              for f in fields(self.controller) if f.name != "options"},
                           **self.controller.options},
            "integrator": {f.name: getattr(self.integrator, f.name)
                           for f in fields(self.integrator)},
            **({"sensing": self.sensing.to_input()} if self.sensing.active else {}),
        }


def _resolved(value: Any) -> Any:
    return UNLIMITED if value is None else value


# ---------------------------------------------------------------- input form -> Scenario
def _camera(d: Mapping[str, Any]) -> tuple[NDArray, NDArray, NDArray, int, int]:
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
        R = _axis_angle(c, "camera", np.eye(3))
    else:
        raise ScenarioError("camera.R_c", "missing (give R_c or R_c_axis + R_c_angle_deg)")
    if "p_c" not in c:
        raise ScenarioError("camera.p_c", "missing")
    return A, R, _vec(c["p_c"], "camera.p_c", 3), w, h


def _axis_angle(t: Mapping[str, Any], path: str, R0: NDArray, required: bool = True) -> NDArray:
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


def _estimate(d: Mapping[str, Any], A: NDArray, R: NDArray, p: NDArray, X: NDArray):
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
        Rh = _axis_angle(e, "estimate", R, required="R_c_axis" in e)
    ph = _vec(e["p_c"], "estimate.p_c", 3) if "p_c" in e else \
        _ro(p + _vec(e.get("p_c_offset", [0.0] * 3), "estimate.p_c_offset", 3))
    if "x_p" in e:
        Xh = _points(e["x_p"], "estimate.x_p", X.shape[1])
    else:
        off = _vec(e.get("x_p_offset", [0.0] * 3), "estimate.x_p_offset", 3)
        noise = _num(e.get("x_p_noise", 0.0), "estimate.x_p_noise", ">=0")
        seed = _pos_int(e.get("seed", 0), "estimate.seed", 0)
        U = np.random.default_rng(seed).uniform(-noise, noise, size=(X.shape[1], 3))
        Xh = _ro(X + off[:, None] + U.T)
    return Ah, Rh, ph, Xh


def _settings(d: Mapping[str, Any]) -> tuple[ControllerSettings, IntegratorSettings]:
    c = {**_CONTROLLER_DEFAULTS, **_table(d, "controller", required=False)}
    f = "controller."
    sg = c["sign_guard"]
    if not isinstance(sg, bool):
        raise ScenarioError(f + "sign_guard", f"must be true or false, got {sg!r}")
    ctl = ControllerSettings(
        law=_law(c["law"]), k=_num(c["k"], f + "k", ">0"),
        alpha=_num(c["alpha"], f + "alpha", ">0", ("auto",)),
        epsilon=_num(c["epsilon"], f + "epsilon", ">0"),
        gamma0=_num(c["gamma0"], f + "gamma0", ">0", ("group",)),
        gamma0_target=_num(c["gamma0_target"], f + "gamma0_target", ">0"),
        u_max=_u_max(c["u_max"]),
        ibvs_gain=_num(c["ibvs_gain"], f + "ibvs_gain", ">0"), sign_guard=sg)
    i = {**_INTEGRATOR_DEFAULTS, **_table(d, "integrator", required=False)}
    integ = IntegratorSettings(method=_choice(i["method"], "integrator.method", METHODS),
                               dt=_num(i["dt"], "integrator.dt", ">0"),
                               T=_num(i["T"], "integrator.T", ">0"))
    if integ.dt > integ.T:
        raise ScenarioError("integrator.dt", f"must not exceed T = {integ.T}, got {integ.dt}")
    return replace(ctl, options=validate_law_fields(c, integ.T)), integ


def from_input(d: Mapping[str, Any], check: bool = True,
               base_dir: Path | None = None) -> Scenario:
    """Validate an INPUT-form dict (parsed TOML) and resolve it; ``check`` runs check_start;
    ``base_dir`` is the folder relative file names (``robot.urdf``) are taken from."""
    d = _plain(d)
    if not isinstance(d, dict):
        raise ScenarioError("file", f"a scenario must be a table, got {type(d).__name__}")
    _check_keys(d, "")
    rob = d.get("robot")
    if base_dir is not None and isinstance(rob, dict) and isinstance(rob.get("urdf"), str) \
            and rob["urdf"] and not Path(rob["urdf"]).is_absolute():
        rob["urdf"] = str(Path(base_dir) / rob["urdf"])   # inputs stay valid anywhere
    for k in ("name", "configuration"):
        if k not in d:
            raise ScenarioError(k, "missing")
    for k in ("name", "description"):
        if not isinstance(d.get(k, ""), str):
            raise ScenarioError(k, f"must be a string, got {d[k]!r}")
    conf = _choice(d["configuration"], "configuration", CONFIGURATIONS)
    dh, robot_name = read_arm(d, base_dir)
    A, R, p, w, h = _camera(d)
    X = _points(_table(d, "points").get("x_p"), "points.x_p")
    _distinct(X, "points.x_p")
    Ah, Rh, ph, Xh = _estimate(d, A, R, p, X)
    q0 = _joints(_table(d, "start").get("q0"), "start.q0", dh.n)
    g = _table(d, "goal")
    q_d = _joints(g["q_d"], "goal.q_d", dh.n) if "q_d" in g else None
    if q_d is None and "p_d" not in g:
        raise ScenarioError("goal", "missing goal: give q_d or p_d")
    if q_d is not None:
        R_rd, x_rd = fkine(q_d, dh)
        z = mbar(conf, R, p, X, R_rd, x_rd)[2]
        if np.any(z <= 0):
            i = int(np.argmax(z <= 0))
            raise ScenarioError("goal", f"true feature point {i + 1} is behind the camera at "
                                        f"q_d (z = {z[i]:.4g} m)")
        p_d = _ro(project(conf, A, R, p, X, R_rd, x_rd)[0])
        if "p_d" in g:
            given = _vec(g["p_d"], "goal.p_d", 2 * X.shape[1])
            if not np.allclose(given, p_d, rtol=0, atol=1e-6):
                raise ScenarioError("goal.p_d", "disagrees with the projection at goal.q_d "
                                    f"(max difference {np.max(np.abs(given - p_d)):.3g} px)")
    else:
        p_d = _vec(g["p_d"], "goal.p_d", 2 * X.shape[1])
    ctl, integ = _settings(d)
    for table in ("sensing", "monitors"):
        _table(d, table, required=False)
    sensing = parse_sensing(d, dh.n, integ.dt, integ.T)
    check_start_within_limits(q0, sensing)
    s = Scenario(name=d["name"], description=d.get("description", ""), configuration=conf,
                 arm=dh, robot_name=robot_name, A_bar=A, R_c=R, p_c=p, x_p=X, width=w,
                 height=h, A_bar_hat=Ah, R_c_hat=Rh, p_c_hat=ph, x_p_hat=Xh, q0=q0, q_d=q_d,
                 p_d=p_d, controller=ctl, integrator=integ, inputs=copy.deepcopy(d),
                 sensing=sensing)
    if check:
        check_start(s)
    return s


def _distinct(X: NDArray[np.float64], field: str) -> None:
    """Refuse two feature points at the same place (their rows of the interaction matrix are
    equal, so the point set carries less information than its size says)."""
    scale = max(float(np.max(np.abs(X))), 1.0)
    for i in range(X.shape[1]):
        for j in range(i + 1, X.shape[1]):
            if float(np.linalg.norm(X[:, i] - X[:, j])) <= 1e-9 * scale:
                raise ScenarioError(field, f"points {i + 1} and {j + 1} are the same point "
                                    f"{X[:, i].tolist()}: feature points must be distinct")


def _joints(x: Any, field: str, n: int) -> NDArray[np.float64]:
    if x is None:
        raise ScenarioError(field, "missing")
    if not (isinstance(x, list) and len(x) == n):
        raise ScenarioError(field, f"must be a list of {n} numbers (one per joint of the "
                                   f"robot), got {x!r}")
    return _vec(x, field, n)


def check_start(s: Scenario) -> None:
    """Raise ScenarioError unless every true point is in front of the camera and inside the image
    at q0 (field "start.q0") and every goal pixel p_d is inside the image (field "goal")."""
    R_r, x_r = fkine(s.q0, s.dh)
    z = mbar(s.configuration, s.R_c, s.p_c, s.x_p, R_r, x_r)[2]
    for i in range(s.n_points):
        if z[i] <= 0:
            raise ScenarioError("start.q0", f"true feature point {i + 1} (points.x_p row "
                                f"{i + 1}) is behind the camera at q0 (z = {z[i]:.4g} m)")
    p = project(s.configuration, s.A_bar, s.R_c, s.p_c, s.x_p, R_r, x_r)[0]
    for field, pix, when in (("start.q0", p, "at q0"), ("goal", s.p_d, "in the goal p_d")):
        for i in range(s.n_points):
            u, v = pix[2 * i], pix[2 * i + 1]
            if not (0.0 <= u <= s.width and 0.0 <= v <= s.height):
                raise ScenarioError(field, f"true feature point {i + 1} is outside the "
                                    f"{s.width}x{s.height} image {when}: (u, v) = "
                                    f"({u:.1f}, {v:.1f})")
