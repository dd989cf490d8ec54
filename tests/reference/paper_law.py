"""The paper's control and update laws written from the printed equations in plain numpy.

Nothing here uses the derivation: the geometry is (29) for the camera in hand and
m̄_i = R_c (x_r + R_r s_i − x_c) for the fixed camera, the kinematics a standard-DH chain, and
time derivatives are central differences of that geometry. The only thing taken from the
implementation is the chart Θ(Ā, R_c, p_c, x_p) (``theta_of``), which fixes the order of the
entries of Θ; every matrix the law needs is then recovered from its defining property:

* numerators and depths are linear in Θ (32)–(33): n_i = W1Θ1i, z_i = W2Θ2i, so N and Zd with
  n = NΘ, z = ZdΘ are fitted by least squares over many random unknowns at the given pose;
* p̂_i = W1Θ̂1i / W2Θ̂2i (36); W̄_i Θ' = W1Θ'1i − p̂_i W2Θ'2i, from the corrected (38) and (43);
* W3(u)Θ = Zė + ½Że = ṅ − ż (p + p_d)/2 per point (20)–(21), so W3 is fitted from the rates
  of n and z along ν = J_r u, and Π̂ e_j = W3(e_j) Θ̂;
* u = −kΠ̂ᵀe (27); Θ̂̇ = Γ(αW̄ᵀp̃ + W3ᵀe) (44) without projection; Γ̇ = −2ΓW̄ᵀW̄Γ (49).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

H = 1e-6          # central-difference step (s) for the rates along ν


def dh_fkine(q: np.ndarray, a, d, alpha, offset) -> tuple[np.ndarray, np.ndarray]:
    """End-effector rotation and origin in the base frame of a standard-DH chain."""
    T = np.eye(4)
    for qi, ai, di, al, off in zip(q, a, d, alpha, offset, strict=False):
        th = qi + off
        ct, st, ca, sa = np.cos(th), np.sin(th), np.cos(al), np.sin(al)
        T = T @ np.array([[ct, -st * ca, st * sa, ai * ct], [st, ct * ca, -ct * sa, ai * st],
                          [0, sa, ca, di], [0, 0, 0, 1]])
    return T[:3, :3], T[:3, 3]


def dh_jacob0(q: np.ndarray, dh) -> np.ndarray:
    """Base-frame geometric Jacobian [v; ω] by central differences of ``dh_fkine``."""
    J = np.zeros((6, len(q)))
    for j in range(len(q)):
        dq = np.zeros(len(q))
        dq[j] = H
        Rp, xp = dh_fkine(q + dq, *dh)
        Rm, xm = dh_fkine(q - dq, *dh)
        R, _ = dh_fkine(q, *dh)
        Wx = (Rp - Rm) / (2 * H) @ R.T          # S(ω)
        J[:3, j] = (xp - xm) / (2 * H)
        J[3:, j] = [Wx[2, 1], Wx[0, 2], Wx[1, 0]]
    return J


def mbar(config: str, A_bar, R_c, p_c, x_p, R_r, x_r) -> np.ndarray:
    """Camera-frame points (3×N): (29) in hand; R_c (x_r + R_r s_i − x_c) for the fixed camera."""
    if config == "camera_in_hand":
        return R_c @ (R_r.T @ (x_p - x_r[:, None]) + p_c[:, None])
    return R_c @ (x_r[:, None] + R_r @ x_p - p_c[:, None])


def numerators_depths(config: str, phys, R_r, x_r) -> tuple[np.ndarray, np.ndarray]:
    """n = [Ā m̄_1; Ā m̄_2; ...] (2N) and z (N)."""
    A_bar, R_c, p_c, x_p = phys
    m = mbar(config, A_bar, R_c, p_c, x_p, R_r, x_r)
    return (A_bar @ m).T.ravel(), m[2]


def skew_exp(w: np.ndarray) -> np.ndarray:
    a = float(np.linalg.norm(w))
    if a == 0.0:
        return np.eye(3)
    k = w / a
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


@dataclass
class PoseMaps:
    """The linear maps at one pose: n = NΘ, z = ZdΘ, and their rates along each ν = e_j."""

    N: np.ndarray          # 2N × p
    Zd: np.ndarray         # N × p
    dN: np.ndarray         # 6 × 2N × p
    dZd: np.ndarray        # 6 × N × p


def fit_pose_maps(config: str, theta_of: Callable, random_phys: Callable, R_r, x_r,
                  rng, n_samples: int) -> tuple[PoseMaps, float]:
    """Least-squares fit of the maps from random unknowns; returns them and the fit residual."""
    thetas, targets = [], []
    for _ in range(n_samples):
        phys = random_phys(rng)
        n0, z0 = numerators_depths(config, phys, R_r, x_r)
        rates = []
        for j in range(6):
            nu = np.zeros(6)
            nu[j] = 1.0
            (np_, zp), (nm, zm) = (numerators_depths(config, phys, skew_exp(s * H * nu[3:]) @ R_r,
                                                     x_r + s * H * nu[:3]) for s in (1, -1))
            rates.append(np.concatenate([(np_ - nm), (zp - zm)]) / (2 * H))
        thetas.append(theta_of(*phys))
        targets.append(np.concatenate([n0, z0] + rates))
    A, B = np.array(thetas), np.array(targets)
    scale = np.linalg.norm(A, axis=0)
    X = np.linalg.lstsq(A / scale, B, rcond=None)[0] / scale[:, None]
    resid = float(np.max(np.abs(A @ X - B)) / np.max(np.abs(B)))
    M = X.T                                   # rows: targets, columns: Θ entries
    n2 = len(n0)
    n1 = n2 // 2
    blocks = [M[k * (n2 + n1):(k + 1) * (n2 + n1)] for k in range(7)]
    maps = PoseMaps(N=blocks[0][:n2], Zd=blocks[0][n2:], dN=np.array([b[:n2] for b in blocks[1:]]),
                    dZd=np.array([b[n2:] for b in blocks[1:]]))
    return maps, resid


def paper_step(maps: PoseMaps, J_r, p, p_d, theta_hat, Gamma, k, alpha) -> dict:
    """u (27), p̂ (36), W̄ (38)/(43), W3 and Π̂ (20)–(21), Θ̂̇ (44) unprojected, Γ̇ (49)."""
    n_hat, z_hat = maps.N @ theta_hat, maps.Zd @ theta_hat
    p_hat = n_hat / np.repeat(z_hat, 2)
    Wbar = maps.N - p_hat[:, None] * np.repeat(maps.Zd, 2, axis=0)
    mid = (p + p_d) / 2

    def W3_nu(nu: np.ndarray) -> np.ndarray:
        dN = np.tensordot(nu, maps.dN, axes=1)
        dZ = np.tensordot(nu, maps.dZd, axes=1)
        return dN - mid[:, None] * np.repeat(dZ, 2, axis=0)

    Pi_hat = np.column_stack([W3_nu(J_r[:, j]) @ theta_hat for j in range(J_r.shape[1])])
    e = p - p_d
    u = -k * Pi_hat.T @ e
    W3 = W3_nu(J_r @ u)
    theta_dot = Gamma @ (alpha * Wbar.T @ (p - p_hat) + W3.T @ e)
    Gamma_dot = -2.0 * Gamma @ Wbar.T @ Wbar @ Gamma
    return {"u": u, "p_hat": p_hat, "z_hat": z_hat, "theta_dot": theta_dot,
            "Gamma_dot": Gamma_dot, "Pi_hat": Pi_hat, "Wbar": Wbar, "W3": W3}
