"""Pin-hole camera model (eq. 5, 29) and small rotation helpers, numpy only.

``project`` covers both configurations with one name per role (docs/conventions.md#data-conventions):

* ``"camera_in_hand"`` (eq. 29): m̄_i = R_c (R_rᵀ (x_pi − x_r) + p_c); ``R_c`` rotates EE
  coordinates into camera coordinates, ``p_c`` is the EE-frame offset of (29), ``x_p`` the target
  points in the base frame.
* ``"fixed_camera"``: m̄_i = R_c (x_r + R_r s_i − x_c); ``R_c`` rotates base coordinates into
  camera coordinates, ``p_c`` is the camera centre x_c in the base frame, ``x_p`` holds the
  feature points s_i in the EE frame.

Then z_i = m̄_i[2] and p_i = Ā m̄_i / z_i, stacked as p = [u1, v1, u2, v2, ...].
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["CONFIGURATIONS", "A_bar", "mbar", "camera_frame", "project", "rotation", "rotx", "roty", "rotz",
           "is_rotation"]

CONFIGURATIONS = ("camera_in_hand", "fixed_camera")


def A_bar(fku: float, fkv: float, u0: float, v0: float, phi: float = np.pi / 2) -> NDArray[np.float64]:
    """Truncated calibration matrix Ā of eq. (5); ``phi`` (radians) is the angle between the axes."""
    return np.array([
        [fku, fku * np.cos(phi) / np.sin(phi), u0],
        [0.0, fkv / np.sin(phi), v0],
    ])


def mbar(configuration: str, R_c: ArrayLike, p_c: ArrayLike, x_p: ArrayLike,
         R_r: ArrayLike, x_r: ArrayLike) -> NDArray[np.float64]:
    """Camera-frame coordinates m̄ (3, N) of the feature points, one column each."""
    R_c = np.asarray(R_c, dtype=float)
    p_c = np.asarray(p_c, dtype=float).reshape(3, 1)
    R_r = np.asarray(R_r, dtype=float)
    x_r = np.asarray(x_r, dtype=float).reshape(3, 1)
    X = np.asarray(x_p, dtype=float)
    if X.ndim != 2 or X.shape[0] != 3:
        raise ValueError(f"x_p must have shape (3, N), got {X.shape}")
    if configuration == "camera_in_hand":
        return R_c @ (R_r.T @ (X - x_r) + p_c)
    if configuration == "fixed_camera":
        return R_c @ (x_r + R_r @ X - p_c)
    raise ValueError(f"configuration must be one of {CONFIGURATIONS}, got {configuration!r}")


def camera_frame(configuration: str, R_c: ArrayLike, p_c: ArrayLike, R_r: ArrayLike,
                 x_r: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The camera's base->camera rotation and its centre in the base frame: camera-in-hand (29)
    R_c R_rᵀ and x_r − R_r p_c (where m̄ = 0); fixed camera R_c and p_c (= x_c)."""
    R_c, p_c = np.asarray(R_c, float), np.asarray(p_c, float).reshape(3)
    if configuration == "camera_in_hand":
        R_r = np.asarray(R_r, float)
        return R_c @ R_r.T, np.asarray(x_r, float).reshape(3) - R_r @ p_c
    if configuration == "fixed_camera":
        return R_c, p_c
    raise ValueError(f"configuration must be one of {CONFIGURATIONS}, got {configuration!r}")


def project(configuration: str, A_bar: ArrayLike, R_c: ArrayLike, p_c: ArrayLike, x_p: ArrayLike,
            R_r: ArrayLike, x_r: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pixels ``p`` (2N,) stacked [u1, v1, ...] and depths ``z`` (N,) of the feature points."""
    m = mbar(configuration, R_c, p_c, x_p, R_r, x_r)
    z = m[2].copy()
    pix = np.asarray(A_bar, dtype=float) @ m / z
    return pix.T.reshape(-1), z


def rotation(axis: ArrayLike, angle: float) -> NDArray[np.float64]:
    """Rotation by ``angle`` (radians) about ``axis`` (normalised here), Rodrigues' formula."""
    k = np.asarray(axis, dtype=float).reshape(3)
    nk = np.linalg.norm(k)
    if not nk > 0:
        raise ValueError("rotation axis must be a nonzero 3-vector")
    k = k / nk
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


def rotx(angle: float) -> NDArray[np.float64]:
    """Rotation about x by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def roty(angle: float) -> NDArray[np.float64]:
    """Rotation about y by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotz(angle: float) -> NDArray[np.float64]:
    """Rotation about z by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def is_rotation(R: ArrayLike, tol: float = 1e-9) -> bool:
    """True if ``R`` is a finite 3×3 matrix with RᵀR = I and det R = +1 within ``tol``."""
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        return False
    return bool(np.max(np.abs(R.T @ R - np.eye(3))) <= tol and abs(np.linalg.det(R) - 1.0) <= tol)
