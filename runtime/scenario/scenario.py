"""Scenario files: the schema, the resolved :class:`Scenario` and its validation (numpy only).

The geometric tables are read by :mod:`vsgen.runtime.scenario.tables`, the robot by
:mod:`vsgen.runtime.scenario.arm`, the sensing tables by :mod:`vsgen.runtime.scenario.sensing`;
the ``[controller]`` and ``[integrator]`` tables here (:func:`read_controller`,
:func:`read_integrator`).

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
from collections.abc import Mapping
from dataclasses import dataclass, fields
from dataclasses import field as dc_field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsgen.runtime.laws.options import validate as validate_law_fields
from vsgen.runtime.model.camera import CONFIGURATIONS, mbar, project
from vsgen.runtime.model.kinematics import DH, Chain, fkine
from vsgen.runtime.scenario.arm import arm_record, read_arm
from vsgen.runtime.scenario.fields import (
    _CONTROLLER_DEFAULTS,
    _INTEGRATOR_DEFAULTS,
    ScenarioError,
    _check_keys,
    _choice,
    _is_num,
    _num,
    _plain,
    _table,
)
from vsgen.runtime.scenario.sensing import SensingSettings, check_start_within_limits, parse_sensing
from vsgen.runtime.scenario.tables import read_camera, read_estimate, read_goal, read_joints, read_points

__all__ = ["ScenarioError", "ControllerSettings", "IntegratorSettings", "Scenario", "BUILTIN",
           "METHODS", "from_input", "check_start"]

BUILTIN = ("S1", "S2", "S1_ROT45", "S1_ROT90", "S1_ROT180", "S1_TZ", "S1_GENERAL", "S1_CAMERA",
           "S2_CAMERA")
METHODS = ("rk4", "euler")
UNLIMITED = "none"   # controller.u_max: no limit on |u|


def __getattr__(name: str) -> Any:
    """``LAWS``: the registered control laws (looked up when asked: the laws import this module)."""
    if name == "LAWS":
        from vsgen.runtime.laws import names
        return names()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _law(x: Any) -> str:
    from vsgen.runtime.laws import names  # here: see __getattr__
    return str(_choice(x, "controller.law", names()))


def _check_law_senses(law: str, sensing: SensingSettings) -> None:
    """A law that runs the ideal loop only refuses a camera rate, latency or noise."""
    from vsgen.runtime.laws import get, names  # here: see __getattr__
    if sensing.active and not get(law).supports_sensing:
        able = [n for n in names() if get(n).supports_sensing]
        raise ScenarioError("controller.law", f"{law!r} runs the ideal loop only (no camera rate, "
                            "latency or noise yet): remove the [sensing] settings or use one of "
                            f"{able}")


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
def read_controller(d: Mapping[str, Any], T: float) -> ControllerSettings:
    """The ``[controller]`` table, its defaults filled in, validated (a law's own fields against
    the horizon ``T``)."""
    c = {**_CONTROLLER_DEFAULTS, **_table(d, "controller", required=False)}
    f = "controller."
    sg = c["sign_guard"]
    if not isinstance(sg, bool):
        raise ScenarioError(f + "sign_guard", f"must be true or false, got {sg!r}")
    return ControllerSettings(
        law=_law(c["law"]), k=_num(c["k"], f + "k", ">0"),
        alpha=_num(c["alpha"], f + "alpha", ">0", ("auto",)),
        epsilon=_num(c["epsilon"], f + "epsilon", ">0"),
        gamma0=_num(c["gamma0"], f + "gamma0", ">0", ("group",)),
        gamma0_target=_num(c["gamma0_target"], f + "gamma0_target", ">0"),
        u_max=_u_max(c["u_max"]),
        ibvs_gain=_num(c["ibvs_gain"], f + "ibvs_gain", ">0"), sign_guard=sg,
        options=validate_law_fields(c, T))


def read_integrator(d: Mapping[str, Any]) -> IntegratorSettings:
    """The ``[integrator]`` table, its defaults filled in, validated (dt <= T)."""
    i = {**_INTEGRATOR_DEFAULTS, **_table(d, "integrator", required=False)}
    integ = IntegratorSettings(method=_choice(i["method"], "integrator.method", METHODS),
                               dt=_num(i["dt"], "integrator.dt", ">0"),
                               T=_num(i["T"], "integrator.T", ">0"))
    if integ.dt > integ.T:
        raise ScenarioError("integrator.dt", f"must not exceed T = {integ.T}, got {integ.dt}")
    return integ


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
    arm, robot_name = read_arm(d, base_dir)
    A, R_c, p_c, w, h = read_camera(d)
    X = read_points(d)
    Ah, Rh, ph, Xh = read_estimate(d, A, R_c, p_c, X)
    q0 = read_joints(_table(d, "start").get("q0"), "start.q0", arm.n)
    q_d, p_d = read_goal(d, conf, arm, A, R_c, p_c, X)
    integ = read_integrator(d)
    ctl = read_controller(d, integ.T)
    for table in ("sensing", "monitors"):
        _table(d, table, required=False)
    sensing = parse_sensing(d, arm.n, integ.dt, integ.T)
    _check_law_senses(ctl.law, sensing)
    check_start_within_limits(q0, sensing)
    s = Scenario(name=d["name"], description=d.get("description", ""), configuration=conf,
                 arm=arm, robot_name=robot_name, A_bar=A, R_c=R_c, p_c=p_c, x_p=X, width=w,
                 height=h, A_bar_hat=Ah, R_c_hat=Rh, p_c_hat=ph, x_p_hat=Xh, q0=q0, q_d=q_d,
                 p_d=p_d, controller=ctl, integrator=integ, inputs=copy.deepcopy(d),
                 sensing=sensing)
    if check:
        check_start(s)
    return s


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
