"""A serial revolute chain from a URDF file (parsed by yourdfpy, the ``robots`` extra).

Each URDF joint moves its child by ``origin · Rot(axis, q)``. With R_a a rotation taking z onto
the axis, Rot(axis, q) = R_a Rz(q) R_aᵀ, so joint j contributes pre_j = (fixed joints since the
previous one) · origin_j · R_a and post_j = R_aᵀ to the :class:`~vsgen.runtime.model.kinematics.Chain`
form; fixed joints after the last moving one form the tool transform.
"""
from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vsgen.runtime.model.kinematics import Chain

__all__ = ["URDFError", "chain_from_joints", "chain_from_urdf", "align_z"]

MOVING = ("revolute", "continuous")


class URDFError(ValueError):
    """The URDF cannot be read as a serial revolute chain; the message names the joint or link."""


def align_z(axis: ArrayLike) -> NDArray[np.float64]:
    """A 4×4 rotation whose z column is the unit vector along ``axis``."""
    z = np.asarray(axis, float).reshape(3)
    norm = np.linalg.norm(z)
    if not np.isfinite(norm) or norm < 1e-12:
        raise URDFError(f"joint axis {z.tolist()} is not a direction")
    z = z / norm
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    return T


def chain_from_joints(kinds: Sequence[str], origins: Sequence[ArrayLike],
                      axes: Sequence[ArrayLike], limits: Sequence[tuple[float, float] | None],
                      names: Sequence[str]) -> Chain:
    """The chain of joints listed from the base to the tip (``kinds`` "fixed" or revolute)."""
    pre, post, lim = [], [], []
    pending = np.eye(4)
    for kind, origin, axis, limit, name in zip(kinds, origins, axes, limits, names, strict=True):
        origin_T = np.asarray(origin, float).reshape(4, 4)
        if kind == "fixed":
            pending = pending @ origin_T
            continue
        if kind not in MOVING:
            raise URDFError(f"joint {name!r} is {kind}: only revolute chains are supported")
        A = align_z(axis)
        pre.append(pending @ origin_T @ A)
        post.append(A.T.copy())
        lim.append(limit if limit is not None else (-np.inf, np.inf))
        pending = np.eye(4)
    if not pre:
        raise URDFError("the chain has no revolute joint")
    post[-1] = post[-1] @ pending
    qlim = np.array(lim, float).T
    return Chain(pre=np.array(pre), post=np.array(post), offset=np.zeros(len(pre)),
                 qlim=None if not np.all(np.isfinite(qlim)) else qlim)


def chain_from_urdf(path: str | os.PathLike[str], base_link: str, tip_link: str) -> Chain:
    """The revolute chain from ``base_link`` to ``tip_link`` of the URDF at ``path``."""
    try:
        import yourdfpy  # optional: the robots extra
    except ImportError:
        raise URDFError("reading a URDF needs yourdfpy: pip install 'vsgen[robots]'") from None
    try:
        robot = yourdfpy.URDF.load(os.fspath(path), load_meshes=False, build_scene_graph=False,
                                   build_collision_scene_graph=False)
    except Exception as e:   # the parser raises many kinds
        raise URDFError(f"cannot read {os.fspath(path)!r} as URDF: {e}") from None
    by_child = {j.child: j for j in robot.robot.joints}
    links = {link.name for link in robot.robot.links}
    for role, link in (("base_link", base_link), ("tip_link", tip_link)):
        if link not in links:
            raise URDFError(f"{role} {link!r} is not a link of the URDF (links: "
                            f"{', '.join(sorted(links))})")
    joints, link = [], tip_link
    while link != base_link:
        if link not in by_child:
            raise URDFError(f"tip_link {tip_link!r} is not below base_link {base_link!r}")
        joints.append(by_child[link])
        link = by_child[link].parent
    joints.reverse()
    return chain_from_joints(
        [j.type for j in joints],
        [np.eye(4) if j.origin is None else j.origin for j in joints],
        [np.array([1.0, 0.0, 0.0]) if j.axis is None else j.axis for j in joints],
        [None if j.limit is None or j.limit.lower is None or j.limit.upper is None
         or j.type == "continuous" else (float(j.limit.lower), float(j.limit.upper))
         for j in joints],
        [j.name for j in joints])
