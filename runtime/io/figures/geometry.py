"""Figures that need the scenario's geometry: the camera's velocity in the camera frame, the 3-D
scene (target points, camera path and frames, the arm at start and end) and the condition
numbers of Π̂, Π and J_r over time.

Computed from the logged joint angles with the runtime's numpy kinematics
(:mod:`vsgen.runtime.model.kinematics`) and, for Π, the generated numpy functions, on at most
:data:`GEOMETRY_SAMPLES` (velocities, path) or :data:`CONDITION_SAMPLES` (Π) samples.

Camera-in-hand, eq. (29): m̄ = R_c [R_rᵀ(x − x_r) + p_c], so base → camera is R_c R_rᵀ and the
camera centre is x_r − R_r p_c. Fixed camera: m̄ = R_c (x_r + R_r s − x_c); the camera does not
move, and the velocity figure shows the end effector's (the target's) velocity in its frame.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d import Axes3D  # noqa: F401 (registers the 3-D projection)

from vsgen.runtime.io.figures.base import (
    colours,
    decimate_indices,
    events,
    log_y,
    new_figure,
    time_axes,
    titled,
)
from vsgen.runtime.model.camera import camera_frame
from vsgen.runtime.model.kinematics import Chain, fkine_all
from vsgen.runtime.sim.verdicts import as_chain

__all__ = ["camera_velocity_figure", "camera_path_figure", "conditioning_figure",
           "camera_poses", "camera_twist", "GEOMETRY_SAMPLES", "CONDITION_SAMPLES"]

GEOMETRY_SAMPLES = 400
CONDITION_SAMPLES = 150


def kinematics(arm: Chain, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tool rotations R_r (k, 3, 3), positions x_r (k, 3) and base-frame Jacobians (k, 6, n)
    at the k rows of ``q``: :func:`~vsgen.runtime.model.kinematics.fkine` and
    :func:`~vsgen.runtime.model.kinematics.jacob0` for every sample at once."""
    q = np.asarray(q, dtype=float).reshape(-1, arm.n)
    k = q.shape[0]
    T = np.broadcast_to(np.eye(4), (k, 4, 4))
    z, o = np.empty((k, arm.n, 3)), np.empty((k, arm.n, 3))
    Rz = np.zeros((k, 4, 4))
    Rz[:, 2, 2] = Rz[:, 3, 3] = 1.0
    for j in range(arm.n):
        T = T @ arm.pre[j]
        z[:, j], o[:, j] = T[:, :3, 2], T[:, :3, 3]      # joint j turns about this z
        c, s = np.cos(q[:, j] + arm.offset[j]), np.sin(q[:, j] + arm.offset[j])
        Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1] = c, -s, s, c
        T = T @ Rz @ arm.post[j]
    x = T[:, :3, 3]
    J = np.concatenate([np.cross(z, x[:, None, :] - o), z], axis=2).transpose(0, 2, 1)
    return T[:, :3, :3], x, J


