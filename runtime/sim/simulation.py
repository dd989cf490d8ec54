"""Closed-loop simulation of a scenario on a generated backend (numpy + the backend only).

:func:`simulate` runs one scenario with one controller and returns a :class:`SimResult`: the
logged trajectory (numpy arrays, one row a sample at t = 0, dt, 2 dt, ...), a summary dict and
the list of monitor events (:mod:`vsgen.runtime.sim.monitors`). The work is split so that a caller
can validate everything before anything runs: ``Simulation(...)`` loads the backend and builds
the initial condition (raising :class:`~vsgen.runtime.scenario.ScenarioError` on bad input),
``Simulation.run()`` integrates.

Controllers (``controller`` overrides ``scenario.controller.law``):

* ``"adaptive"``: u = −kΠ̂ᵀe (27), Θ̂̇ = Proj{αΓW̄ᵀp̃ + ΓW3ᵀe} (44), Γ by (48)/(49), all inside
  the backend's ``closed_loop``; ``"transpose_frozen"``: the same with Θ̂ and Γ frozen.
* ``"ibvs_true"`` / ``"ibvs_wrong"``: classic IBVS u = −λ L⁺ e = −λ J_r⁺ L_img⁺ e with the
  joint-space image Jacobian L of the true Θ or of Θ̂(0); λ = ``controller.ibvs_gain``; q̇ = u is
  integrated here with the same fixed-step method. These have no Lyapunov function: ``V`` is NaN.

Initial condition and gains:

* Θ = ``be.theta`` of the true camera and points; Θ̂(0) of the estimate. Sign-branch guard
  (``controller.sign_guard``): when every predicted depth is negative, Θ̂ → −Θ̂ (an event), at
  t = 0 and during the run (NOTES erratum 9).
* α: the given number, or ``"auto"`` = 1 + max_i z_i(0)²/ε, i.e. eq. (45)-(47) with the bound ρ_i
  taken as the true depth at t = 0 (known in simulation) and ε̄ = ε; a documented, conservative
  choice (erratum 7: the Lyapunov step only needs α ≥ max z_i). A warning event if α < max z_i(0).
* Γ(0): ``gamma0 = γ`` gives γI. ``"group"`` (NOTES §4): entries grouped by
  ``be.layout.groups`` (row u/v/z × rotation/translation/constant); Γ0_jj = c·rms_g(Θ̂(0))², the
  group's RMS of Θ̂(0) squared (a group of zeros takes the RMS of all of Θ̂(0)), so that large
  entries get large gains and the rule is invariant to the scale of Θ̂; the factor c makes
  λmax(α D⁻¹ W̄ Γ0 W̄ᵀ)·dt = ``gamma0_target`` at t = 0, with W̄ at the start and D the diagonal of
  predicted depths ẑ (row r divided by ẑ of its point, ẑ floored at ε), computed as the largest
  eigenvalue of the similar symmetric matrix D^-½ W̄ Γ0 W̄ᵀ D^-½.

Logged per sample (keys of ``SimResult.trajectory``): ``t``, ``q``, ``u`` (applied q̇ after
saturation), ``p``, ``e`` = p − p_d, ``p_hat``, ``z``, ``z_hat``, ``theta_hat``, ``V`` =
½eᵀZe + ½Θ̃ᵀΓ⁻¹Θ̃ (Θ̃ = Θ − Θ̂ with the TRUE Θ, Γ⁻¹ of the state), ``scale`` (saturation factor),
``proj_active``, ``rms`` (RMS pixel error per point sqrt(Σ_i|e_i|²/N)), ``pred_rms`` (same of
p − p̂). Sample n is the state at t = n·dt and the outputs evaluated there; the run covers
round(T/dt) steps and stops early when a monitor says so (everything up to it is kept).
"""
from __future__ import annotations

import copy
import math
import os
import time
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from vsgen.runtime import scenario as sc
from vsgen.runtime.sim.monitors import STABILITY_LIMIT, SUCCESS, HealthMonitor, Thresholds, final_status
from vsgen.runtime.sim.metrics import rms_per_point
from vsgen.runtime.sim.gains import auto_alpha, group_gamma0, lam_max_sym, saturate  # noqa: F401  (public here too)
from vsgen.runtime.scenario import LAWS, Scenario, ScenarioError
from vsgen.runtime.sim.result import SimResult

