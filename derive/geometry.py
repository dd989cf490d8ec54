"""Camera configurations, each defined once by its geometry m̄_i(R_r, x_r; unknowns).

Everything else (rates, B1, C1, Π, W1/W2/W3, Θ, F1) is computed from ``mbar`` by the engine.
Each configuration also carries the closed forms of ṁ̄_i the paper printed and the corrected
one, used only by verification to show the erratum (docs/errata-background.md#erratum-1), never by the derivation.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeAlias

import symengine as se

from .symbols import skew

Vec: TypeAlias = se.DenseMatrix
MbarFn = Callable[[se.DenseMatrix, se.DenseMatrix, Vec, Vec, Vec], Vec]
RateFn = Callable[[se.DenseMatrix, se.DenseMatrix, Vec, Vec, Vec, Vec], Vec]


def _hstack(a: se.DenseMatrix, b: se.DenseMatrix) -> se.DenseMatrix:
    return se.DenseMatrix([[a[i, j] for j in range(a.cols)] + [b[i, j] for j in range(b.cols)]
                           for i in range(a.rows)])


@dataclass(frozen=True)
class Configuration:
    """A camera configuration: its name and the geometry of one feature point."""

    name: str
    title: str
    mbar: MbarFn                     # (R_c, R_r, x_r, p_c, x_i) -> m̄_i
    roles: dict[str, str]            # what p_c and x_p mean in this configuration
    printed_rate: RateFn | None      # the paper's ṁ̄_i as printed, (R_c, R_r, x_r, x_i, p_c, ν)
    corrected_rate: RateFn           # the corrected closed form (docs/errata-background.md#erratum-1)


def _in_hand_mbar(R_c: Vec, R_r: Vec, x_r: Vec, p_c: Vec, x_i: Vec) -> Vec:
    """Eq. (29): m̄_i = R_c [R_rᵀ (x_pi − x_r) + p_c]."""
    return R_c * (R_r.T * (x_i - x_r) + p_c)


def _in_hand_printed(R_c: Vec, R_r: Vec, x_r: Vec, x_i: Vec, p_c: Vec, nu: Vec) -> Vec:
    """Eq. (10) as printed: R_c [−R_r, S(R_r (x_pi − x_r))] J_r u."""
    return R_c * _hstack(-R_r, skew(R_r * (x_i - x_r))) * nu


def _in_hand_corrected(R_c: Vec, R_r: Vec, x_r: Vec, x_i: Vec, p_c: Vec, nu: Vec) -> Vec:
    """Corrected (10): R_c R_rᵀ [−I, S(x_pi − x_r)] J_r u with the base-frame J_r."""
    return R_c * R_r.T * _hstack(-se.eye(3), skew(x_i - x_r)) * nu


def _fixed_mbar(R_c: Vec, R_r: Vec, x_r: Vec, p_c: Vec, x_i: Vec) -> Vec:
    """Fixed camera: m̄_i = R_c (x_r + R_r s_i − x_c)."""
    return R_c * (x_r + R_r * x_i - p_c)


def _fixed_corrected(R_c: Vec, R_r: Vec, x_r: Vec, x_i: Vec, p_c: Vec, nu: Vec) -> Vec:
    """ṁ̄_i = R_c [I, −S(R_r s_i)] J_r u (docs/conventions.md#fixed-camera)."""
    return R_c * _hstack(se.eye(3), -skew(R_r * x_i)) * nu


CAMERA_IN_HAND = Configuration(
    name="camera_in_hand",
    title="camera-in-hand (eq. 29)",
    mbar=_in_hand_mbar,
    roles={"R_c": "EE -> camera rotation", "p_c": "offset of eq. (29), EE frame",
           "x_p": "target points, base frame"},
    printed_rate=_in_hand_printed,
    corrected_rate=_in_hand_corrected,
)

FIXED_CAMERA = Configuration(
    name="fixed_camera",
    title="fixed camera (derived; the paper only names it)",
    mbar=_fixed_mbar,
    roles={"R_c": "base -> camera rotation", "p_c": "camera centre x_c, base frame",
           "x_p": "feature points s_i, EE frame"},
    printed_rate=None,
    corrected_rate=_fixed_corrected,
)

CONFIGURATIONS: dict[str, Configuration] = {c.name: c for c in (CAMERA_IN_HAND, FIXED_CAMERA)}
