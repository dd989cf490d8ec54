"""`vsgen verify`: every identity proved symbolically, checked at random states, and Πu
checked against finite differences of the true geometry on a PUMA 560 (conventions: docs/conventions.md).

An erratum is a check whose expected outcome is failure: it passes when the paper's printed
form is refuted by a large residual.
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import symengine as se

from .errors import VerificationError
from .geometry import CONFIGURATIONS
from .identities import Identity, identities
from .model import Model
from .robot import N_JOINTS, PUMA560, dh_chain, random_chain
from .robot import functions as robot_functions
from .sampling import sample_state
from .verify_eval import FastEvaluator
from .verify_laws import law_identities

NUMERIC_TOL = 1e-10
FD_TOL = 1e-8
REFUTED = 1e-3          # a printed form is refuted when its residual exceeds this
RANK_TOL = 1e-10        # singular values below this fraction of the largest count as zero
PE_DECAY = 1e-3         # (50) fails when λmin of the last window is below this × the first


@dataclass
class CheckResult:
    identity: str
    equation: str
    configuration: str
    method: str
    residual: float
    passed: bool
    expected: str

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["passed"] = bool(self.passed)
        d["residual"] = float(self.residual) if self.residual == self.residual else None
        return d


def relative_residual(lhs: np.ndarray, rhs: np.ndarray) -> float:
    scale = max(np.max(np.abs(lhs)), np.max(np.abs(rhs)), 1e-300)
    return float(np.max(np.abs(lhs - rhs)) / scale)


def prove(ident: Identity, engine: str = "symengine") -> bool:
    """Symbolic proof: every cleared difference expands to zero in the chosen engine."""
    if engine == "sympy":
        import sympy

        def zero(e: Any) -> bool:
            if isinstance(e, tuple):
                a, b = (sympy.sympify(v) for v in e)
                return bool(sympy.expand(a - b) == 0)
            return bool(sympy.expand(sympy.sympify(e)) == 0)
    else:
        def zero(e: Any) -> bool:
            return bool(se.expand(e[0] - e[1] if isinstance(e, tuple) else e) == 0)
    return all(zero(e) for e in ident.cleared or [])


def _expected(ident: Identity) -> str:
    if ident.holds:
        return "holds"
    return f"fails (erratum {ident.erratum})"


def check_model(m: Model, n_states: int = 50, seed: int = 0, engine: str = "symengine",
                ev: FastEvaluator | None = None) -> list[CheckResult]:
    """Symbolic and numeric checks of every identity of one configuration."""
    ev = ev or FastEvaluator(m)
    rng = np.random.default_rng(seed)
    states = [sample_state(m, ev, rng) for _ in range(n_states)]
    vectors = np.array([st["vector"] for st in states])
    out = []
    for ident in identities(m) + law_identities(m):   # the paper's, then the laws'
        exp = _expected(ident)
        if ident.cleared is not None and ident.holds:
            ok = prove(ident, engine)
            out.append(CheckResult(ident.identity, ident.equation, m.config.name,
                                   f"symbolic proof ({engine})", 0.0 if ok else float("nan"), ok, exp))
        lhs = ev.many(ident.lhs, vectors)               # every state at once
        rhs = ev.many([se.sympify(v) for v in ident.rhs], vectors)
        worst = max(relative_residual(a, b) if any(v != 0 for v in ident.lhs)
                    else float(np.max(np.abs(a))) for a, b in zip(lhs, rhs, strict=True))
        ok = worst <= NUMERIC_TOL if ident.holds else worst > REFUTED
        out.append(CheckResult(ident.identity, ident.equation, m.config.name,
                               f"numeric, {n_states} random states", worst, ok, exp))
    out += structural_checks(m, ev, states, rng)
    return out


def structural_checks(m: Model, ev: FastEvaluator, states: list[dict[str, Any]],
                      rng: np.random.Generator) -> list[CheckResult]:
    """Counts, the Lyapunov derivative and the excitation conditions: errata 6, 7 and 8."""
    cfg, par, n = m.config.name, m.param, m.n_points
    out = []
    zero_cols = [par.entries[j].name for j in range(m.p)
                 if all(m.W3[r, j] == 0 for r in range(2 * n))]
    ok = len(zero_cols) == 3 and all("pc1" in z for z in zero_cols)
    out.append(CheckResult(f"W3 uses {m.p - len(zero_cols)} of p = {m.p} entries; zero columns: "
                           + ", ".join(zero_cols), "(21), Remark 5", cfg, "structural (symbolic)",
                           float(len(zero_cols)), ok, "fails (erratum 6)"))

    # Lyapunov derivative along (27), (44) without projection, (48): erratum 7
    Pi_hat = m.Pi_nu_of(se.DenseMatrix(m.p, 1, list(m.theta_hat)))
    worst, k = 0.0, 0.3
    sts = states[:20]
    vectors = np.array([st["vector"] for st in sts])      # each matrix at every state at once
    Wbs = ev.many(m.Wbar, vectors).reshape(-1, 2 * n, m.p)
    Phs = ev.many(Pi_hat, vectors).reshape(-1, 2 * n, 6)
    p_hats = ev.many(list(m.s.p_hat), vectors)
    us = [-k * Ph.T @ (st["p"] - st["p_d"]) for Ph, st in zip(Phs, sts, strict=True)]
    W3us = ev.many(m.W3, np.array([_set_nu(st["vector"], ev, m, u) for st, u
                                   in zip(sts, us, strict=True)])).reshape(-1, 2 * n, m.p)
    for st, Wb, Ph, W3u, p_hat in zip(sts, Wbs, Phs, W3us, p_hats, strict=True):
        e = st["p"] - st["p_d"]                 # W3u: ν = J_r u; J_r = I here without loss
        tt = st["theta"] - st["theta_hat"]
        p_tilde = st["p"] - p_hat
        alpha = 1.5 * np.max(np.abs(st["z"]))
        Pi_u = W3u @ st["theta"]
        Vdot = e @ Pi_u - tt @ (alpha * Wb.T @ p_tilde + W3u.T @ e) + np.sum((Wb @ tt) ** 2)
        zz = np.repeat(st["z"], 2)
        closed = -k * np.sum((Ph.T @ e) ** 2) - np.sum((alpha / zz - 1) * (Wb @ tt) ** 2)
        worst = max(worst, abs(Vdot - closed) / max(abs(Vdot), abs(closed)))
    out.append(CheckResult("dV/dt = −k|Π̂ᵀe|² − Σ(α/z_i − 1)(W̄Θ̃)²: α > max z_i suffices",
                           "(27), (44)-(49), Thm 1", cfg, "numeric, 20 random states", worst,
                           worst <= NUMERIC_TOL, "holds (erratum 7)"))

    out.append(identifiability_check(m, ev, states[0], rng))
    out.append(excitation_check(m, ev, states))
    return out


def identifiability_check(m: Model, ev: FastEvaluator, st0: dict[str, Any], rng: np.random.Generator,
                          n_poses: int = 60) -> CheckResult:
    """(51): ∫W̄ᵀW̄ at Θ̂ = Θ over ``n_poses`` random poses has rank p − 1, its null vector along Θ.

    The rank is read from the singular values of the stacked W̄ rows with unit-norm columns:
    rank SᵀS = rank S, the column scaling is a congruence, and it avoids squaring a condition
    number that already reaches 1e7 (the Gram matrix would push the gap below round-off).
    """
    n, vectors = m.n_points, []
    for _ in range(n_poses):
        st = sample_state(m, ev, rng, physical=st0["phys"])
        vec = st["vector"].copy()
        off = len(vec) - m.p
        vec[off:] = st["theta"]
        vec[off - 2 * n: off] = st["p"]
        vectors.append(vec)
    S = ev.many(m.Wbar, np.array(vectors)).reshape(-1, m.p)     # the poses' rows stacked
    scale = np.linalg.norm(S, axis=0)
    _, sv, Vt = np.linalg.svd(S / scale)
    rel = sv / sv[0]
    rank = int(np.sum(rel > RANK_TOL))
    null = Vt[-1] / scale
    align = abs(null @ st0["theta"]) / (np.linalg.norm(null) * np.linalg.norm(st0["theta"]))
    ok = rank == m.p - 1 and rel[-2] > 1e3 * RANK_TOL and 1 - align < 1e-8
    return CheckResult(f"rank ∫W̄ᵀW̄ = {rank} of {m.p} under rich motion, null vector ∥ Θ "
                       f"(|cos| = {align:.12f}; σ_p−1/σ_1 = {rel[-2]:.1e}, σ_p/σ_1 = {rel[-1]:.1e})",
                       "(51)", m.config.name, f"numeric, {n_poses} random poses", 1 - align, ok,
                       "fails (erratum 8)")


def excitation_check(m: Model, ev: FastEvaluator, states: list[dict[str, Any]],
                     motion: str = "regulation") -> CheckResult:
    """(50) along a motion that stops: λmin of ∫Π̂Π̂ᵀ over a sliding window decays to 0.

    The pose converges to a goal along a decaying multi-frequency motion (envelope e^{-t},
    12 s, one window = 1 s); p_d is the image at the goal and Θ̂ is fixed. While the camera moves, Π̂ changes and the
    window integral has full rank 2N; once it stops, the integrand is one matrix of rank ≤ 6.
    ``motion="persistent"`` keeps the motion going (a test shows the row then fails).
    """
    first, last = window_lambda_min(m, ev, states, motion)
    ratio = last / first
    kind = "converging" if motion == "regulation" else "persistent"
    return CheckResult(f"λmin/λmax of ∫_window Π̂Π̂ᵀ ({2 * m.n_points}×{2 * m.n_points}) along a "
                       f"{kind} motion: {first:.2e} (first 1 s) → {last:.2e} (last 1 s)",
                       "(50)", m.config.name, f"numeric, {motion} trajectory, 12 s",
                       ratio, ratio < PE_DECAY, "fails (erratum 8)")


def window_lambda_min(m: Model, ev: FastEvaluator, states: list[dict[str, Any]], motion: str = "regulation",
                      duration: float = 12.0, dt: float = 0.05) -> tuple[float, float]:
    """λmin of ∫Π̂Π̂ᵀ dt (scaled by its largest eigenvalue) over the first and last 1 s window."""
    st0 = next((s for s in states if np.min(s["z"]) > 0.1), states[0])
    n, phys = m.n_points, st0["phys"]
    Pi_hat = m.Pi_nu_of(se.DenseMatrix(m.p, 1, list(m.theta_hat)))
    R_d, x_d = st0["R_r"], st0["x_r"]
    d_rot, d_pos = np.array([0.30, -0.25, 0.35]), np.array([0.10, 0.08, -0.12])
    idx = {k: ev.symbols.index(getattr(m.s, k)[0]) for k in ("p_d", "p_hat")}
    goal = sample_state(m, ev, np.random.default_rng(0), physical=phys, R_r=R_d, x_r=x_d,
                        nu=np.zeros(6))
    times = np.arange(0.0, duration + dt / 2, dt)
    vectors = []
    for t in times:
        decay = np.exp(-t) if motion == "regulation" else 1.0
        wave = np.array([np.cos(4 * t), np.sin(5 * t), np.cos(3 * t)])
        R, x = R_d @ _expm_so3(d_rot * decay * wave), x_d + d_pos * decay * wave[::-1]
        st = sample_state(m, ev, np.random.default_rng(0), physical=phys, R_r=R, x_r=x,
                          nu=np.zeros(6))
        vec = st["vector"]
        vec[idx["p_d"]: idx["p_d"] + 2 * n] = goal["p"]
        vec[-m.p:] = st0["theta_hat"]
        vec[idx["p_hat"]: idx["p_hat"] + 2 * n] = _p_hat(ev, vec, n)
        vectors.append(vec)
    integrand = [P @ P.T for P in ev.many(Pi_hat, np.array(vectors)).reshape(-1, 2 * n, 6)]
    per_window = int(round(1.0 / dt))
    lam = []
    for block in (integrand[:per_window], integrand[-per_window:]):
        w = np.linalg.eigvalsh(np.sum(block, axis=0) * dt)
        lam.append(max(w[0], 0.0) / w[-1])     # a round-off negative λmin is 0
    return lam[0], lam[1]


def _p_hat(ev: FastEvaluator, vec: np.ndarray, n: int) -> np.ndarray:
    st = {"vector": vec}
    out: np.ndarray = ev(ev.n_hat, st) / np.repeat(ev(ev.z_hat, st), 2)
    return out


def _expm_so3(w: np.ndarray) -> np.ndarray:
    """Rodrigues: the rotation exp(S(w))."""
    a = float(np.linalg.norm(w))
    if a < 1e-15:
        return np.eye(3)
    k = w / a
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    R: np.ndarray = np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K
    return R


def _set_nu(vec: np.ndarray, ev: FastEvaluator, m: Model, nu: np.ndarray) -> np.ndarray:
    v = vec.copy()
    i = ev.symbols.index(m.s.nu[0])
    v[i: i + 6] = nu
    return v


def finite_difference_check(m: Model, n_configs: int = 20, seed: int = 1,
                            n_joints: int = N_JOINTS,
                            ev: FastEvaluator | None = None) -> CheckResult:
    """Πu = W3Θ against a 5-point finite difference of Zė + ½Że along q̇ = u, through the
    generated chain kinematics: a PUMA 560 for 6 joints, else a random chain of ``n_joints``."""
    ev = ev or FastEvaluator(m)
    rng = np.random.default_rng(seed)
    f = robot_functions(n_joints)
    if n_joints == 6:
        arm, what = dh_chain(**PUMA560), "PUMA 560"
    else:
        arm, what = random_chain(n_joints, np.random.default_rng(seed + 1)), f"random {n_joints}-joint chain"
    dh = [arm[k] for k in ("pre", "post", "offset")]
    n = m.n_points
    sides: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    done = 0
    while done < n_configs:
        st = sample_state(m, ev, rng)
        phys, p_d = st["phys"], st["p_d"]
        q0, u = rng.uniform(-np.pi, np.pi, n_joints), rng.normal(size=n_joints)

        def pixels(t: float) -> tuple[np.ndarray, np.ndarray]:
            R, x = f["fkine"](q0 + t * u, *dh)
            return _pose_pixels(m, ev, rng, phys, np.array(R), np.array(x).ravel())

        p0, z0 = pixels(0.0)
        if np.min(z0) < 0.3:        # points in front of the camera, away from the centre
            continue
        done += 1
        h = 2e-4
        P = [pixels(k * h) for k in (-2, -1, 1, 2)]
        def d(i: int) -> np.ndarray:
            rate: np.ndarray = (P[0][i] - 8 * P[1][i] + 8 * P[2][i] - P[3][i]) / (12 * h)
            return rate
        e0 = p0 - p_d
        lhs = np.repeat(z0, 2) * d(0) + 0.5 * np.repeat(d(1), 2) * e0
        R, x = f["fkine"](q0, *dh)
        J = np.array(f["jacob0"](q0, *dh))
        s0 = sample_state(m, ev, rng, physical=phys, R_r=np.array(R), x_r=np.array(x).ravel(), nu=J @ u)
        vec = s0["vector"]
        i_pd = ev.symbols.index(m.s.p_d[0])
        vec[i_pd: i_pd + 2 * n] = p_d
        sides.append((lhs, vec, s0["theta"]))
    W3s = ev.many(m.W3, np.array([v for _, v, _ in sides])).reshape(-1, 2 * n, m.p)
    worst = max(relative_residual(lhs, W3 @ theta)
                for (lhs, _, theta), W3 in zip(sides, W3s, strict=True))
    return CheckResult("Π u = W3 Θ against finite differences of Zė + ½Że along q̇ = u",
                       "(20), (21)", m.config.name, f"finite difference, {what}, {n_configs} configurations",
                       worst, worst <= FD_TOL, "holds")


def _pose_pixels(m: Model, ev: FastEvaluator, rng: np.random.Generator, phys: dict[str, Any],
                 R_r: np.ndarray, x_r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pixels p and depths z at a pose: what ``sample_state(..., physical=phys, R_r=R_r,
    x_r=x_r, nu=0)`` returns as ``p`` and ``z``, the same evaluations of the same vector,
    without its estimate; its two draws (p_d, then the noise of Θ̂) are made all the same,
    so that the random stream, and every later state, stay as they were."""
    state = {"vector": ev.vector({**phys, "R_r": R_r, "x_r": x_r, "nu": np.zeros(6)})}
    z = ev(ev.z, state)
    p = ev(ev.numerators, state) / np.repeat(z, 2)
    rng.uniform(0, 640, 2 * m.n_points)
    rng.normal(size=len(ev.theta))
    return p, z