__all__ = ["simulate", "Simulation", "SimResult", "BACKENDS", "RMS_TIMES", "group_gamma0",
           "auto_alpha", "saturate", "rms_per_point", "TRAJECTORY_KEYS"]

BACKENDS = ("c", "casadi", "numpy")
RMS_TIMES = (0.5, 1.0, 2.0, 5.0, 10.0)
TRAJECTORY_KEYS = ("t", "q", "u", "p", "e", "p_hat", "z", "z_hat", "theta_hat", "V", "scale",
                   "proj_active", "rms", "pred_rms")


class _StopEvent(Protocol):
    def is_set(self) -> bool: ...


# ---------------------------------------------------------------- small helpers
CHUNK_STEPS = 100      # steps per closed-loop call (the C route logs them in C)


def _with_theta(state: Any, theta_hat: NDArray[np.float64],
                theta: NDArray[np.float64] | None = None) -> Any:
    """A copy of ``state`` with Θ̂ replaced; s = Θ̃ᵀΓ⁻¹Θ̃ recomputed for the new Θ̂ (the only
    place outside the integrator that needs a solve with Γ)."""
    new = state.copy()
    new.x[6:6 + new.p] = theta_hat
    if theta is not None:
        tt = np.asarray(theta, float) - new.theta_hat
        new.x[-1] = float(tt @ np.linalg.solve(new.Gamma, tt))
    return new


