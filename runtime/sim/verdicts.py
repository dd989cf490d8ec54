"""Verdicts on a finished run beyond pixels: where the camera ended, how the arm got there, and
the two classical failures that a pixel error alone hides (a retreating camera, a stalled run).

Everything is computed from the logged trajectory and the scenario with the runtime's numpy
model of the plant (the true camera and kinematics), so it is the same on every backend.

Pose error against q_d: the camera's (centre, orientation) in hand; with a fixed camera, the
target's (centroid, end-effector orientation), the part that moves.

Camera pose, both configurations (R_cam: base -> camera rotation, c: camera centre, base frame):
  * camera-in-hand (29): m̄ = R_c [R_rᵀ(x − x_r) + p_c], so c = x_r − R_r p_c, R_cam = R_c R_rᵀ;
  * fixed camera: c = p_c (= x_c), R_cam = R_c; the target moves with the end-effector.
The camera–target distance is |centroid of the target points − c| (base frame).

Rules (thresholds in :class:`VerdictThresholds`, quoted in the README's status table):
  * ``retreated``: the camera–target distance grows by more than ``retreat_m`` and
    ``retreat_rel`` × its starting value while the RMS error at that sample is still above
    ``retreat_error_frac`` × its initial value (the error did not fall): Chaumette's IBVS
    failure under a large rotation about the optical axis. It is reported unless the run
    converged (a camera that backs off and still reaches the goal is not a failure).
  * ``stalled`` from progress, not from T: over the last ``stall_window_s`` seconds the RMS error
    fell by less than ``stall_rate`` (relative, per second) while it is above ``far_px``.
  * ``wrist_flip`` event: the pixels converged but the joints are more than ``joint_tol_rad``
    from q_d (another inverse-kinematics branch reaching the same image).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsgen.runtime.model.camera import camera_frame
from vsgen.runtime.model.kinematics import DH, Chain, chain_of, fkine

__all__ = ["VerdictThresholds", "camera_poses", "verdict_fields", "progress_stalled",
           "retreat_index", "wrap_angle"]


@dataclass(frozen=True)
class VerdictThresholds:
    """Thresholds of the rules in the module docstring (metres, px, 1/s, s, rad)."""
    retreat_m: float = 0.05          # absolute growth of the camera-target distance
    retreat_rel: float = 0.25        # ... and relative to its starting value
    retreat_error_frac: float = 0.5  # the RMS error is still above this share of its start
    stall_window_s: float = 2.0      # sliding window of the progress rule
    stall_rate: float = 0.01         # relative RMS reduction per second below which it stalls
    far_px: float = 1.0              # progress is judged only while the RMS error is above this
    joint_tol_rad: float = 0.1       # |q − q_d| beyond this with converged pixels: wrist flip
    max_pose_samples: int = 400      # camera poses evaluated on at most this many samples


def wrap_angle(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Angles wrapped to (−π, π]."""
    return np.pi - np.mod(np.pi - np.asarray(a, float), 2.0 * np.pi)


def camera_poses(scenario: Any, q: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                                NDArray[np.float64],
                                                                NDArray[np.float64]]:
    """Camera rotations (k×3×3, base -> camera), centres (k×3) and target centroids (k×3) at the
    joint vectors ``q`` (k×n), from the true camera of ``scenario``."""
    s = scenario
    R_cam = np.empty((len(q), 3, 3))
    centre = np.empty((len(q), 3))
    target = np.empty((len(q), 3))
    in_hand = s.configuration == "camera_in_hand"
    mean_pt = np.asarray(s.x_p, float).mean(axis=1)
    arm = as_chain(s.dh)
    for j, qj in enumerate(q):
        R_r, x_r = fkine(qj, arm)
        R_cam[j], centre[j] = camera_frame(s.configuration, s.R_c, s.p_c, R_r, x_r)
        target[j] = mean_pt if in_hand else x_r + R_r @ mean_pt
    return R_cam, centre, target


def as_chain(arm: DH | Chain) -> Chain:
    """The chain form of an arm, built once for a loop of kinematics calls (converting a DH
    table checks every transform, many times the cost of the kinematics themselves)."""
    return chain_of(arm) if isinstance(arm, DH) else arm


def mean_pt(scenario: Any) -> NDArray[np.float64]:
    """The centroid of the feature points (base frame in-hand, end-effector frame fixed)."""
    return np.asarray(scenario.x_p, float).mean(axis=1)


def _rotation_angle_deg(Ra: NDArray[np.float64], Rb: NDArray[np.float64]) -> float:
    c = (np.trace(Ra @ Rb.T) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, float(c)))))