def run(configurations: list[str] | None = None, n_points: int = 4, n_states: int = 50,
        engine: str = "symengine",
        n_joints: int = N_JOINTS) -> tuple[list[CheckResult], float]:
    """All checks for the named configurations (the finite-difference one on an ``n_joints``
    arm); returns (results, seconds)."""
    t0 = time.perf_counter()
    results: list[CheckResult] = []
    for name in configurations or list(CONFIGURATIONS):
        m = Model(CONFIGURATIONS[name], n_points)
        ev = FastEvaluator(m)                     # its compiled expressions serve every check
        results += check_model(m, n_states=n_states, engine=engine, ev=ev)
        results.append(finite_difference_check(m, n_joints=n_joints, ev=ev))
    return results, time.perf_counter() - t0


def require_all(results: list[CheckResult]) -> None:
    """Raise :class:`VerificationError` naming every identity whose outcome differs from what
    is expected of it (an erratum row that suddenly holds counts as a failure too)."""
    failed = [r for r in results if not r.passed]
    if failed:
        raise VerificationError("; ".join(
            f"{r.identity} {r.equation} [{r.configuration}, {r.method}]: residual "
            f"{r.residual:.3g}, expected {r.expected}" for r in failed))


def format_table(results: list[CheckResult]) -> str:
    head = ("identity", "eq.", "configuration", "method", "residual", "expected", "result")
    rows = [(r.identity, r.equation, r.configuration, r.method, f"{r.residual:.2e}", r.expected,
             "PASS" if r.passed else "FAIL") for r in results]
    widths = [min(max(len(str(x[i])) for x in [head] + rows), 72) for i in range(len(head))]
    def line(cells: Sequence[object]) -> str:
        return "  ".join(str(c)[:w].ljust(w) for c, w in zip(cells, widths, strict=False))
    return "\n".join([line(head), line(["-" * w for w in widths])] + [line(r) for r in rows])
