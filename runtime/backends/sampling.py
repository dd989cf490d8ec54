"""The sensing model shared by every route of the camera-rate loop: when frames are taken, what a
frame delivers, the pre-drawn noise, and the loop's extra state (its flat layout is the C
entry point's too).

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

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["AUX", "SamplingPlan", "aux_offsets", "aux_size", "distort", "make_plan", "measure"]

# the loop's extra state (after the loop's own state): six scalars, the held u (one entry a
# joint), then (aux_offsets) the joints at a limit, p_meas, p_hat, z_hat, visible and ``hist``,
# a ring of the last L + 1 true pixel vectors; the AUX_ defines of the sensing header
AUX = {"k": 0, "frame": 1, "scale": 2, "n_proj": 3, "hits": 4, "n_visible": 5, "u": 6}


def aux_offsets(n_points: int, n_joints: int) -> dict[str, int]:
    """Offsets of the vector entries of the extra state."""
    NR = 2 * n_points
    at = AUX["u"] + n_joints
    o = at + n_joints
    return {"at_limit": at, "p_meas": o, "p_hat": o + NR, "z_hat": o + 2 * NR,
            "visible": o + 2 * NR + n_points, "hist": o + 2 * NR + 2 * n_points}


def aux_size(n_points: int, n_joints: int, latency_steps: int) -> int:
    return aux_offsets(n_points, n_joints)["hist"] + (latency_steps + 1) * 2 * n_points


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
