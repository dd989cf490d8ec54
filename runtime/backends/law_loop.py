"""The closed loop of the laws beyond the paper's (:mod:`vsgen.runtime.laws.dls`): in the
generated ``laws`` C file on the C backend (one call per chunk of steps), and the same
algorithm in numpy on any backend's functions (the CasADi and numpy routes; a test oracle).

State: x = [q, t, Θ̂, Γ (column-major), H (column-major)] (the manifest's ``laws.layout``);
the integrator moves only the part the estimator uses (q and t when Θ̂ is frozen).
"""
from __future__ import annotations

import ctypes as ct
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .base import Arm, Array, BackendError, chain_inputs
from .c_backend import KernelLayout, layout_hash, method_code
from .closed_loop import METHODS, project

__all__ = ["LawOptions", "LawState", "CLawLoop", "PythonLawLoop", "law_loop", "law_command",
           "theta_rate", "recorded_estimate"]

OPTION_VALUES = {"matrix": ("Pi", "L"), "estimator": ("frozen", "paper", "prediction", "history"),
                 "gauge": ("none", "norm")}
LOG_KEYS = ("q", "theta_hat", "v_theta", "u", "p", "z", "p_hat", "z_hat", "scale", "proj_active")


@dataclass(frozen=True)
class LawOptions:
    """Everything the loop needs besides the plant: gains and the options' values."""
    k: float
    mu: float
    alpha: float
    epsilon: float
    u_max: float                    # 0: no limit
    matrix: str
    estimator: str
    gauge: str
    history_gain: float
    history_s: float                # < 0: the whole run
    excitation_amplitude: float
    excitation_s: float
    switch_px: float                # 0: never the transpose law
    k_transpose: float
    theta_scale: Array              # S of the recorded-data estimate (|Θ̂(0)|, floored)

    def code(self, name: str) -> int:
        return OPTION_VALUES[name].index(getattr(self, name))


@dataclass
class LawState:
    """The loop's flat state; ``v_theta`` is NaN (these laws have no Lyapunov function)."""
    x: Array
    n_joints: int
    n_params: int

    @property
    def q(self) -> Array:
        return self.x[:self.n_joints]

    @property
    def t(self) -> float:
        return float(self.x[self.n_joints])

    @property
    def theta_hat(self) -> Array:
        n = self.n_joints + 1
        return self.x[n:n + self.n_params]

    def _square(self, k: int) -> Array:
        p = self.n_params
        start = self.n_joints + 1 + p + k * p * p
        return self.x[start:start + p * p].reshape(p, p, order="F")

    @property
    def Gamma(self) -> Array:
        return self._square(0)

    @property
    def H(self) -> Array:
        return self._square(1)

    v_theta = math.nan

    def copy(self) -> LawState:
        return LawState(self.x.copy(), self.n_joints, self.n_params)

    def with_theta(self, theta_hat: ArrayLike) -> LawState:
        new = self.copy()
        new.x[self.n_joints + 1:self.n_joints + 1 + self.n_params] = theta_hat
        return new

    @classmethod
    def initial(cls, q0: ArrayLike, theta_hat0: ArrayLike, Gamma0: ArrayLike) -> LawState:
        q, th = np.asarray(q0, float), np.asarray(theta_hat0, float)
        G = np.asarray(Gamma0, float)
        x = np.concatenate([q, [0.0], th, G.ravel(order="F"), np.zeros(th.size * th.size)])
        return cls(x, q.size, th.size)


class _Common:
    def __init__(self, be: Any, truth: tuple[Array, ...], arm: Arm, p_d: ArrayLike,
                 opts: LawOptions) -> None:
        self.be, self.truth, self.arm, self.opts = be, truth, arm, opts
        self.p_d = np.asarray(p_d, float)
        self.n_params, self.n_joints = be.n_params, be.n_joints
        self.chain = chain_inputs(arm, be.n_joints)

    def initial_state(self, q0: ArrayLike, theta_hat0: ArrayLike, Gamma0: ArrayLike) -> LawState:
        return LawState.initial(q0, theta_hat0, Gamma0)

    def _active(self) -> int:
        # the entries the integrator touches: (q, t, Θ̂), Γ with an estimator, H with history
        small, p, est = int(self.n_joints) + 1 + int(self.n_params), int(self.n_params), self.opts.estimator
        return small if est == "frozen" else small + p * p * (2 if est == "history" else 1)

    def run(self, state: LawState, dt: float, n_steps: int,
            method: str = "rk4") -> tuple[LawState, dict[str, Any]]:
        rows: dict[str, list[Any]] = {k: [] for k in LOG_KEYS}
        for _ in range(n_steps):
            rows["q"].append(state.q.copy())
            rows["theta_hat"].append(state.theta_hat.copy())
            rows["v_theta"].append(math.nan)
            state, info = self.step(state, dt, method)
            for k in ("u", "p", "z", "p_hat", "z_hat", "scale"):
                rows[k].append(np.asarray(info[k]))
            rows["proj_active"].append(info["proj_active"])
        return state, {k: np.array(v) for k, v in rows.items()}

    def step(self, state: LawState, dt: float, method: str = "rk4"
             ) -> tuple[LawState, dict[str, Any]]:
        raise NotImplementedError


