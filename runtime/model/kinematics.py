"""Standard-DH forward kinematics and base-frame geometric Jacobian (numpy only).

Conventions (NOTES.md §1): ``R_r`` has the end-effector axes as columns in base coordinates and
``x_r`` is the end-effector origin in the base frame (Corke's ``fkine``); ``jacob0`` returns the
6×n geometric Jacobian in the base frame with rows ``[v; ω]``, ``v = dx_r/dt`` and
``dR_r/dt = S(ω) R_r`` (Corke's ``jacob0``). DH tables are standard (not modified) and carry no
base or tool transform.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["DH", "PUMA560", "ROBOTS", "link_transform", "fkine", "fkine_all", "jacob0", "skew"]


def _vec(x: ArrayLike, name: str) -> NDArray[np.float64]:
    a = np.array(x, dtype=float).reshape(-1)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class DH:
    """Standard DH table: link length ``a``, offset ``d``, twist ``alpha``, joint ``offset``."""

    a: NDArray[np.float64]
    d: NDArray[np.float64]
    alpha: NDArray[np.float64]
    offset: NDArray[np.float64] = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        a = _vec(self.a, "a")
        n = a.size
        off = np.zeros(n) if self.offset is None else self.offset
        for name, val in (("a", a), ("d", self.d), ("alpha", self.alpha), ("offset", off)):
            v = _vec(val, name)
            if v.size != n:
                raise ValueError(f"DH.{name} has {v.size} entries, expected {n} (one per joint)")
            object.__setattr__(self, name, v)

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.a.size)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, DH):
            return NotImplemented
        return all(np.array_equal(getattr(self, k), getattr(other, k))
                   for k in ("a", "d", "alpha", "offset"))

    def __hash__(self) -> int:
        return hash(tuple(tuple(getattr(self, k).tolist()) for k in ("a", "d", "alpha", "offset")))


PUMA560 = DH(
    a=[0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0],
    d=[0.0, 0.0, 0.15005, 0.4318, 0.0, 0.0],
    alpha=[np.pi / 2, 0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, 0.0],
    offset=np.zeros(6),
)

ROBOTS: dict[str, DH] = {"puma560": PUMA560}


def skew(w: ArrayLike) -> NDArray[np.float64]:
    """S(w) with S(w) v = w × v."""
    x, y, z = np.asarray(w, dtype=float).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def link_transform(theta: float, d: float, a: float, alpha: float) -> NDArray[np.float64]:
    """Standard DH link transform Rz(theta) Tz(d) Tx(a) Rx(alpha) as a 4×4 matrix."""
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    return np.array([
        [ct, -st * ca, st * sa, a * ct],
        [st, ct * ca, -ct * sa, a * st],
        [0.0, sa, ca, d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def _check_q(q: ArrayLike, dh: DH) -> NDArray[np.float64]:
    qa = np.asarray(q, dtype=float).reshape(-1)
    if qa.size != dh.n:
        raise ValueError(f"q has {qa.size} entries, the robot has {dh.n} joints")
    return qa


def fkine_all(q: ArrayLike, dh: DH = PUMA560) -> list[NDArray[np.float64]]:
    """Homogeneous transforms of frames 0..n in the base frame (``[I, T1, T1T2, ...]``)."""
    qa = _check_q(q, dh)
    T = np.eye(4)
    out = [T]
    for j in range(dh.n):
        T = T @ link_transform(qa[j] + dh.offset[j], dh.d[j], dh.a[j], dh.alpha[j])
        out.append(T)
    return out


def fkine(q: ArrayLike, dh: DH = PUMA560) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """End-effector pose ``(R_r (3,3), x_r (3,))`` in the base frame."""
    T = fkine_all(q, dh)[-1]
    return T[:3, :3].copy(), T[:3, 3].copy()


def jacob0(q: ArrayLike, dh: DH = PUMA560) -> NDArray[np.float64]:
    """Base-frame geometric Jacobian (6×n), rows ``[v; ω]``, all joints revolute."""
    Ts = fkine_all(q, dh)
    p_e = Ts[-1][:3, 3]
    J = np.zeros((6, dh.n))
    for j in range(dh.n):
        z = Ts[j][:3, 2]
        J[:3, j] = np.cross(z, p_e - Ts[j][:3, 3])
        J[3:, j] = z
    return J
