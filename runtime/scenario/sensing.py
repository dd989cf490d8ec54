"""The sensing and actuation keys of a scenario: a real camera (frame rate, latency, noise,
quantization, lens distortion), a real arm controller (joint position and rate limits, encoder
noise), the seed of every random draw, and what a feature leaving the image does.

Every key is optional; with all of them absent :attr:`SensingSettings.active` is False and the
run is the ideal one (exact pixels at every integrator stage), bit-identical to a scenario
without these keys. Keys (units: s, px, rad, rad/s):

``[camera]``  ``rate_hz`` (frames per second, at most 1/``integrator.dt``), ``latency_s`` (the
pixels of a frame were taken this long before it is delivered), ``noise_px`` (Gaussian σ on
each pixel coordinate), ``quantization_px`` (coordinates rounded to this grid),
``distortion = [k1, k2]`` (radial distortion of the TRUE camera, not modelled by the law).
``[robot]``  ``q_min``, ``q_max`` (position limits per joint), ``qd_max`` (rate limit per
joint, or one number for all), ``joint_noise_rad`` (σ on the measured joint angles).
``[sensing]``  ``seed`` (integer >= 0). ``[monitors]``  ``on_fov_exit = "stop" | "continue"``.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsgen.runtime.scenario.fields import ScenarioError, _is_num, _num, _pos_int

__all__ = [
    "CAMERA_KEYS",
    "FOV_CHOICES",
    "MONITORS_KEYS",
    "ROBOT_KEYS",
    "SENSING_KEYS",
    "SensingSettings",
    "joint_limits",
    "parse_sensing",
]

CAMERA_KEYS = ("rate_hz", "latency_s", "noise_px", "quantization_px", "distortion")
ROBOT_KEYS = ("q_min", "q_max", "qd_max", "joint_noise_rad")
SENSING_KEYS = ("seed",)
MONITORS_KEYS = ("on_fov_exit",)
FOV_CHOICES = ("stop", "continue")


@dataclass(frozen=True)
class SensingSettings:
    """The resolved sensing model (defaults: the ideal camera and arm)."""
    rate_hz: float | None = None
    latency_s: float = 0.0
    noise_px: float = 0.0
    quantization_px: float = 0.0
    distortion: tuple[float, float] = (0.0, 0.0)
    q_min: tuple[float, ...] | None = None
    q_max: tuple[float, ...] | None = None
    qd_max: tuple[float, ...] | None = None
    joint_noise_rad: float = 0.0
    seed: int = 0
    on_fov_exit: str = "stop"

    @property
    def active(self) -> bool:
        """True when anything differs from the ideal loop (the sampled loop then runs)."""
        return self != SensingSettings(seed=self.seed)

    @property
    def noisy(self) -> bool:
        """True when a random draw enters the loop."""
        return self.noise_px > 0.0 or self.joint_noise_rad > 0.0

    def to_input(self) -> dict[str, dict[str, Any]]:
        """The input-form tables of the keys that differ from the defaults."""
        out: dict[str, dict[str, Any]] = {}
        base = SensingSettings()
        where = {**{k: "camera" for k in CAMERA_KEYS}, **{k: "robot" for k in ROBOT_KEYS},
                 "seed": "sensing", "on_fov_exit": "monitors"}
        for key, table in where.items():
            v = getattr(self, key)
            if v != getattr(base, key):
                out.setdefault(table, {})[key] = list(v) if isinstance(v, tuple) else v
        return out


def _joint_vector(x: Any, field: str, n: int, cond: str = "") -> tuple[float, ...]:
    if not isinstance(x, list) or len(x) != n or not all(_is_num(v) for v in x):
        raise ScenarioError(field, f"must be a list of {n} numbers (one per joint), got {x!r}")
    return tuple(float(_num(v, field, cond)) for v in x)


def joint_limits(robot: Mapping[str, Any], n_joints: int
                 ) -> tuple[tuple[float, ...] | None, tuple[float, ...] | None]:
    """(q_min, q_max) from the ``[robot]`` table (None where absent), checked q_min < q_max."""
    lo = _joint_vector(robot["q_min"], "robot.q_min", n_joints) if "q_min" in robot else None
    hi = _joint_vector(robot["q_max"], "robot.q_max", n_joints) if "q_max" in robot else None
    if lo is not None and hi is not None:
        bad = [j for j in range(n_joints) if not lo[j] < hi[j]]
        if bad:
            j = bad[0]
            raise ScenarioError("robot.q_max", f"joint {j + 1}: q_max = {hi[j]:g} must exceed "
                                               f"q_min = {lo[j]:g}")
    return lo, hi


def parse_sensing(d: Mapping[str, Any], n_joints: int, dt: float, T: float) -> SensingSettings:
    """The sensing model from an input-form scenario dict (its tables already key-checked)."""
    cam = d.get("camera") or {}
    rob = d.get("robot") or {}
    sen = d.get("sensing") or {}
    mon = d.get("monitors") or {}
    for name, tab in (("sensing", sen), ("monitors", mon)):
        if not isinstance(tab, Mapping):
            raise ScenarioError(name, f"must be a table, got {tab!r}")
    rate = None
    if "rate_hz" in cam:
        rate = float(_num(cam["rate_hz"], "camera.rate_hz", ">0"))
        if rate * dt > 1.0 + 1e-12:
            raise ScenarioError("camera.rate_hz", f"must not exceed 1/integrator.dt = "
                                                  f"{1.0 / dt:g} Hz (one frame per step at "
                                                  f"most), got {rate:g}")
    latency = float(_num(cam.get("latency_s", 0.0), "camera.latency_s", ">=0"))
    if latency >= T:
        raise ScenarioError("camera.latency_s", f"must be shorter than integrator.T = {T:g} s, "
                                                f"got {latency:g}")
    dist = cam.get("distortion", [0.0, 0.0])
    if not isinstance(dist, list) or len(dist) != 2 or not all(_is_num(v) for v in dist):
        raise ScenarioError("camera.distortion", f"must be a list [k1, k2] of two numbers, "
                                                 f"got {dist!r}")
    k1, k2 = (float(_num(v, "camera.distortion")) for v in dist)
    lo, hi = joint_limits(rob, n_joints)
    qd = rob.get("qd_max")
    if qd is not None:
        qd = ((float(_num(qd, "robot.qd_max", ">0")),) * n_joints if _is_num(qd)
              else _joint_vector(qd, "robot.qd_max", n_joints, ">0"))
    fov = mon.get("on_fov_exit", "stop")
    if not isinstance(fov, str) or fov not in FOV_CHOICES:
        raise ScenarioError("monitors.on_fov_exit", f"must be one of "
                                                    f"{', '.join(map(repr, FOV_CHOICES))}, got {fov!r}")
    settings = SensingSettings(
        rate_hz=rate, latency_s=latency,
        noise_px=float(_num(cam.get("noise_px", 0.0), "camera.noise_px", ">=0")),
        quantization_px=float(_num(cam.get("quantization_px", 0.0), "camera.quantization_px",
                                   ">=0")),
        distortion=(k1, k2), q_min=lo, q_max=hi, qd_max=qd,
        joint_noise_rad=float(_num(rob.get("joint_noise_rad", 0.0), "robot.joint_noise_rad",
                                   ">=0")),
        seed=_pos_int(sen.get("seed", 0), "sensing.seed", 0), on_fov_exit=fov)
    return settings


def check_start_within_limits(q0: NDArray[np.float64], sensing: SensingSettings) -> None:
    """The start pose must respect the joint limits (a real arm cannot start beyond them)."""
    for bound, name, bad in ((sensing.q_min, "q_min", lambda q, b: q < b),
                             (sensing.q_max, "q_max", lambda q, b: q > b)):
        if bound is None:
            continue
        for j, (q, b) in enumerate(zip(q0, bound, strict=False)):
            if bad(q, b):
                raise ScenarioError("start.q0", f"joint {j + 1} starts at {q:g} rad, beyond "
                                                f"robot.{name} = {b:g}")