def camera_poses(scenario: Any, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Base→camera rotations (n, 3, 3) and camera centres in the base frame (n, 3)."""
    R_r, x_r, _ = kinematics(as_chain(scenario.dh), q)
    Rc, pc = np.asarray(scenario.R_c, float), np.asarray(scenario.p_c, float).reshape(3)
    if scenario.configuration == "camera_in_hand":          # camera_frame, every sample
        return Rc @ R_r.transpose(0, 2, 1), x_r - R_r @ pc
    frames = [camera_frame(scenario.configuration, Rc, pc, R, x) for R, x in zip(R_r, x_r,
                                                                                  strict=True)]
    return (np.array([f[0] for f in frames]).reshape(-1, 3, 3),
            np.array([f[1] for f in frames]).reshape(-1, 3))


def camera_twist(scenario: Any, q: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(v, ω) per sample in the camera frame, from J_r u with the TRUE R_c, R_r (and p_c).

    Camera-in-hand: the camera centre's velocity v + ω × (−R_r p_c) and ω, rotated by R_c R_rᵀ.
    Fixed camera: the end effector's v and ω rotated by R_c (the camera itself is still)."""
    Rc, pc = np.asarray(scenario.R_c, float), np.asarray(scenario.p_c, float).reshape(3)
    R_r, _, J = kinematics(as_chain(scenario.dh), q)
    tw = np.einsum("kij,kj->ki", J, np.asarray(u, dtype=float))
    v, w = tw[:, :3], tw[:, 3:]
    if scenario.configuration == "camera_in_hand":
        R = Rc @ R_r.transpose(0, 2, 1)
        v = v + np.cross(w, -(R_r @ pc))
    else:
        R = np.broadcast_to(Rc, R_r.shape)
    return np.einsum("kij,kj->ki", R, v), np.einsum("kij,kj->ki", R, w)


def camera_velocity_figure(d: Mapping[str, Any], info: Mapping[str, Any],
                           scenario: Any) -> Figure | None:
    """Linear [m/s] and angular [rad/s] velocity in the camera frame (two panels)."""
    if d["q"] is None or d["u"] is None:
        return None
    idx = decimate_indices(d["t"].size, GEOMETRY_SAMPLES)
    v, w = camera_twist(scenario, d["q"][idx], d["u"][idx])
    ts = d["t"][idx]
    fig = new_figure(7.6, 5.6)
    axes = fig.subplots(2, 1, sharex=True)
    in_hand = scenario.configuration == "camera_in_hand"
    who = "camera" if in_hand else "end effector (target)"
    for k, c in enumerate("xyz"):
        axes[0].plot(ts, v[:, k], lw=1.3, label=f"$v_{c}$")
        axes[1].plot(ts, w[:, k], lw=1.3, label=rf"$\omega_{c}$")
    axes[0].set_ylabel("linear [m/s]")
    axes[1].set_ylabel("angular [rad/s]")
    for ax in axes:
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.grid(True, alpha=0.3)
        events(ax, info.get("events"))
        ax.legend(fontsize=8, ncol=3, loc="best")
    axes[0].set_title(titled(info, f"{who} velocity in the camera frame"))
    axes[1].set_xlabel("t [s]")
    return fig


def _joint_origins(scenario: Any, q: np.ndarray) -> np.ndarray:
    return np.array([T[:3, 3] for T in fkine_all(q, scenario.dh)])


def _triad(ax: Any, R_bc: np.ndarray, centre: np.ndarray, length: float, style: str) -> None:
    for k, col in enumerate(("tab:red", "tab:green", "tab:blue")):
        tip = centre + length * R_bc[k]         # row k of base→camera: camera axis k in base
        ax.plot(*np.c_[centre, tip], color=col, lw=2.0, ls=style)


def camera_path_figure(d: Mapping[str, Any], info: Mapping[str, Any],
                       scenario: Any) -> Figure | None:
    """3-D view in the base frame: points, camera (or target) path, frames, arm at start/end."""
    if d["q"] is None:
        return None
    idx = decimate_indices(d["t"].size, GEOMETRY_SAMPLES)
    q = d["q"][idx]
    rots, centres = camera_poses(scenario, q[[0, -1]])
    X = np.asarray(scenario.x_p, float)                     # 3 x N
    in_hand = scenario.configuration == "camera_in_hand"
    arms = [_joint_origins(scenario, q[0]), _joint_origins(scenario, q[-1])]
    if in_hand:
        path = camera_poses(scenario, q)[1]
        pts = [X]
    else:
        R_r, path, _ = kinematics(as_chain(scenario.dh), q)
        pts = [R_r[k] @ X + path[k][:, None] for k in (0, -1)]
    fig = new_figure(7.6, 6.4)
    ax = fig.add_subplot(projection="3d")
    cols = colours(X.shape[1])
    for k, P in enumerate(pts):
        ax.scatter(*P, c=cols, marker="o" if k == len(pts) - 1 else "^", s=30, depthshade=False,
                   label="target points" if len(pts) == 1 else
                   ("target points at start" if k == 0 else "target points at end"))
    ax.plot(*path.T, color="C4", lw=1.8,
            label="camera path" if in_hand else "end-effector path")
    for k, (arm, style, lab) in enumerate(zip(arms, ("--", "-"), ("start", "end"), strict=False)):
        ax.plot(*arm.T, color="0.35" if k == 0 else "k", ls=style, lw=2.0, marker="o", ms=3,
                label=f"arm at {lab} (joint origins)")
    allp = np.vstack([path, *arms, *[P.T for P in pts], centres])
    size = float(np.max(np.ptp(allp, axis=0))) or 1.0
    for k, style in ((0, "--"), (1, "-")):
        if in_hand or k == 0:
            _triad(ax, rots[k], centres[k], 0.12 * size, style)
    ax.plot([], [], color="tab:red", label="camera x")
    ax.plot([], [], color="tab:green", label="camera y")
    ax.plot([], [], color="tab:blue", label="camera z (optical axis)"
            + ("; dashed = start" if in_hand else ""))
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    mid, half = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2, 1e-3) * 1.05
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(titled(info, "scene in the robot base frame"))
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, 1.0))
    return fig


