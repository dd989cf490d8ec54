"""The sensing model shared by every route of the camera-rate loop: when frames are taken, what a
frame delivers, the pre-drawn noise, and the loop's extra state (its flat layout is the C
entry point's too: :class:`SensingLayout`).

Frames: frame n is processed at step k_n = round(n / (rate_hz·dt)) (every step without
``rate_hz``); the controller holds u over [k_n, k_{n+1}) and the estimator integrates over the
hold h_n = (k_{n+1} − k_n)·dt. A frame delivers the true pixels of step max(k_n − L, 0),
L = round(latency_s/dt), through the true lens (radial distortion k1, k2 in normalized
coordinates), plus Gaussian noise, rounded to the quantization grid. The noise is drawn once,
before the run, from ``numpy.random.default_rng(seed)``: first every frame's pixel noise
(n_frames × 2N), then every frame's joint noise (n_frames × n_joints), so every backend sees the
same draws.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .base import BackendError

__all__ = ["SensingLayout", "SamplingPlan", "distort", "make_plan", "measure", "plan_arrays"]

class SensingLayout:
    """The camera-rate loops' two layouts from the manifest's ``sensing.layout`` (one table in
    derive; the C header's SENS_ and AUX_ defines come from it too): ``aux`` maps every entry of
    the extra state to its offset (``hist``, the ring of the last latency + 1 true pixel vectors,
    last), ``sens_vector`` packs a plan's configuration by name."""

    def __init__(self, spec: Mapping[str, Any]) -> None:
        entry = spec.get("sensing")
        if entry is None:
            raise BackendError("generated code has no sensing layout: run `vsgen derive`")
        self.aux = {str(e["name"]): int(e["offset"]) for e in entry["layout"]["aux"]}
        self.aux["hist"] = int(entry["aux_hist"])
        self._sens = entry["layout"]["sens"]
        self.n_rows = 2 * int(spec["sizes"]["N"])

    def aux_size(self, latency_steps: int) -> int:
        return self.aux["hist"] + (latency_steps + 1) * self.n_rows

    def sens_vector(self, plan: SamplingPlan) -> NDArray[np.float64]:
        values = {"latency": plan.latency_steps, "quant": plan.quantization_px, "k1": plan.k1,
                  "k2": plan.k2, "width": plan.width, "height": plan.height,
                  "fov_continue": 1.0 if plan.fov_continue else 0.0}
        out = np.zeros(sum(int(e["size"]) for e in self._sens))
        for e in self._sens:
            out[int(e["offset"])] = values[str(e["name"])]
        return out


@dataclass(frozen=True)
class SamplingPlan:
    """Everything the camera-rate loop needs beyond the kernel's parameters."""
    frame_steps: NDArray[np.int32]      # step index of each frame
    hold_s: NDArray[np.float64]         # h_n, seconds until the next frame
    pixel_noise: NDArray[np.float64]    # n_frames × 2N
    joint_noise: NDArray[np.float64]    # n_frames × n_joints
    latency_steps: int
    quantization_px: float
    k1: float
    k2: float
    width: float
    height: float
    fov_continue: bool
    q_min: NDArray[np.float64] | None
    q_max: NDArray[np.float64] | None
    qd_max: NDArray[np.float64] | None
    A_bar: NDArray[np.float64]

    @property
    def n_frames(self) -> int:
        return int(self.frame_steps.size)

    @property
    def n_joints(self) -> int:
        return int(self.joint_noise.shape[1])


def make_plan(scenario: Any, n_steps: int, dt: float) -> SamplingPlan:
    """The frames, holds and noise of a run of ``n_steps`` steps of ``dt``."""
    s, m = scenario, scenario.sensing
    if m.rate_hz is None:
        steps = np.arange(n_steps + 1)
    else:
        per = 1.0 / (m.rate_hz * dt)
        steps = np.unique(np.rint(np.arange(int(n_steps / per) + 2) * per).astype(np.int64))
        steps = steps[steps <= n_steps]
    hold = np.diff(np.r_[steps, steps[-1] + (steps[-1] - steps[-2] if steps.size > 1 else 1)])
    rng = np.random.default_rng(m.seed)
    NR = 2 * s.n_points
    pix = rng.standard_normal((steps.size, NR)) * m.noise_px
    jnt = rng.standard_normal((steps.size, len(s.q0))) * m.joint_noise_rad

    def vec(v: Any) -> NDArray[np.float64] | None:
        return None if v is None else np.asarray(v, float)
    return SamplingPlan(
        frame_steps=steps.astype(np.int32), hold_s=hold * dt, pixel_noise=pix, joint_noise=jnt,
        latency_steps=round(m.latency_s / dt), quantization_px=m.quantization_px,
        k1=m.distortion[0], k2=m.distortion[1], width=float(s.width), height=float(s.height),
        fov_continue=m.on_fov_exit == "continue", q_min=vec(m.q_min), q_max=vec(m.q_max),
        qd_max=vec(m.qd_max), A_bar=np.asarray(s.A_bar, float))


def plan_arrays(plan: SamplingPlan, layout: SensingLayout) -> dict[str, Any]:
    """The sampling plan as the C entry points take it: the SENS_ vector, the frames, holds and
    noise (contiguous), and the limits (None: no limit)."""
    return {"sensing": layout.sens_vector(plan),
            "frames": np.ascontiguousarray(plan.frame_steps, dtype=np.int32),
            "hold": np.ascontiguousarray(plan.hold_s, dtype=float),
            "pix": np.ascontiguousarray(plan.pixel_noise, dtype=float),
            "jnt": np.ascontiguousarray(plan.joint_noise, dtype=float),
            "limits": [None if v is None else np.ascontiguousarray(v, dtype=float)
                       for v in (plan.q_min, plan.q_max, plan.qd_max)]}


def distort(p: NDArray[np.float64], A_bar: NDArray[np.float64], k1: float, k2: float
            ) -> NDArray[np.float64]:
    """Radial lens distortion of pixels p (2N): normalized x = Ā₂⁻¹(p − c) scaled by
    1 + k1 r² + k2 r⁴ (Ā₂ the left 2×2 of Ā, c its last column)."""
    if k1 == 0.0 and k2 == 0.0:
        return p
    A2, c = A_bar[:, :2], A_bar[:, 2]
    uv = p.reshape(-1, 2) - c
    # Ā₂ = [[a, b], [0, d]] is upper triangular: its inverse by back substitution (as in C)
    y = uv[:, 1] / A2[1, 1]
    x = (uv[:, 0] - A2[0, 1] * y) / A2[0, 0]
    r2 = x * x + y * y
    f = 1.0 + r2 * (k1 + k2 * r2)
    x, y = f * x, f * y
    out = np.column_stack([A2[0, 0] * x + A2[0, 1] * y + c[0], A2[1, 1] * y + c[1]])
    return out.reshape(-1)


def measure(p_true: NDArray[np.float64], plan: SamplingPlan, frame: int) -> NDArray[np.float64]:
    """What frame ``frame`` delivers from the true pixels it was taken at."""
    pm = distort(p_true, plan.A_bar, plan.k1, plan.k2) + plan.pixel_noise[frame]
    qz = plan.quantization_px
    out: NDArray[np.float64] = qz * np.rint(pm / qz) if qz > 0.0 else pm
    return out


def visible(p_meas: NDArray[np.float64], plan: SamplingPlan) -> NDArray[np.bool_]:
    """Features inside the image (all of them unless on_fov_exit = "continue")."""
    uv = p_meas.reshape(-1, 2)
    if not plan.fov_continue:
        return np.ones(len(uv), dtype=bool)
    return (uv[:, 0] >= 0.0) & (uv[:, 0] <= plan.width) & (uv[:, 1] >= 0.0) \
        & (uv[:, 1] <= plan.height)


def limit_rates(u: NDArray[np.float64], plan: SamplingPlan) -> float:
    """The uniform factor (≤ 1) that brings every |u_j| within qd_max_j."""
    if plan.qd_max is None:
        return 1.0
    a = np.abs(u)
    over = a > plan.qd_max
    return float(np.min(plan.qd_max[over] / a[over])) if np.any(over) else 1.0


def advance_joints(q: NDArray[np.float64], u: NDArray[np.float64], dt: float,
                   plan: SamplingPlan, at_limit: NDArray[np.float64]) -> tuple[NDArray[np.float64], int]:
    """q + dt·u stopped at the position limits; ``at_limit`` (0/1 per joint) updated in place;
    returns the new q and how many joints newly reached a limit."""
    qn = q + dt * u
    if plan.q_min is None and plan.q_max is None:
        return qn, 0
    lo = plan.q_min if plan.q_min is not None else np.full(q.size, -np.inf)
    hi = plan.q_max if plan.q_max is not None else np.full(q.size, np.inf)
    clipped = (qn < lo) | (qn > hi)
    qn = np.minimum(np.maximum(qn, lo), hi)
    new = int(np.sum(clipped & (at_limit == 0.0)))
    at_limit[:] = clipped
    return qn, new
