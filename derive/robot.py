"""Robot kinematics of any serial revolute chain, built in CasADi (the runtime's plant).

The chain form (one for standard and modified DH, base and tool transforms, URDF joints):
T(q) = Π_j pre_j · Rz(q_j + offset_j) · post_j, joint j turning about z of the frame reached
after pre_j. Inputs ``pre`` and ``post`` hold n 4×4 homogeneous transforms, each column-major
(16 entries a joint); their last rows are taken as [0 0 0 1]. ``fkine`` returns R_r (columns =
EE axes in the base frame) and x_r; ``jacob0`` is the base-frame geometric Jacobian (6×n) with
rows [v; ω], so that dR_r/dt = S(ω) R_r (Corke's conventions).
"""
from __future__ import annotations

import casadi as ca
import numpy as np
from numpy.typing import NDArray

N_JOINTS = 6
"""The number of joints of the committed generated/ (``vsgen derive --joints n`` for others)."""

Affine = tuple[ca.SX, ca.SX]        # (R 3×3, t 3): the top 3×4 block of a homogeneous transform


def _block(flat: ca.SX, j: int) -> Affine:
    """Transform j of a 16n input (column-major 4×4 blocks), as (R, t)."""
    T = ca.reshape(flat[16 * j:16 * j + 16], 4, 4)
    return T[:3, :3], T[:3, 3]


def _compose(a: Affine, b: Affine) -> Affine:
    return ca.mtimes(a[0], b[0]), ca.mtimes(a[0], b[1]) + a[1]


def _turn(a: Affine, theta: ca.SX) -> Affine:
    """a · Rz(θ): only the first two columns of the rotation change."""
    c, s = ca.cos(theta), ca.sin(theta)
    R = a[0]
    return ca.horzcat(c * R[:, 0] + s * R[:, 1], c * R[:, 1] - s * R[:, 0], R[:, 2]), a[1]


def frames(q: ca.SX, pre: ca.SX, post: ca.SX, offset: ca.SX) -> tuple[list[Affine], Affine]:
    """The frames in which each joint turns (about their z) and the tool pose, base frame."""
    n = q.numel()
    axes: list[Affine] = []
    T: Affine = _block(pre, 0)
    for j in range(n):
        if j:
            T = _compose(T, _block(pre, j))
        axes.append(T)
        T = _compose(_turn(T, q[j] + offset[j]), _block(post, j))
    return axes, T


def fkine(q: ca.SX, pre: ca.SX, post: ca.SX, offset: ca.SX) -> Affine:
    """(R_r, x_r) of the end effector (tool)."""
    return frames(q, pre, post, offset)[1]


def jacob0(q: ca.SX, pre: ca.SX, post: ca.SX, offset: ca.SX) -> ca.SX:
    """6×n base-frame geometric Jacobian, rows [v; ω], revolute joints."""
    axes, (_, x_e) = frames(q, pre, post, offset)
    cols = []
    for R, o in axes:
        z = R[:, 2]
        cols.append(ca.vertcat(ca.cross(z, x_e - o), z))
    return ca.horzcat(*cols)


INPUTS = ("q", "pre", "post", "offset")


def functions(n_joints: int = N_JOINTS) -> dict[str, ca.Function]:
    """CasADi Functions ``fkine(q, pre, post, offset) -> R_r, x_r`` and ``jacob0(...) -> J_r``
    for an ``n_joints`` chain."""
    q, offset = ca.SX.sym("q", n_joints), ca.SX.sym("offset", n_joints)
    pre, post = ca.SX.sym("pre", 16 * n_joints), ca.SX.sym("post", 16 * n_joints)
    args = [q, pre, post, offset]
    R, x = fkine(*args)
    J = jacob0(*args)
    names = list(INPUTS)
    return {
        "fkine": ca.Function("fkine", args, [ca.densify(R), ca.densify(x)], names, ["R_r", "x_r"]),
        "jacob0": ca.Function("jacob0", args, [ca.densify(J)], names, ["J_r"]),
    }


# --- numeric chains for verification (the runtime's models are in its own layer) -------------

def _dh_link(theta: float, d: float, a: float, alpha: float) -> NDArray[np.float64]:
    ct, st, ca_, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array([[ct, -st * ca_, st * sa, a * ct], [st, ct * ca_, -ct * sa, a * st],
                     [0.0, sa, ca_, d], [0.0, 0.0, 0.0, 1.0]])


def dh_chain(a: list[float], d: list[float], alpha: list[float],
             offset: list[float]) -> dict[str, NDArray[np.float64]]:
    """The flat chain inputs (pre, post: 16n column-major; offset) of a standard DH table:
    pre_j = I, post_j = Tz(d_j) Tx(a_j) Rx(α_j)."""
    n = len(a)
    pre = np.tile(np.eye(4).ravel(order="F"), n)
    post = np.concatenate([_dh_link(0.0, d[j], a[j], alpha[j]).ravel(order="F") for j in range(n)])
    return {"pre": pre, "post": post, "offset": np.asarray(offset, dtype=float)}


def random_chain(n: int, rng: np.random.Generator) -> dict[str, NDArray[np.float64]]:
    """Random rigid pre/post transforms (rotations from QR, translations in ±0.3 m) and offsets."""
    def rigid() -> NDArray[np.float64]:
        Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
        Q = Q @ np.diag(np.sign(np.diag(R)))
        if np.linalg.det(Q) < 0:
            Q[:, 0] = -Q[:, 0]
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = Q, rng.uniform(-0.3, 0.3, 3)
        return T.ravel(order="F")
    return {"pre": np.concatenate([rigid() for _ in range(n)]),
            "post": np.concatenate([rigid() for _ in range(n)]),
            "offset": rng.uniform(-np.pi, np.pi, n)}


PUMA560 = {
    "a": [0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0],
    "d": [0.0, 0.0, 0.15005, 0.4318, 0.0, 0.0],
    "alpha": [np.pi / 2, 0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, 0.0],
    "offset": [0.0] * 6,
}