def _conds(Ms: list[np.ndarray]) -> np.ndarray:
    """σ_max/σ_min of each matrix (inf where σ_min is 0 or a value is not finite), the
    singular values in one call."""
    A = np.asarray(Ms, float)
    finite = np.isfinite(A).all(axis=(1, 2))
    s = np.full((A.shape[0], min(A.shape[1:])), np.nan)
    if finite.any():           # LAPACK prints to stdout on a non-finite input: only finite ones
        s[finite] = np.linalg.svd(A[finite], compute_uv=False)
    ok = (s[:, -1] > 0) & np.isfinite(s).all(axis=1)
    return np.where(ok, s[:, 0] / np.where(ok, s[:, -1], 1.0), np.inf)


def _conditions(d: Mapping[str, Any], scenario: Any, idx: np.ndarray,
                be: Any = None) -> dict[str, np.ndarray]:
    if be is None:
        from vsgen.runtime.backends import load_backend  # numpy route, no compiler
        be = load_backend(scenario.configuration, backend="numpy")
    s = scenario
    theta = np.asarray(be.theta(s.A_bar, s.R_c, s.p_c, s.x_p), float)
    R_r, x_r, J = kinematics(as_chain(s.dh), d["q"][idx])
    out = {"J_r": list(J)}
    out["Pi"] = [be.Pi(R_r[i], x_r[i], J[i], d["p"][k], s.p_d, theta) for i, k in enumerate(idx)]
    if d["theta_hat"] is not None:
        out["Pi_hat"] = [be.Pi(R_r[i], x_r[i], J[i], d["p"][k], s.p_d, d["theta_hat"][k])
                         for i, k in enumerate(idx)]
    return {k: _conds(out[k]) for k in ("Pi_hat", "Pi", "J_r") if k in out}


def conditioning_figure(d: Mapping[str, Any], info: Mapping[str, Any],
                        scenario: Any) -> Figure | None:
    """cond(Π̂), cond(Π) (true Θ) and cond(J_r) = σ_max/σ_min against time, log scale."""
    if d["q"] is None or d["p"] is None:
        return None
    idx = decimate_indices(d["t"].size, CONDITION_SAMPLES)
    with np.errstate(all="ignore"):
        conds = _conditions(d, scenario, idx, info.get("numpy_backend"))
    fig = new_figure()
    ax = time_axes(fig.add_subplot(), titled(info, "conditioning"),
                   r"condition number $\sigma_{max}/\sigma_{min}$")
    ts = d["t"][idx]
    labels = {"Pi_hat": (r"$\hat\Pi$ (estimate $\hat\Theta$)", "C0", "-"),
              "Pi": (r"$\Pi$ (true $\Theta$)", "C1", "--"), "J_r": (r"$J_r$", "C2", "-.")}
    for key, series in conds.items():
        lab, col, ls = labels[key]
        ax.plot(ts, np.where(np.isfinite(series), series, np.nan), color=col, ls=ls, lw=1.4,
                label=lab)
    events(ax, info.get("events"))
    log_y(ax, *conds.values())
    ax.legend(fontsize=8, loc="best")
    return fig