class PythonLawLoop(_Common):
    """The laws' loop in numpy on a backend's generated functions."""

    def _command(self, M: Array, e: Array, t: float) -> tuple[Array, float]:
        o = self.opts
        if o.excitation_s > 0 and t < o.excitation_s:
            w = 2 * np.pi * np.arange(1, self.n_joints + 1) / o.excitation_s
            return o.excitation_amplitude * w * np.cos(w * t), 1.0
        return law_command(M, e, o, e.size // 2)

    def rhs(self, x: Array) -> tuple[Array, dict[str, Any]]:
        be, o, p = self.be, self.opts, self.n_params
        st = LawState(x, self.n_joints, p)
        R, xr = be._robot("fkine")(np.array(st.q), *self.chain)
        J = be._robot("jacob0")(np.array(st.q), *self.chain)[0]
        pix, z = be.pixels(*self.truth, R, xr)
        e = pix - self.p_d
        th = st.theta_hat
        M = be.interaction(R, xr, J, pix, th) if o.matrix == "L" else be.Pi(R, xr, J, pix, self.p_d, th)
        u, scale = self._command(np.asarray(M, float), e, st.t)
        p_hat, z_hat = be.predict(R, xr, th)
        dx = np.zeros_like(x)
        dx[:self.n_joints] = u
        dx[self.n_joints] = 1.0
        n_proj = 0
        if o.estimator != "frozen":
            n_proj = self._estimator(st, dx, R, xr, J, u, pix, e, p_hat, z_hat)
        return dx, {"u": u, "p": pix, "z": z, "p_hat": p_hat, "z_hat": z_hat, "e": e,
                    "scale": scale, "proj_active": n_proj}

    def _estimator(self, st: LawState, dx: Array, R: Array, xr: Array, J: Array, u: Array,
                   pix: Array, e: Array, p_hat: Array, z_hat: Array) -> int:
        be, o, p, n = self.be, self.opts, self.n_params, self.n_joints + 1
        W3, Wbar = be.regressors(R, xr, J, u, pix, self.p_d, p_hat)
        G = st.Gamma
        td, n_proj = theta_rate(o, W3, Wbar, e, pix - p_hat, st.theta_hat, G, st.H,
                                be.depth_regressor(R, xr), z_hat)
        Y = Wbar @ G
        dx[n:n + p] = td
        dx[n + p:n + p + p * p] = (-2.0 * Y.T @ Y).ravel(order="F")
        if o.estimator == "history" and (o.history_s < 0 or st.t < o.history_s):
            Wm = be.regressors(R, xr, J, u, pix, self.p_d, pix)[1]
            dx[n + p + p * p:] = (Wm.T @ Wm).ravel(order="F")
        return n_proj

    def evaluate(self, state: LawState) -> dict[str, Any]:
        return self.rhs(state.x)[1]

    def step(self, state: LawState, dt: float, method: str = "rk4"
             ) -> tuple[LawState, dict[str, Any]]:
        if method not in METHODS:
            raise BackendError(f"integration method '{method}' is not known; allowed: "
                               f"{', '.join(METHODS)}")
        x, m = state.x, self._active()
        k1, info = self.rhs(x)
        out = x.copy()
        if method == "euler":
            out[:m] += dt * k1[:m]
        else:
            k2 = self.rhs(x + 0.5 * dt * k1)[0]
            k3 = self.rhs(x + 0.5 * dt * k2)[0]
            k4 = self.rhs(x + dt * k3)[0]
            out[:m] = x[:m] + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)[:m]
        new = LawState(out, self.n_joints, self.n_params)
        hs = self.opts.history_s
        if self.opts.estimator == "history" and hs > 0 and state.t < hs <= new.t:
            new = new.with_theta(recorded_estimate(new.H, self.opts.theta_scale, new.theta_hat,
                                                   self.inverse_iterations))
        return new, info

    inverse_iterations = 200


