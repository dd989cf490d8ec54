"""Forward kinematics and base-frame geometric Jacobian of a serial revolute arm (numpy only).

Conventions: ``R_r`` has the end-effector axes as columns in base coordinates and ``x_r`` is
the end-effector origin in the base frame (Corke's ``fkine``); ``jacob0`` returns the 6×n
geometric Jacobian in the base frame with rows ``[v; ω]``, ``v = dx_r/dt`` and
``dR_r/dt = S(ω) R_r`` (Corke's ``jacob0``). A table is standard DH (link j:
Rz(θ_j) Tz(d_j) Tx(a_j) Rx(α_j), joint j turning about z of frame j−1) or modified DH (Craig;
link j: Rx(α_j) Tx(a_j) Rz(θ_j) Tz(d_j), joint j turning about z of frame j), with θ_j = q_j +
offset_j, and optional ``base`` and ``tool`` transforms: T = base · Π_j link_j · tool.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["DH", "Chain", "PUMA560", "ROBOTS", "chain_of", "link_transform", "fkine", "fkine_all",
           "jacob0", "skew"]

_FIELDS = ("a", "d", "alpha", "offset")


def _vec(x: ArrayLike, name: str) -> NDArray[np.float64]:
    a = np.array(x, dtype=float).reshape(-1)
    a.setflags(write=False)
    return a


def _transform(x: ArrayLike | None, name: str) -> NDArray[np.float64]:
    T = np.eye(4) if x is None else np.array(x, dtype=float)
    if T.shape != (4, 4) or not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError(f"{name} must be a 4×4 homogeneous transform, got {T.tolist()}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
        raise ValueError(f"{name}: the upper-left 3×3 block must be a rotation matrix")
    T.setflags(write=False)
    return T


@dataclass(frozen=True)
class DH:
    """A revolute chain: link length ``a``, offset ``d``, twist ``alpha``, joint ``offset`` (one
    entry per joint), ``modified`` (Craig's convention) and ``base``/``tool`` 4×4 transforms;
    ``qlim`` (2×n: lower, upper, rad) when the arm has joint limits."""

    a: NDArray[np.float64]
    d: NDArray[np.float64]
    alpha: NDArray[np.float64]
    offset: NDArray[np.float64] = field(default=None)  # type: ignore[assignment]
    modified: bool = False
    base: NDArray[np.float64] = field(default=None)  # type: ignore[assignment]
    tool: NDArray[np.float64] = field(default=None)  # type: ignore[assignment]
    qlim: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        a = _vec(self.a, "a")
        n = a.size
        off = np.zeros(n) if self.offset is None else self.offset
        for name, val in (("a", a), ("d", self.d), ("alpha", self.alpha), ("offset", off)):
            v = _vec(val, name)
            if v.size != n:
                raise ValueError(f"DH.{name} has {v.size} entries, expected {n} (one per joint)")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "modified", bool(self.modified))
        object.__setattr__(self, "base", _transform(self.base, "DH.base"))
        object.__setattr__(self, "tool", _transform(self.tool, "DH.tool"))
        if self.qlim is not None:
            lim = np.array(self.qlim, dtype=float)
            if lim.shape != (2, n) or np.any(lim[0] >= lim[1]):
                raise ValueError(f"DH.qlim must be 2×{n} with lower < upper, got {lim.tolist()}")
            lim.setflags(write=False)
            object.__setattr__(self, "qlim", lim)

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.a.size)

    @cached_property
    def chain(self) -> Chain:
        """The chain form (:func:`chain_of`), converted once per arm (the table is read-only)."""
        return chain_of(self)

    @property
    def plain(self) -> bool:
        """Standard DH with no base or tool transform (what the generated kinematics take)."""
        return not self.modified and np.array_equal(self.base, np.eye(4)) \
            and np.array_equal(self.tool, np.eye(4))

    def _key(self) -> tuple[object, ...]:
        arrays = [getattr(self, k) for k in _FIELDS] + [self.base, self.tool]
        lim = None if self.qlim is None else tuple(self.qlim.ravel().tolist())
        return tuple(tuple(x.ravel().tolist()) for x in arrays) + (self.modified, lim)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, DH):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())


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


def link_transform(theta: float, d: float, a: float, alpha: float,
                   modified: bool = False) -> NDArray[np.float64]:
    """DH link transform as a 4×4 matrix: standard Rz(θ) Tz(d) Tx(a) Rx(α), or modified (Craig)
    Rx(α) Tx(a) Rz(θ) Tz(d)."""
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    if modified:
        return np.array([
            [ct, -st, 0.0, a],
            [st * ca, ct * ca, -sa, -sa * d],
            [st * sa, ct * sa, ca, ca * d],
            [0.0, 0.0, 0.0, 1.0],
        ])
    return np.array([
        [ct, -st * ca, st * sa, a * ct],
        [st, ct * ca, -ct * sa, a * st],
        [0.0, sa, ca, d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def _rz(theta: float) -> NDArray[np.float64]:
    c, s_ = np.cos(theta), np.sin(theta)
    return np.array([[c, -s_, 0.0, 0.0], [s_, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class Chain:
    """Any serial revolute chain in one form: T(q) = Π_j pre_j · Rz(q_j + offset_j) · post_j,
    joint j turning about z of the frame reached after pre_j. Standard and modified DH tables,
    base and tool transforms and URDF joints (origin, axis) all reduce to it."""

    pre: NDArray[np.float64]      # (n, 4, 4)
    post: NDArray[np.float64]     # (n, 4, 4)
    offset: NDArray[np.float64]   # (n,)
    qlim: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        off = _vec(self.offset, "offset")
        n = off.size
        for name in ("pre", "post"):
            M = np.array(getattr(self, name), dtype=float)
            if M.shape != (n, 4, 4):
                raise ValueError(f"Chain.{name} must be {n}×4×4 (one 4×4 a joint), got shape "
                                 f"{M.shape}")
            for j in range(n):
                _transform(M[j], f"Chain.{name}[{j}]")
            M.setflags(write=False)
            object.__setattr__(self, name, M)
        object.__setattr__(self, "offset", off)
        if self.qlim is not None:
            lim = np.array(self.qlim, dtype=float)
            if lim.shape != (2, n) or np.any(lim[0] >= lim[1]):
                raise ValueError(f"Chain.qlim must be 2×{n} with lower < upper, got "
                                 f"{lim.tolist()}")
            lim.setflags(write=False)
            object.__setattr__(self, "qlim", lim)

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.offset.size)

    @property
    def plain(self) -> bool:
        """Never: a chain is not a standard DH table (the generated kinematics need the
        chain form, see :func:`chain_of`)."""
        return False

    def _key(self) -> tuple[object, ...]:
        lim = None if self.qlim is None else tuple(self.qlim.ravel().tolist())
        return (tuple(self.pre.ravel().tolist()), tuple(self.post.ravel().tolist()),
                tuple(self.offset.tolist()), lim)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Chain):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())


def _tz(d: float) -> NDArray[np.float64]:
    T = np.eye(4)
    T[2, 3] = d
    return T


def chain_of(dh: DH) -> Chain:
    """The chain form of a DH table: standard link j = Rz(θ_j) · [Tz(d_j) Tx(a_j) Rx(α_j)],
    modified link j = [Rx(α_j) Tx(a_j)] · Rz(θ_j) · Tz(d_j); base first, tool last."""
    n = dh.n
    pre, post = np.tile(np.eye(4), (n, 1, 1)), np.tile(np.eye(4), (n, 1, 1))
    for j in range(n):
        fixed = link_transform(0.0, dh.d[j], dh.a[j], dh.alpha[j], dh.modified)
        if dh.modified:  # Rx(α) Tx(a) Rz(0) Tz(d) = pre · Tz(d)
            pre[j] = fixed @ np.linalg.inv(_tz(dh.d[j]))
            post[j] = _tz(dh.d[j])
        else:
            post[j] = fixed
    pre[0] = dh.base @ pre[0]
    post[-1] = post[-1] @ dh.tool
    return Chain(pre=pre, post=post, offset=np.array(dh.offset), qlim=dh.qlim)


def _as_chain(arm: DH | Chain) -> Chain:
    return arm.chain if isinstance(arm, DH) else arm


def _check_q(q: ArrayLike, n: int) -> NDArray[np.float64]:
    qa = np.asarray(q, dtype=float).reshape(-1)
    if qa.size != n:
        raise ValueError(f"q has {qa.size} entries, the robot has {n} joints")
    return qa


def _axes_and_tool(q: ArrayLike, arm: DH | Chain) -> tuple[list[NDArray[np.float64]],
                                                             NDArray[np.float64]]:
    """The frames in which each joint turns (about their z) and the tool pose, base frame."""
    c = _as_chain(arm)
    qa = _check_q(q, c.n)
    T = np.eye(4)
    axes = []
    for j in range(c.n):
        T = T @ c.pre[j]
        axes.append(T)
        T = T @ _rz(qa[j] + c.offset[j]) @ c.post[j]
    return axes, T


def fkine_all(q: ArrayLike, dh: DH | Chain = PUMA560) -> list[NDArray[np.float64]]:
    """DH frames 0..n in the base frame (``[base, base·T1, ...]``; the tool is not applied); for
    a :class:`Chain`, ``[I, frame after joint 1, ...]``, the last the tool pose."""
    if isinstance(dh, Chain):
        qa = _check_q(q, dh.n)
        T, frames = np.eye(4), [np.eye(4)]
        for j in range(dh.n):
            T = T @ dh.pre[j] @ _rz(qa[j] + dh.offset[j]) @ dh.post[j]
            frames.append(T)
        return frames
    qa = _check_q(q, dh.n)
    T = np.array(dh.base)
    out = [T]
    for j in range(dh.n):
        T = T @ link_transform(qa[j] + dh.offset[j], dh.d[j], dh.a[j], dh.alpha[j], dh.modified)
        out.append(T)
    return out


def fkine(q: ArrayLike, dh: DH | Chain = PUMA560) -> tuple[NDArray[np.float64],
                                                          NDArray[np.float64]]:
    """End-effector (tool) pose ``(R_r (3,3), x_r (3,))`` in the base frame."""
    T = _axes_and_tool(q, dh)[1]
    return T[:3, :3].copy(), T[:3, 3].copy()


def jacob0(q: ArrayLike, dh: DH | Chain = PUMA560) -> NDArray[np.float64]:
    """Base-frame geometric Jacobian (6×n) of the tool point, rows ``[v; ω]``, all joints
    revolute, each turning about the z axis of its frame (:class:`Chain`)."""
    axes, T = _axes_and_tool(q, dh)
    p_e = T[:3, 3]
    J = np.zeros((6, len(axes)))
    for j, Tj in enumerate(axes):
        z = Tj[:3, 2]
        J[:3, j] = np.cross(z, p_e - Tj[:3, 3])
        J[3:, j] = z
    return J
