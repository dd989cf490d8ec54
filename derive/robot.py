"""Robot kinematics from a standard DH table, built in CasADi (the runtime's plant).

Conventions (NOTES §1, Corke): standard Denavit–Hartenberg, no base or tool transform;
``fkine`` returns R_r (columns = EE axes in the base frame) and x_r; ``jacob0`` is the
base-frame geometric Jacobian with rows [v; ω], so that dR_r/dt = S(ω) R_r.
"""
from __future__ import annotations

import casadi as ca

N_JOINTS = 6


def _link(theta, d, a, alpha) -> ca.SX:
    ct, st, ca_, sa = ca.cos(theta), ca.sin(theta), ca.cos(alpha), ca.sin(alpha)
    return ca.vertcat(
        ca.horzcat(ct, -st * ca_, st * sa, a * ct),
        ca.horzcat(st, ct * ca_, -ct * sa, a * st),
        ca.horzcat(0, sa, ca_, d),
        ca.horzcat(0, 0, 0, 1),
    )


def frames(q, a, d, alpha, offset) -> list:
    """Homogeneous transforms T_0, T_1, ..., T_n of the frames along the chain."""
    T = ca.SX.eye(4)
    out = [T]
    for j in range(N_JOINTS):
        T = ca.mtimes(T, _link(q[j] + offset[j], d[j], a[j], alpha[j]))
        out.append(T)
    return out


def fkine(q, a, d, alpha, offset):
    """(R_r, x_r) of the end effector."""
    T = frames(q, a, d, alpha, offset)[-1]
    return T[:3, :3], T[:3, 3]


def jacob0(q, a, d, alpha, offset) -> ca.SX:
    """6×n base-frame geometric Jacobian, rows [v; ω], revolute joints."""
    Ts = frames(q, a, d, alpha, offset)
    x_e = Ts[-1][:3, 3]
    cols = []
    for j in range(N_JOINTS):
        z, o = Ts[j][:3, 2], Ts[j][:3, 3]
        cols.append(ca.vertcat(ca.cross(z, x_e - o), z))
    return ca.horzcat(*cols)


def functions() -> dict[str, ca.Function]:
    """CasADi Functions ``fkine(q, a, d, alpha, offset) -> R_r, x_r`` and ``jacob0(...) -> J_r``."""
    q, a, d, alpha, offset = (ca.SX.sym(n, N_JOINTS) for n in ("q", "a", "d", "alpha", "offset"))
    R, x = fkine(q, a, d, alpha, offset)
    J = jacob0(q, a, d, alpha, offset)
    names = ["q", "a", "d", "alpha", "offset"]
    return {
        "fkine": ca.Function("fkine", [q, a, d, alpha, offset], [ca.densify(R), ca.densify(x)],
                             names, ["R_r", "x_r"]),
        "jacob0": ca.Function("jacob0", [q, a, d, alpha, offset], [ca.densify(J)], names, ["J_r"]),
    }


PUMA560 = {
    "a": [0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0],
    "d": [0.0, 0.0, 0.15005, 0.4318, 0.0, 0.0],
    "alpha": [ca.pi / 2, 0.0, -ca.pi / 2, ca.pi / 2, -ca.pi / 2, 0.0],
    "offset": [0.0] * 6,
}