def law_command(M: Array, e: Array, o: LawOptions, n_points: int,
                transpose: Callable[[Array, Array], Array] | None = None) -> tuple[Array, float]:
    """The command of the laws outside an excitation phase: the transpose law −k_TMᵀe while
    the RMS error over ``n_points`` features exceeds ``switch_px`` (``transpose(M, e)`` in its
    place when given: the camera loop's held flow), else the DLS step −k(MᵀM + μI)⁻¹Mᵀe; then
    |u|∞ ≤ u_max by uniform scaling. Returns u and the scale."""
    u: Array
    if o.switch_px > 0 and math.sqrt(float(e @ e) / max(n_points, 1)) > o.switch_px:
        u = -o.k_transpose * M.T @ e if transpose is None else transpose(M, e)
    else:
        A = M.T @ M + o.mu * np.eye(M.shape[1])
        try:
            u = np.asarray(np.linalg.solve(A, -o.k * M.T @ e), float)
        except np.linalg.LinAlgError:
            raise BackendError("damped normal equations not positive definite") from None
    umax = float(np.max(np.abs(u)))
    scale = o.u_max / umax if o.u_max > 0 and umax > o.u_max else 1.0
    return u * scale, scale


def theta_rate(o: LawOptions, W3: Array, Wbar: Array, e: Array, p_tilde: Array, th: Array,
               G: Array, H: Array, Zd: Array, z_hat: Array) -> tuple[Array, int]:
    """Θ̂̇ of the estimator (not "frozen"): Γ(αW̄ᵀp̃ [+ W3ᵀe: paper] [− γ_hHΘ̂: history]),
    projected so that W2Θ̂2i ≥ ε, then on the sphere's tangent with the norm gauge; returns
    the rate and how many projections acted."""
    g = o.alpha * Wbar.T @ p_tilde
    if o.estimator == "paper":
        g = g + W3.T @ e
    if o.estimator == "history":
        g = g - o.history_gain * H @ th
    td = G @ g
    n_proj = project(G, Zd, z_hat, o.epsilon, td)
    if o.gauge == "norm":
        td = td - (th @ td) / (th @ th) * th
    return td, n_proj


def recorded_estimate(H: Array, S: Array, theta_hat: Array, iterations: int) -> Array:
    """The null vector of S H S by inverse iteration on S H S + δI (δ raised until the Cholesky
    factor exists), mapped back by S, with |Θ̂|'s norm and the sign agreeing with Θ̂ (as the C)."""
    A = S[:, None] * H * S[None, :]
    tr = float(np.trace(A))
    if not tr > 0:
        raise BackendError("recorded-data estimate: no data recorded (H = 0)")
    delta, factor = 1e-15 * tr, None
    for _ in range(12):
        try:
            factor = np.linalg.cholesky(A + delta * np.eye(A.shape[0]))
            break
        except np.linalg.LinAlgError:
            delta *= 10.0
    if factor is None:
        raise BackendError("recorded-data estimate: S H S + δI not positive definite")
    w = theta_hat / S
    for _ in range(iterations):
        w = np.linalg.solve(factor.T, np.linalg.solve(factor, w))
        w = w / np.linalg.norm(w)
    v = S * w
    sign = -1.0 if v @ theta_hat < 0 else 1.0
    out: Array = sign * np.linalg.norm(theta_hat) / np.linalg.norm(v) * v
    return out