def progress_stalled(t: NDArray[np.float64], rms: NDArray[np.float64],
                     th: VerdictThresholds) -> tuple[bool, float | None]:
    """(stalled, rate): the relative RMS reduction per second over the last window, and whether
    it is below ``stall_rate`` while the error is above ``far_px``. A run shorter than the
    window has no rate (None, not stalled)."""
    if t.size < 2 or t[-1] - t[0] < th.stall_window_s:
        return False, None
    j = int(np.searchsorted(t, t[-1] - th.stall_window_s, side="right")) - 1
    r0, r1, span = float(rms[j]), float(rms[-1]), float(t[-1] - t[j])
    if not (math.isfinite(r0) and math.isfinite(r1)) or r0 <= 0.0 or span <= 0.0:
        return False, None
    rate = (r0 - r1) / (r0 * span)
    return bool(r1 > th.far_px and rate < th.stall_rate), rate


def retreat_index(distance: NDArray[np.float64], rms: NDArray[np.float64],
                  th: VerdictThresholds) -> int | None:
    """First sample index where the camera has retreated (module docstring), or None."""
    if distance.size == 0:
        return None
    d0, e0 = float(distance[0]), float(rms[0])
    grew = distance - d0
    bad = (grew > th.retreat_m) & (grew > th.retreat_rel * d0) & (rms > th.retreat_error_frac * e0)
    idx = np.flatnonzero(bad)
    return int(idx[0]) if idx.size else None


def verdict_fields(scenario: Any, traj: dict[str, NDArray[Any]],
                   th: VerdictThresholds | None = None) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Summary fields (``pose_error_m``, ``pose_error_deg``, ``joint_error_rad``,
    ``max_retreat_m``, ``saturated_fraction``, ``progress_rate``, ``retreated_at``,
    ``progress_stalled``) and the events they imply (``retreated``, ``wrist_flip``)."""
    th = th or VerdictThresholds()
    t, q, rms = traj["t"], traj["q"], traj["rms"]
    m = t.size
    out: dict[str, Any] = {"pose_error_m": None, "pose_error_deg": None, "joint_error_rad": None,
                           "max_retreat_m": None, "saturated_fraction": None,
                           "progress_rate": None, "progress_stalled": False, "retreated_at": None}
    events: list[dict[str, Any]] = []
    if m == 0:
        return out, events
    step = max(1, math.ceil(m / th.max_pose_samples))
    idx = np.unique(np.r_[np.arange(0, m, step), m - 1])
    R_cam, centre, target = camera_poses(scenario, q[idx])
    distance = np.linalg.norm(target - centre, axis=1)
    out["max_retreat_m"] = float(max(0.0, np.max(distance - distance[0])))
    k = retreat_index(distance, rms[idx], th)
    if k is not None:
        out["retreated_at"] = float(t[idx[k]])
        events.append({"time": float(t[idx[k]]), "kind": "retreated",
                       "detail": f"camera-target distance grew {distance[k] - distance[0]:.3f} m "
                                 f"from {distance[0]:.3f} m while the RMS error stayed at "
                                 f"{rms[idx[k]]:.3g} px"})
    out["progress_stalled"], out["progress_rate"] = progress_stalled(t, rms, th)
    if "scale" in traj and traj["scale"].size:
        out["saturated_fraction"] = float(np.mean(traj["scale"] < 1.0))
    if scenario.q_d is not None:
        R_d, c_d, _ = camera_poses(scenario, np.asarray(scenario.q_d, float)[None])
        if scenario.configuration == "camera_in_hand":
            out["pose_error_m"] = float(np.linalg.norm(centre[-1] - c_d[0]))
            out["pose_error_deg"] = _rotation_angle_deg(R_cam[-1], R_d[0])
        else:   # the camera does not move: the target's (end-effector's) pose error instead
            R_e, x_e = fkine(q[-1], scenario.dh)
            R_ed, x_ed = fkine(np.asarray(scenario.q_d, float), scenario.dh)
            out["pose_error_m"] = float(np.linalg.norm(target[-1] - (x_ed + R_ed @ mean_pt(scenario))))
            out["pose_error_deg"] = _rotation_angle_deg(R_e, R_ed)
        dq = np.abs(wrap_angle(q[-1] - np.asarray(scenario.q_d, float)))
        out["joint_error_rad"] = float(np.max(dq))
        if rms[-1] <= 1.0 and out["joint_error_rad"] > th.joint_tol_rad:
            j = int(np.argmax(dq))
            events.append({"time": float(t[-1]), "kind": "wrist_flip", "point": None,
                           "detail": f"the pixels match but joint {j + 1} is "
                                     f"{math.degrees(dq[j]):.1f}° from q_d (another arm "
                                     f"configuration with the same image)"})
    return out, events