def _fin(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _first_below(t: NDArray[np.float64], r: NDArray[np.float64], level: float) -> float | None:
    idx = np.flatnonzero(r < level)
    return float(t[idx[0]]) if idx.size else None


# ---------------------------------------------------------------- the simulation
class Simulation:
    """A prepared run: backend loaded, Θ, Θ̂(0), α, Γ(0) built and pre-run checks done.

    ``backend`` is a name ("c", "casadi", "numpy") or an already loaded backend object.
    Raises ScenarioError (field named) on bad input, before anything is integrated.
    """

    def __init__(self, scenario: Scenario | str | os.PathLike[str], backend: Any = "c",
                 controller: str | None = None, thresholds: Thresholds | None = None) -> None:
        s = scenario if isinstance(scenario, Scenario) else sc.load(scenario)
        law = s.controller.law if controller is None else controller
        if law not in LAWS:
            raise ScenarioError("controller.law", f"must be one of {', '.join(map(repr, LAWS))}, "
                                                  f"got {law!r}")
        if isinstance(backend, str):
            if backend not in BACKENDS:
                raise ScenarioError("backend", f"must be one of {', '.join(map(repr, BACKENDS))}, "
                                               f"got {backend!r}")
            from vsgen.runtime.backends import load_backend  # noqa: PLC0415 (lazy: compiled on demand)
            be = load_backend(s.configuration, backend=backend)
        else:
            be = backend
        if getattr(be, "configuration", s.configuration) != s.configuration:
            raise ScenarioError("configuration", f"backend is for {be.configuration!r}, the "
                                                 f"scenario is {s.configuration!r}")
        if int(be.n_points) != s.n_points:
            raise ScenarioError("points.x_p", f"the generated code is for {be.n_points} points, "
                                              f"the scenario has {s.n_points}")
        self.scenario, self.law, self.be = s, law, be
        self.backend_name = str(getattr(be, "name", backend))
        ctl, integ = s.controller, s.integrator
        self.dt, self.method = float(integ.dt), integ.method
        self.n_steps = max(1, int(round(integ.T / self.dt)))
        self.monitor = HealthMonitor(width=s.width, height=s.height, n_points=s.n_points,
                                     dt=self.dt, thresholds=thresholds,
                                     watch_v=law in ("adaptive", "transpose_frozen"))
        mon = self.monitor
        self.theta = np.asarray(be.theta(s.A_bar, s.R_c, s.p_c, s.x_p), dtype=float)
        th0 = np.asarray(be.theta(s.A_bar_hat, s.R_c_hat, s.p_c_hat, s.x_p_hat), dtype=float)
        R_r, x_r = be.fkine(s.q0, s.dh)
        J = be.jacob0(s.q0, s.dh)
        p0, z0 = be.pixels(s.A_bar, s.R_c, s.p_c, s.x_p, R_r, x_r)
        _, zh0 = be.predict(R_r, x_r, th0)
        self.sign_flipped_at_start = False
        if ctl.sign_guard and np.all(zh0 < 0):
            th0 = -th0
            _, zh0 = be.predict(R_r, x_r, th0)
            self.sign_flipped_at_start = True
            mon.sign_flip(0.0, "all predicted depths negative at t = 0: Θ̂(0) → −Θ̂(0) "
                               "(sign-branch guard)")
        elif np.all(zh0 < 0):
            mon.event(0.0, "wrong_sign_branch", "all predicted depths are negative at t = 0 and "
                      "sign_guard is off: expect divergence (NOTES erratum 9)")
        self.theta_hat0 = th0
        self.z0, self.z_hat0 = np.asarray(z0, float), np.asarray(zh0, float)
        self.alpha: float | None = None
        self.gamma0_diag: NDArray[np.float64] | None = None
        self.gamma0_scale: float | None = None
        p_d = s.p_d
        zrows = np.repeat(self.z0, 2)
        if law in ("adaptive", "transpose_frozen"):
            self.alpha = auto_alpha(self.z0, ctl.epsilon) if ctl.alpha == "auto" \
                else float(ctl.alpha)
            if ctl.gamma0 == "group":
                p_hat0, _ = be.predict(R_r, x_r, th0)
                _, Wbar = be.regressors(R_r, x_r, J, np.zeros(J.shape[1]), p0, p_d, p_hat0)
                self.gamma0_diag, self.gamma0_scale, _ = group_gamma0(
                    th0, list(be.layout.groups), np.asarray(Wbar, float), zh0, self.alpha,
                    self.dt, ctl.gamma0_target, ctl.epsilon)
            else:
                self.gamma0_diag = np.full(th0.size, float(ctl.gamma0))
                self.gamma0_scale = float(ctl.gamma0)
            Pi = np.asarray(be.Pi(R_r, x_r, J, p0, p_d, th0), float)
            stab = ctl.k * lam_max_sym(Pi, zrows) * self.dt
            what = "k·λmax(Z⁻¹Π̂Π̂ᵀ)·dt"
            self.stability_goal = self._goal_stability(th0)
        else:
            th_used = self.theta if law == "ibvs_true" else th0
            L = np.asarray(be.interaction(R_r, x_r, J, p0, self.theta), float)
            Lh = np.asarray(be.interaction(R_r, x_r, J, p0, th_used), float)
            ev = np.linalg.eigvals(L @ np.linalg.pinv(Lh))
            stab = ctl.ibvs_gain * float(np.max(np.abs(ev))) * self.dt
            what = "λ·max|eig(L L̂⁺)|·dt"
            self.stability_goal = None
        mon.pre_run(method=self.method, stability_number=stab, what=what, alpha=self.alpha,
                    z0=self.z0, z_hat0=self.z_hat0 if law == "adaptive" else None,
                    epsilon=ctl.epsilon if law == "adaptive" else None)
        self._pre_run_monitor: HealthMonitor | None = None

    def _goal_stability(self, th: NDArray[np.float64]) -> float | None:
        """k·λmax(Z⁻¹Π̂Π̂ᵀ)·dt at the goal pose (e = 0) with Θ̂(0), if q_d is known."""
        s, be = self.scenario, self.be
        if s.q_d is None:
            return None
        R_r, x_r = be.fkine(s.q_d, s.dh)
        J = be.jacob0(s.q_d, s.dh)
        p, z = be.pixels(s.A_bar, s.R_c, s.p_c, s.x_p, R_r, x_r)
        Pi = np.asarray(be.Pi(R_r, x_r, J, p, s.p_d, th), float)
        return s.controller.k * lam_max_sym(Pi, np.repeat(np.asarray(z, float), 2)) * self.dt

    # ------------------------------------------------------------ run
    def run(self, progress: bool = False, stop_event: _StopEvent | None = None,
            interruptible: bool = True) -> SimResult:
        """Integrate; Ctrl-C (if ``interruptible``) or ``stop_event`` stop with status
        ``interrupted`` and everything logged so far."""
        if self._pre_run_monitor is None:
            self._pre_run_monitor = copy.deepcopy(self.monitor)
        else:  # a second run starts from the pre-run state of the monitors
            self.monitor = copy.deepcopy(self._pre_run_monitor)
        s, mon = self.scenario, self.monitor
        N, P, n = s.n_points, self.theta.size, self.n_steps
        rows = n + 1
        log = {
            "t": np.zeros(rows), "q": np.zeros((rows, 6)), "u": np.zeros((rows, 6)),
            "p": np.zeros((rows, 2 * N)), "e": np.zeros((rows, 2 * N)),
            "p_hat": np.zeros((rows, 2 * N)), "z": np.zeros((rows, N)),
            "z_hat": np.zeros((rows, N)), "theta_hat": np.zeros((rows, P)),
            "V": np.full(rows, np.nan), "scale": np.ones(rows),
            "proj_active": np.zeros(rows, dtype=np.int64),
        }
        bar = None
        if progress:
            from tqdm.auto import tqdm  # noqa: PLC0415 (a widget in notebooks)
            bar = tqdm(total=n, unit="step", desc=f"{s.name} {self.law}", dynamic_ncols=True,
                       mininterval=0.25, leave=False)
        done = [0]
        interrupted = False
        t0 = time.perf_counter()
        final_state = None
        try:
            step = self._run_adaptive if self.law in ("adaptive", "transpose_frozen") \
                else self._run_ibvs
            final_state, interrupted = step(log, done, bar, stop_event)
        except KeyboardInterrupt:
            if not interruptible:
                raise
            interrupted = True
        finally:
            if bar is not None:
                bar.close()
        wall = time.perf_counter() - t0
        m = done[0]
        traj = {k: v[:m].copy() for k, v in log.items()}
        traj["rms"] = rms_per_point(traj["e"]) if m else np.zeros(0)
        traj["pred_rms"] = rms_per_point(traj["p"] - traj["p_hat"]) if m else np.zeros(0)
        summary = self._summary(traj, interrupted, wall)
        return SimResult(trajectory=traj, summary=summary, events=list(mon.events), scenario=s,
                         law=self.law, backend=self.backend_name, final_state=final_state)

    def _record(self, log: dict[str, NDArray[Any]], i: int, t: float, q: NDArray[np.float64],
                info: dict[str, Any], theta_hat: NDArray[np.float64], V: float) -> None:
        log["t"][i] = t
        log["q"][i] = q
        log["u"][i] = info["u"]
        log["p"][i] = info["p"]
        log["e"][i] = info["e"]
        log["p_hat"][i] = info["p_hat"]
        log["z"][i] = info["z"]
        log["z_hat"][i] = info["z_hat"]
        log["theta_hat"][i] = theta_hat
        log["V"][i] = V
        log["scale"][i] = info.get("scale", 1.0)
        log["proj_active"][i] = info.get("proj_active", 0)

    def _check(self, i: int, t: float, q: NDArray[np.float64], info: dict[str, Any],
               theta_hat: NDArray[np.float64], V: float | None,
               extra_finite: bool = True) -> str | None:
        e = info["e"]
        rms = math.sqrt(float(e @ e) / self.scenario.n_points)
        u = info["u"]
        u_inf = float(np.max(np.abs(u)))
        finite = extra_finite and math.isfinite(float(q.sum())) and \
            math.isfinite(float(theta_hat.sum()))
        return self.monitor.sample(t, info["p"], info["z"], rms, u, u_inf, V, finite,
                                   int(info.get("proj_active", 0)))

    def _periodic(self, t: float, q: NDArray[np.float64], p: NDArray[np.float64],
                  theta_hat: NDArray[np.float64], z: NDArray[np.float64], ibvs: bool) -> None:
        """σ_min of J_r and of Π̂ (IBVS: L̂) and depths against α, every ``period_steps``."""
        s, be = self.scenario, self.be
        R_r, x_r = be.fkine(q, s.dh)
        J = be.jacob0(q, s.dh)
        if ibvs:
            M, what = be.interaction(R_r, x_r, J, p, theta_hat), "L_hat"
        else:
            M, what = be.Pi(R_r, x_r, J, p, s.p_d, theta_hat), "Pi_hat"
        try:
            self.monitor.periodic(t, J, M, what, z)
        except np.linalg.LinAlgError:  # non-finite entries: the sample check reports it
            pass

    def _tick(self, bar: Any, i: int, rms: float) -> None:
        """Advance the progress bar to sample i (called every period)."""
        bar.update(i - bar.n)
        bar.set_postfix_str(f"rms {rms:.3g} px", refresh=False)

    def _run_adaptive(self, log: dict[str, NDArray[Any]], done: list[int], bar: Any,
                      stop_event: _StopEvent | None) -> tuple[Any, bool]:
        s, be, mon = self.scenario, self.be, self.monitor
        ctl = s.controller
        loop = be.closed_loop(s.A_bar, s.R_c, s.p_c, s.x_p, s.dh, s.p_d, ctl.k, self.alpha,
                              ctl.epsilon, ctl.u_max, adapt=(self.law == "adaptive"),
                              theta=self.theta)
        state = loop.initial_state(np.array(s.q0, dtype=float), self.theta_hat0.copy(),
                                   np.diag(self.gamma0_diag))
        dt, method, n, N = self.dt, self.method, self.n_steps, s.n_points
        period = mon.period_steps
        guard = ctl.sign_guard
        L_t, L_q, L_u, L_p, L_e = log["t"], log["q"], log["u"], log["p"], log["e"]
        L_ph, L_z, L_zh, L_th = log["p_hat"], log["z"], log["z_hat"], log["theta_hat"]
        L_V, L_s, L_pa = log["V"], log["scale"], log["proj_active"]
        sample = mon.sample
        isfinite, _sqrt = math.isfinite, math.sqrt
        # steps run in chunks (one C call each on the C route); every logged sample is then
        # checked in order. A chunk is cut short where the sign guard acts or a monitor stops
        # the run: the state there is rebuilt by stepping from the chunk's start.
        chunk = max(1, min(CHUNK_STEPS, period))
        i = 0
        with np.errstate(all="ignore"):
            while i <= n:
                k = min(chunk, n - i)
                if k > 0:
                    end_state, logs = loop.run(state, dt, k, method=method)
                else:                                   # the last sample, t = T: no step
                    info = loop.evaluate(state)
                    end_state = state
                    logs = {"q": state.q[None], "theta_hat": state.theta_hat[None],
                            "s": np.array([state.s]), "u": info["u"][None], "p": info["p"][None],
                            "z": info["z"][None], "p_hat": info["p_hat"][None],
                            "z_hat": info["z_hat"][None], "scale": np.array([info["scale"]]),
                            "proj_active": np.array([info["proj_active"]])}
                rows = len(logs["s"])
                L_q[i:i + rows] = logs["q"]
                L_th[i:i + rows] = logs["theta_hat"]
                L_u[i:i + rows] = logs["u"]
                L_p[i:i + rows] = logs["p"]
                L_ph[i:i + rows] = logs["p_hat"]
                L_z[i:i + rows] = logs["z"]
                L_zh[i:i + rows] = logs["z_hat"]
                L_s[i:i + rows] = logs["scale"]
                L_pa[i:i + rows] = logs["proj_active"]
                E = logs["p"] - s.p_d
                L_e[i:i + rows] = E
                E2 = E * E
                L_t[i:i + rows] = (i + np.arange(rows)) * dt
                L_V[i:i + rows] = 0.5 * np.sum(logs["z"] * (E2[:, 0::2] + E2[:, 1::2]), axis=1) \
                    + 0.5 * logs["s"]
                rms_rows = np.sqrt(np.sum(E2, axis=1) / N)
                uinf_rows = np.max(np.abs(logs["u"]), axis=1)
                flip_rows = np.flatnonzero(np.max(logs["z_hat"], axis=1) < 0.0) if guard else []
                flip = int(flip_rows[0]) if len(flip_rows) else None
                cut = None
                for j in range(rows if flip is None else flip):
                    if stop_event is not None and stop_event.is_set():
                        return self._replay(loop, state, dt, j, method), True
                    ii = i + j
                    t = ii * dt
                    q = L_q[ii]
                    stop = sample(t, L_p[ii], L_z[ii], float(rms_rows[j]), L_u[ii], float(uinf_rows[j]),
                                  float(L_V[ii]), isfinite(float(q.sum())), int(L_pa[ii]))
                    done[0] = ii + 1  # a sample counts once it has been checked
                    if stop is not None:
                        cut = j
                        break
                    if ii % period == 0:
                        self._periodic(t, q, L_p[ii], L_th[ii], L_z[ii], ibvs=False)
                        if bar is not None and ii:
                            self._tick(bar, ii, float(rms_rows[j]))
                if cut is not None:
                    return self._replay(loop, state, dt, cut, method), False
                if flip is not None:
                    state = self._replay(loop, state, dt, flip, method)
                    t = (i + flip) * dt
                    state = _with_theta(state, -state.theta_hat, self.theta)
                    mon.sign_flip(t, "all predicted depths negative: Θ̂ → −Θ̂ (sign-branch guard)")
                    i += flip
                    continue
                if not isfinite(float(end_state.Gamma.sum())):
                    mon._stop((i + rows) * dt, "diverged", "non-finite Γ")
                    return end_state, False
                state = end_state
                i += rows if k > 0 else 1
        return state, False

    @staticmethod
    def _replay(loop: Any, state: Any, dt: float, steps: int, method: str) -> Any:
        """The state ``steps`` steps after ``state`` (the same computation as a chunk)."""
        for _ in range(steps):
            state, _ = loop.step(state, dt, method=method)
        return state

    def _run_ibvs(self, log: dict[str, NDArray[Any]], done: list[int], bar: Any,
                  stop_event: _StopEvent | None) -> tuple[Any, bool]:
        s, be, mon = self.scenario, self.be, self.monitor
        ctl = s.controller
        th = self.theta if self.law == "ibvs_true" else self.theta_hat0
        lam, u_max, p_d = ctl.ibvs_gain, ctl.u_max, s.p_d
        A, Rc, pc, X, dh = s.A_bar, s.R_c, s.p_c, s.x_p, s.dh

        def f(q: NDArray[np.float64],
              full: bool = False) -> tuple[NDArray[np.float64], dict[str, Any] | None]:
            R_r, x_r = be.fkine(q, dh)
            J = be.jacob0(q, dh)
            p, z = be.pixels(A, Rc, pc, X, R_r, x_r)
            e = p - p_d
            L = be.interaction(R_r, x_r, J, p, th)
            u = -lam * np.linalg.lstsq(L, e, rcond=None)[0]
            u, scale = saturate(u, u_max)
            if not full:
                return u, None
            p_hat, z_hat = be.predict(R_r, x_r, th)
            return u, {"u": u, "p": p, "z": z, "e": e, "p_hat": p_hat, "z_hat": z_hat,
                       "scale": scale, "proj_active": 0}

        q = np.array(s.q0, dtype=float)
        dt, n, rk4 = self.dt, self.n_steps, self.method == "rk4"
        period = mon.period_steps
        for i in range(n + 1):
            if stop_event is not None and stop_event.is_set():
                return q, True
            t = i * dt
            with np.errstate(all="ignore"):
                try:
                    k1, info = f(q, full=True)
                except np.linalg.LinAlgError:
                    mon._stop(t, "diverged", "image Jacobian not finite (least squares failed)")
                    return q, False
            assert info is not None
            self._record(log, i, t, q, info, th, math.nan)
            stop = self._check(i, t, q, info, th, None)
            done[0] = i + 1
            if stop is not None:
                return q, False
            if i % period == 0:
                self._periodic(t, q, info["p"], th, info["z"], ibvs=True)
                if bar is not None and i:
                    self._tick(bar, i, rms_per_point(info["e"]))
            if i == n:
                break
            with np.errstate(all="ignore"):
                try:
                    if rk4:
                        k2 = f(q + 0.5 * dt * k1)[0]
                        k3 = f(q + 0.5 * dt * k2)[0]
                        k4 = f(q + dt * k3)[0]
                        q = q + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
                    else:
                        q = q + dt * k1
                except np.linalg.LinAlgError:
                    mon._stop(t, "diverged", "image Jacobian not finite (least squares failed)")
                    return q, False
        return q, False

    # ------------------------------------------------------------ summary
    def _summary(self, traj: dict[str, NDArray[Any]], interrupted: bool,
                 wall: float) -> dict[str, Any]:
        s, mon, ctl = self.scenario, self.monitor, self.scenario.controller
        t, rms, pred = traj["t"], traj["rms"], traj["pred_rms"]
        m = t.size
        rms_final = float(rms[-1]) if m else math.nan
        status = final_status(rms_final, mon.stop, mon.stalled, interrupted)
        T = self.n_steps * self.dt
        rms_at: dict[str, float | None] = {}
        for tau in RMS_TIMES:
            if tau <= T + 1e-9:
                j = int(round(tau / self.dt))
                rms_at[f"{tau:g}"] = _fin(float(rms[j])) if j < m else None
        th = traj["theta_hat"]
        out: dict[str, Any] = {
            "status": status,
            "success": status in SUCCESS,
            "scenario": s.name,
            "configuration": s.configuration,
            "controller": self.law,
            "backend": self.backend_name,
            "method": self.method,
            "dt": self.dt,
            "T": T,
            "t_end": float(t[-1]) if m else 0.0,
            "steps": max(m - 1, 0),
            "samples": m,
            "rms_initial": _fin(float(rms[0])) if m else None,
            "rms_final": _fin(rms_final),
            "rms_at": rms_at,
            "t_1px": _first_below(t, rms, 1.0),
            "t_05px": _first_below(t, rms, 0.5),
            "t_01px": _first_below(t, rms, 0.1),
            "pred_rms_initial": _fin(float(pred[0])) if m else None,
            "pred_rms_final": _fin(float(pred[-1])) if m else None,
            "max_abs_u": _fin(float(np.max(np.abs(traj["u"])))) if m else None,
            "min_scale": _fin(float(np.min(traj["scale"]))) if m else None,
            "min_z_hat": _fin(float(np.min(traj["z_hat"]))) if m else None,
            "min_z": _fin(float(np.min(traj["z"]))) if m else None,
            "max_z": _fin(float(np.max(traj["z"]))) if m else None,
            "V_initial": _fin(float(traj["V"][0])) if m else None,
            "V_final": _fin(float(traj["V"][-1])) if m else None,
            "k": ctl.k,
            "alpha": self.alpha,
            "alpha_rule": ("auto: 1 + max z(0)^2/epsilon" if ctl.alpha == "auto" else "given")
            if self.alpha is not None else None,
            "epsilon": ctl.epsilon,
            "u_max": ctl.u_max,
            "ibvs_gain": ctl.ibvs_gain if self.law.startswith("ibvs") else None,
            "gamma0": ctl.gamma0 if self.alpha is not None else None,
            "gamma0_scale": self.gamma0_scale,
            "gamma0_target": ctl.gamma0_target if ctl.gamma0 == "group" and self.alpha else None,
            "stability_limit": STABILITY_LIMIT[self.method],
            "stability_number_goal": self.stability_goal,
            "theta_hat_rel_change": _fin(float(np.linalg.norm(th[-1] - th[0]) / max(
                np.linalg.norm(th[0]), 1e-300))) if m else None,
            "depth_rel_error_final": ([_fin(float(v)) for v in
                                       (traj["z_hat"][-1] - traj["z"][-1]) / traj["z"][-1]]
                                      if m else None),
            "sign_flipped_at_start": self.sign_flipped_at_start,
            "interrupted": interrupted,
            "wall_s": wall,
            "events": list(mon.events),
        }
        out.update(mon.summary())
        return out


def simulate(scenario: Scenario | str | os.PathLike[str], backend: Any = "c",
             controller: str | None = None, progress: bool = False,
             stop_event: _StopEvent | None = None, thresholds: Thresholds | None = None,
             interruptible: bool = True) -> SimResult:
    """Run ``scenario`` (a Scenario, built-in name or file) in closed loop; see the module doc.

    Summary keys: ``status``, ``success``, ``rms_final``, ``rms_at`` (RMS at 0.5/1/2/5/10 s, those
    ≤ T; null past an early stop), ``t_1px``, ``t_05px``, ``t_01px`` (first time below; null if
    never), ``pred_rms_final``, ``max_abs_u``, ``min_z_hat``, ``min_z``, ``projection_steps``,
    ``sign_flips``, ``v_increases``, ``events``, ``wall_s``, ``backend``, ``controller``,
    ``steps`` and more (k, α, Γ(0) factor, stability numbers, σ minima, thresholds).
    """
    return Simulation(scenario, backend, controller, thresholds).run(progress, stop_event,
                                                                    interruptible)