class CLawLoop(_Common):
    """The laws' loop in the generated C (``vsgen_<cfg>_laws_sim_run``)."""

    def __init__(self, be: Any, truth: tuple[Array, ...], arm: Arm, p_d: ArrayLike,
                 opts: LawOptions) -> None:
        super().__init__(be, truth, arm, p_d, opts)
        spec = be.spec.get("laws")
        if spec is None:
            raise BackendError("generated code has no laws loop: run `vsgen derive`")
        lib, pre = be.lib, be.prefix
        fn = getattr(lib, f"{pre}_laws_layout_hash")
        fn.restype = ct.c_char_p
        if fn().decode() != layout_hash(spec["layout"]):
            raise BackendError(f"{be.library_path}: the laws loop was built for another layout "
                               f"than the manifest describes; run `vsgen derive`")
        self.lay = lay = KernelLayout(spec)
        self.n_state, self.n_info = spec["n_state"], spec["n_info"]
        self.n_small = lay.blocks["state"]["Gamma"][0]
        chain = dict(zip(("pre", "post", "offset"), self.chain, strict=True))
        A_bar, R_c, p_c, x_p = truth
        self.params = lay.pack("params", {
            "A_bar": A_bar, "R_c": R_c, "p_c": p_c, "x_p": x_p, **chain, "p_d": self.p_d,
            "k": opts.k, "mu": opts.mu, "alpha": opts.alpha, "epsilon": opts.epsilon,
            "u_max": opts.u_max, "matrix": opts.code("matrix"),
            "estimator": opts.code("estimator"), "gauge": opts.code("gauge"),
            "history_gain": opts.history_gain, "history_s": opts.history_s,
            "excitation_amplitude": opts.excitation_amplitude, "excitation_s": opts.excitation_s,
            "switch_px": opts.switch_px, "k_transpose": opts.k_transpose,
            "theta_scale": opts.theta_scale})
        self.errors, self.methods = spec["errors"], spec["methods"]
        self.work = np.zeros(spec["work_size"])
        self.iwork = np.zeros(spec["iwork_size"], dtype=np.int64)
        self._x_buf = np.empty(self.n_state)
        VP = ct.c_void_p
        self._step = getattr(lib, f"{pre}_laws_sim_step")
        self._step.argtypes = [VP, VP, ct.c_double, ct.c_int, VP, VP, VP, VP]
        self._run = getattr(lib, f"{pre}_laws_sim_run")
        self._run.argtypes = [VP, VP, ct.c_double, ct.c_int, ct.c_int, VP, VP, VP, VP, VP, VP]
        self._rhs = getattr(lib, f"{pre}_laws_rhs")
        self._rhs.argtypes = [VP, VP, VP, VP, VP, VP]

    def _method(self, method: str) -> int:
        return method_code(self.methods, method)

    def _check(self, entry: str, status: int) -> None:
        if status != 0:
            what = self.errors.get(str(status), f"unknown return code {status}")
            raise BackendError(f"laws {entry} failed (code {status}): {what}")

    def _info(self, info: Array) -> dict[str, Any]:
        v = {n: self.lay.view("info", info, n) for n in ("u", "p", "z", "p_hat", "z_hat")}
        return {**v, "e": v["p"] - self.p_d, "scale": float(self.lay.view("info", info, "scale")[0]),
                "proj_active": int(self.lay.view("info", info, "projections")[0])}

    def _ptrs(self) -> tuple[int, int, int]:
        return self.params.ctypes.data, self.work.ctypes.data, self.iwork.ctypes.data

    def evaluate(self, state: LawState) -> dict[str, Any]:
        dx, info = np.empty(self.n_state), np.empty(self.n_info)
        x = np.ascontiguousarray(state.x, float)
        pp, pw, piw = self._ptrs()
        self._check("rhs", self._rhs(x.ctypes.data, pp, dx.ctypes.data, info.ctypes.data, pw, piw))
        return self._info(info)

    def step(self, state: LawState, dt: float, method: str = "rk4"
             ) -> tuple[LawState, dict[str, Any]]:
        code = self._method(method)
        x = np.ascontiguousarray(state.x, float)
        out, info = np.empty(self.n_state), np.empty(self.n_info)
        pp, pw, piw = self._ptrs()
        self._check("sim_step", self._step(x.ctypes.data, pp, float(dt), code, out.ctypes.data,
                                           info.ctypes.data, pw, piw))
        return LawState(out, self.n_joints, self.n_params), self._info(info)

    def run(self, state: LawState, dt: float, n_steps: int,
            method: str = "rk4") -> tuple[LawState, dict[str, Any]]:
        code, k = self._method(method), int(n_steps)
        x = np.ascontiguousarray(state.x, float)
        small, info = np.empty((k, self.n_small)), np.empty((k, self.n_info))
        out = np.empty(self.n_state)
        pp, pw, piw = self._ptrs()
        self._check("sim_run", self._run(x.ctypes.data, pp, float(dt), code, k, out.ctypes.data,
                                         small.ctypes.data, info.ctypes.data,
                                         self._x_buf.ctypes.data, pw, piw))
        nj, p = self.n_joints, self.n_params
        logs: dict[str, Any] = {"q": small[:, :nj], "theta_hat": small[:, nj + 1:nj + 1 + p],
                                "v_theta": np.full(k, math.nan)}
        for name in ("u", "p", "z", "p_hat", "z_hat"):
            logs[name] = self.lay.view("info", info, name)
        logs["scale"] = self.lay.view("info", info, "scale")[:, 0]
        logs["proj_active"] = self.lay.view("info", info, "projections")[:, 0].astype(np.int64)
        return LawState(out, nj, p), logs


def law_loop(be: Any, truth: tuple[Array, ...], arm: Arm, p_d: ArrayLike,
             opts: LawOptions) -> CLawLoop | PythonLawLoop:
    """The C loop on the C backend, the numpy loop on the others."""
    if getattr(be, "name", "") == "c":
        return CLawLoop(be, truth, arm, p_d, opts)
    return PythonLawLoop(be, truth, arm, p_d, opts)


def as_array(x: ArrayLike) -> NDArray[np.float64]:
    return np.asarray(x, float)
