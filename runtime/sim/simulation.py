"""Closed-loop simulation of a scenario on a generated backend (numpy + the backend only).

:func:`simulate` runs one scenario with one control law and returns a :class:`SimResult`: the
logged trajectory (numpy arrays, one row a sample at t = 0, dt, 2 dt, ...), a summary dict and
the list of monitor events (:mod:`vsgen.runtime.sim.monitors`). The work is split so that a caller
can validate everything before anything runs: ``Simulation(...)`` loads the backend and builds
the initial condition (raising :class:`~vsgen.runtime.scenario.ScenarioError` on bad input),
``Simulation.run()`` integrates.

The law (``controller`` overrides ``scenario.controller.law``) is a class of
:mod:`vsgen.runtime.laws`, looked up by name; it sets up its gains and builds the loop that this
driver integrates in chunks, checking every sample with the monitors and logging the samples.

With a sensing model (``scenario.sensing.active``: a camera rate, latency, noise, lens
distortion, joint limits or noise, ``on_fov_exit = "continue"``) the law's loop is the
camera-rate loop of :mod:`vsgen.runtime.backends.sampled` (in C on the C backend for the
adaptive law); without one, the ideal loop runs unchanged.

Initial condition: Θ = ``be.theta`` of the true camera and points; Θ̂(0) of the estimate.
Sign-branch guard (``controller.sign_guard``): when every predicted depth is negative,
Θ̂ → −Θ̂ (an event), at t = 0 and, for the laws that adapt Θ̂, during the run.

Logged per sample (keys of ``SimResult.trajectory``): ``t``, ``q``, ``u`` (applied q̇ after
saturation), ``p``, ``p_meas`` (the pixels the controller used: p itself in the ideal loop;
with a sensing model the last frame's measurement, HELD between frames, not NaN), ``e`` = p − p_d,
``p_hat``, ``z``, ``z_hat``, ``theta_hat``, ``V`` =
½eᵀZe + ½Θ̃ᵀΓ⁻¹Θ̃ (Θ̃ = Θ − Θ̂ with the TRUE Θ, Γ⁻¹ of the state; NaN for laws without one),
``scale`` (saturation factor), ``proj_active``, ``rms`` (RMS pixel error per point
sqrt(Σ_i|e_i|²/N)), ``pred_rms`` (same of p − p̂). Sample n is the state at t = n·dt and the
outputs evaluated there; the run covers round(T/dt) steps and stops early when a monitor says so.
With ``log_every = K`` only every K-th sample and the last are logged; the monitors and the
summary's figures still see every sample.
"""
from __future__ import annotations

import copy
import math
import os
import time
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from vsgen.runtime import laws
from vsgen.runtime import scenario as sc
from vsgen.runtime.laws.base import Controller, LoopFailure
from vsgen.runtime.scenario import Scenario, ScenarioError
from vsgen.runtime.sim.features import check_rank, collinear_triples
from vsgen.runtime.sim.gains import auto_alpha, group_gamma0, lam_max_sym, saturate  # noqa: F401  (public here too)
from vsgen.runtime.sim.interrupts import sigint_held
from vsgen.runtime.sim.metrics import rms_per_point
from vsgen.runtime.sim.monitors import (
    STABILITY_LIMIT,
    SUCCESS,
    HealthMonitor,
    Thresholds,
    final_status,
    singular_values,
)
from vsgen.runtime.sim.result import SimResult
from vsgen.runtime.sim.row_checks import Rows
from vsgen.runtime.sim.start import BACKENDS, load_backend_for, plant_start
from vsgen.runtime.sim.stats import RMS_TIMES, RunStats
from vsgen.runtime.sim.trajlog import TRAJECTORY_KEYS, LogSize, TrajectoryLog, log_size
from vsgen.runtime.sim.verdicts import VerdictThresholds, verdict_fields

POSE_SAMPLES = VerdictThresholds().max_pose_samples   # the verdicts' grid of samples

SENSING_ROW_KEYS = ("p_meas", "n_visible", "limit_hits")   # rows of the camera-rate loop only

__all__ = ["simulate", "Simulation", "SimResult", "BACKENDS", "RMS_TIMES", "group_gamma0",
           "auto_alpha", "saturate", "rms_per_point", "TRAJECTORY_KEYS"]

CHUNK_STEPS = 100      # steps per loop call (the C route logs them in C)


class _StopEvent(Protocol):
    def is_set(self) -> bool: ...


class Simulation:
    """A prepared run: backend loaded, the law set up (Θ̂(0), α, Γ(0)) and pre-run checks done.

    ``backend`` is a name ("c", "casadi", "numpy") or an already loaded backend object;
    ``log_every`` = K logs every K-th sample (and the last). Raises ScenarioError (field named)
    on bad input, before anything is integrated.
    """

    def __init__(self, scenario: Scenario | str | os.PathLike[str], backend: Any = "c",
                 controller: str | None = None, thresholds: Thresholds | None = None,
                 log_every: int = 1) -> None:
        s = scenario if isinstance(scenario, Scenario) else sc.load(scenario)
        law = s.controller.law if controller is None else controller
        if law not in laws.names():
            raise ScenarioError("controller.law", "must be one of "
                                f"{', '.join(map(repr, laws.names()))}, got {law!r}")
        if isinstance(log_every, bool) or not isinstance(log_every, int) or log_every < 1:
            raise ScenarioError("log_every", f"must be a positive integer, got {log_every!r}")
        be = load_backend_for(s, backend)
        self.scenario, self.law, self.be, self.log_every = s, law, be, log_every
        self.backend_name = str(getattr(be, "name", backend))
        self.dt, self.method = float(s.integrator.dt), s.integrator.method
        # a command held over a frame maps e to (I − h·k·A)e: the explicit Euler limit applies
        self.stability_method = "euler" if s.sensing.active else self.method
        self.n_steps = max(1, int(round(s.integrator.T / self.dt)))
        cls = laws.get(law)
        self.monitor = mon = HealthMonitor(width=s.width, height=s.height, n_points=s.n_points,
                                           dt=self.dt, thresholds=thresholds,
                                           watch_v=cls.watch_v,
                                           fov_continue=s.sensing.on_fov_exit == "continue",
                                           chatter=not s.sensing.noisy)
        self.start, self.sign_flipped_at_start = plant_start(s, be, mon)
        st = self.start
        check_rank(s, be, st.R_r, st.x_r, st.J, st.p0, st.theta)
        for tri in collinear_triples(s.x_p):
            mon.event(0.0, "collinear_points", f"points {tri[0]}, {tri[1]} and {tri[2]} "
                      "(points.x_p) lie on one line: the feature set is close to degenerate")
        self.controller: Controller = cls(s, be, st, self.dt)
        number, what = self.controller.stability()
        mon.pre_run(method=self.stability_method, stability_number=number, what=what, z0=st.z0,
                    **self.controller.pre_run_args())
        self._pre_run_monitor: HealthMonitor | None = None

    # the set-up, under the names callers use
    theta = property(lambda self: self.start.theta)
    theta_hat0 = property(lambda self: self.start.theta_hat0)
    z0 = property(lambda self: self.start.z0)
    z_hat0 = property(lambda self: self.start.z_hat0)
    alpha = property(lambda self: self.controller.alpha)
    gamma0_diag = property(lambda self: self.controller.gamma0_diag)
    gamma0_scale = property(lambda self: self.controller.gamma0_scale)
    stability_goal = property(lambda self: self.controller.goal_stability())

    def log_size(self) -> LogSize:
        """How many rows and bytes the log of this run takes (see :func:`log_size`)."""
        return log_size(self.n_steps, self.log_every, self.scenario.n_points, self.theta.size,
                        len(self.scenario.q0))

    # ------------------------------------------------------------ run
    def run(self, progress: bool = False, stop_event: _StopEvent | None = None,
            interruptible: bool = True) -> SimResult:
        """Integrate; Ctrl-C (if ``interruptible``) or ``stop_event`` stop with status
        ``interrupted`` and everything logged so far."""
        if self._pre_run_monitor is None:
            self._pre_run_monitor = copy.deepcopy(self.monitor)
        else:  # a second run starts from the pre-run state of the monitors
            self.monitor = copy.deepcopy(self._pre_run_monitor)
        s = self.scenario
        log = TrajectoryLog(self.n_steps, self.log_every, s.n_points, self.theta.size, len(s.q0))
        stats = RunStats(self.dt, self.n_steps * self.dt,
                         grid_stride=math.ceil((self.n_steps + 1) / (POSE_SAMPLES - 1)))
        bar = None
        if progress:
            from tqdm.auto import tqdm  # a widget in notebooks
            bar = tqdm(total=self.n_steps, unit="step", desc=f"{s.name} {self.law}",
                       dynamic_ncols=True, mininterval=0.25, leave=False)
        interrupted, final_state = False, None
        t0 = time.perf_counter()
        try:
            final_state, interrupted = self._drive(log, stats, bar, stop_event)
        except KeyboardInterrupt:
            if not interruptible:
                raise
            interrupted = True
        finally:
            if bar is not None:
                bar.close()
        wall = time.perf_counter() - t0
        traj = log.finish()
        return SimResult(trajectory=traj, summary=self._summary(stats, interrupted, wall),
                         events=list(self.monitor.events), scenario=s, law=self.law,
                         backend=self.backend_name, final_state=final_state)

    def _chunk(self, loop: Any, state: Any, k: int
               ) -> tuple[Any, dict[str, NDArray[Any]] | None, LoopFailure | None]:
        """``k`` steps from ``state`` (k = 0: the outputs at ``state``, the last sample)."""
        try:
            if k > 0:
                end, logs = loop.run(state, self.dt, k, method=self.method)
                return end, logs, None
            info = loop.evaluate(state)
        except LoopFailure as f:
            return None, f.logs, f
        logs = {"q": state.q[None], "theta_hat": state.theta_hat[None],
                "v_theta": np.array([state.v_theta]), "scale": np.array([info["scale"]]),
                "proj_active": np.array([info["proj_active"]]),
                **{key: np.asarray(info[key])[None] for key in ("u", "p", "z", "p_hat", "z_hat")}}
        for key in SENSING_ROW_KEYS:
            if key in info:
                logs[key] = np.asarray(info[key])[None]
        return state, logs, None

    def _rows(self, i: int, logs: dict[str, NDArray[Any]] | None) -> dict[str, NDArray[Any]]:
        """The logged columns of a chunk's rows (samples i, i+1, ...)."""
        if logs is None or len(logs["v_theta"]) == 0:
            return {"t": np.zeros(0)}
        E = logs["p"] - self.scenario.p_d
        E2 = E * E
        n = len(logs["v_theta"])
        rows = {k: logs[k] for k in ("q", "u", "p", "p_hat", "z", "z_hat", "theta_hat", "scale",
                                     "proj_active")}
        for key in SENSING_ROW_KEYS:
            if key in logs:
                rows[key] = logs[key]
        rows["p_meas"] = logs.get("p_meas", logs["p"])   # the ideal loop sees the true pixels
        rows.update(
            t=(i + np.arange(n)) * self.dt, e=E,
            V=0.5 * np.sum(logs["z"] * (E2[:, 0::2] + E2[:, 1::2]), axis=1) + 0.5 * logs["v_theta"],
            rms=rms_per_point(E), pred_rms=rms_per_point(logs["p"] - logs["p_hat"]),
            uinf=np.max(np.abs(logs["u"]), axis=1))
        return rows

    def _check_rows(self, i: int, rows: dict[str, NDArray[Any]], upto: int, bar: Any,
                    stop_event: _StopEvent | None) -> tuple[int, str | None]:
        """Run the monitors on rows 0 .. upto-1: (rows checked, why it stopped or None)."""
        interrupted = False
        if stop_event is not None:          # asked before each sample, as the loop goes
            for j in range(upto):
                if stop_event.is_set():
                    upto, interrupted = j, True
                    break
        if upto == 0:
            return 0, "interrupted" if interrupted else None
        mon, n = self.monitor, upto
        Q = rows["q"][:n]
        NV, LH = rows.get("n_visible"), rows.get("limit_hits")
        checked, stop = mon.check_rows(Rows(
            t=rows["t"][:n], p=rows["p"][:n], z=rows["z"][:n], rms=rows["rms"][:n],
            u=rows["u"][:n], uinf=rows["uinf"][:n],
            V=rows["V"][:n] if self.controller.watch_v else None,
            finite=np.isfinite(Q.sum(axis=1)), proj_active=rows["proj_active"][:n],
            n_visible=None if NV is None else NV[:n], limit_hits=None if LH is None else LH[:n],
            q=Q))
        ok = checked if stop is None else checked - 1   # rows that passed every check
        period = mon.period_steps
        first = (-i) % period
        self._periodic(rows, range(first, ok, period))
        if bar is not None and ok > first:
            j = first + (ok - 1 - first) // period * period
            if i + j:
                bar.update(i + j - bar.n)
                bar.set_postfix_str(f"rms {float(rows['rms'][j]):.3g} px", refresh=False)
        if stop is None and interrupted:
            return checked, "interrupted"
        return checked, stop

    def _drive(self, log: TrajectoryLog, stats: RunStats, bar: Any,
               stop_event: _StopEvent | None) -> tuple[Any, bool]:
        """Steps in chunks; every sample is checked in order. A chunk is cut short where the sign
        guard acts, a monitor stops the run or the loop fails: the state there is rebuilt by
        stepping from the chunk's start."""
        ctl, mon, dt, n = self.controller, self.monitor, self.dt, self.n_steps
        loop = ctl.loop()
        state = ctl.initial_state(loop)
        chunk = CHUNK_STEPS
        guard = ctl.guards_sign_in_run and self.scenario.controller.sign_guard
        i = 0
        with np.errstate(all="ignore"):
            while i <= n:
                k = min(chunk, n - i)
                end_state, logs, failure = self._chunk(loop, state, k)
                rows = self._rows(i, logs)
                count = len(rows["t"])
                flips = np.flatnonzero(np.max(rows["z_hat"], axis=1) < 0.0) \
                    if guard and count else []
                flip = int(flips[0]) if len(flips) else None
                if failure is not None and (flip is None or flip > failure.at):
                    flip = None
                checked, why = self._check_rows(i, rows, count if flip is None else flip, bar,
                                                stop_event)
                with sigint_held():         # the log and the figures stay in step
                    log.store(i, rows, checked)
                    stats.add(i, rows, checked)
                if why is not None:
                    at = checked if why == "interrupted" else checked - 1
                    return self._replay(loop, state, at), why == "interrupted"
                if flip is not None:
                    state = ctl.flip_sign(self._replay(loop, state, flip))
                    mon.sign_flip((i + flip) * dt, "all predicted depths negative: Θ̂ → −Θ̂ "
                                                   "(sign-branch guard)")
                    i += flip
                    continue
                if failure is not None:
                    mon._stop((i + failure.at) * dt, "diverged", failure.detail)
                    return self._replay(loop, state, failure.at), False
                problem = ctl.state_problem(end_state)
                if problem is not None:
                    mon._stop((i + count) * dt, "diverged", problem)
                    return end_state, False
                state = end_state
                i += count if k > 0 else 1
        return state, False

    def _replay(self, loop: Any, state: Any, steps: int) -> Any:
        """The state ``steps`` steps after ``state`` (the same computation as a chunk)."""
        for _ in range(steps):
            state, _ = loop.step(state, self.dt, method=self.method)
        return state

    def _periodic(self, rows: dict[str, NDArray[Any]], at: range) -> None:
        """σ_min of J_r and of the law's matrix (Π̂ or L̂) and depths at rows ``at`` (every
        ``period_steps``): the matrices row by row, their singular values in one call."""
        if not at:
            return
        s, be, mon = self.scenario, self.be, self.monitor
        Js, Ms, what = [], [], "Pi_hat"
        for j in at:
            R_r, x_r = be.fkine(rows["q"][j], s.dh)
            J = be.jacob0(rows["q"][j], s.dh)
            M, what = self.controller.periodic_matrix(R_r, x_r, J, rows["p"][j],
                                                      rows["theta_hat"][j])
            Js.append(J)
            Ms.append(M)
        t = rows["t"]
        try:
            sJ = singular_values(np.array(Js))
            sM = singular_values(np.array(Ms))
        except np.linalg.LinAlgError:     # a non-finite matrix: row by row, as far as possible
            for j, J, M in zip(at, Js, Ms, strict=True):
                try:
                    mon.periodic(float(t[j]), J, M, what, rows["z"][j])
                except np.linalg.LinAlgError:  # the sample check reports non-finite values
                    pass
            return
        for k, j in enumerate(at):
            mon.periodic_values(float(t[j]), sJ[k], sM[k], what, rows["z"][j])

    # ------------------------------------------------------------ summary
    def _summary(self, stats: RunStats, interrupted: bool, wall: float) -> dict[str, Any]:
        s, mon = self.scenario, self.monitor
        verdict, verdict_events = verdict_fields(s, stats.verdict_samples())
        verdict["saturated_fraction"] = stats.saturated_fraction
        for ev in verdict_events:
            mon.event(ev["time"], ev["kind"], ev["detail"])
        mon.events.sort(key=lambda ev: ev["time"])      # stable: same-time events keep order
        status = final_status(stats.rms_final, mon.stop, mon.stalled or verdict["progress_stalled"],
                              interrupted, retreated=verdict["retreated_at"] is not None)
        out: dict[str, Any] = {
            "status": status, "success": status in SUCCESS, "scenario": s.name,
            "configuration": s.configuration, "controller": self.law,
            "backend": self.backend_name, "method": self.method, "dt": self.dt,
            "T": self.n_steps * self.dt, "log_every": self.log_every,
            **stats.summary(), **self.controller.summary_fields(),
            "stability_limit": STABILITY_LIMIT[self.stability_method],
            "sign_flipped_at_start": self.sign_flipped_at_start,
            "interrupted": interrupted, "wall_s": wall, "events": list(mon.events),
            **verdict, "joint_limit_hits": mon.joint_limit_hits,
            "sensing": s.sensing.to_input() if s.sensing.active else None,
        }
        if out["u_max"] is None:
            out["u_max"] = "none"
        provenance = getattr(self.be, "provenance", None)
        if callable(provenance):
            out["provenance"] = provenance()
        out.update(mon.summary())
        return out


def simulate(scenario: Scenario | str | os.PathLike[str], backend: Any = "c",
             controller: str | None = None, progress: bool = False,
             stop_event: _StopEvent | None = None, thresholds: Thresholds | None = None,
             interruptible: bool = True, log_every: int = 1) -> SimResult:
    """Run ``scenario`` (a Scenario, built-in name or file) in closed loop; see the module doc.

    Summary keys: ``status``, ``success``, ``rms_final``, ``rms_at`` (RMS at 0.5/1/2/5/10 s, those
    ≤ T; null past an early stop), ``t_1px``, ``t_05px``, ``t_01px`` (first time below; null if
    never), ``pred_rms_final``, ``max_abs_u``, ``min_z_hat``, ``min_z``, ``projection_steps``,
    ``sign_flips``, ``v_increases``, ``events``, ``wall_s``, ``backend``, ``controller``,
    ``steps``, ``log_every`` and more (k, α, Γ(0) factor, stability numbers, σ minima,
    thresholds, ``provenance`` when the backend reports it), the verdicts of
    :mod:`~vsgen.runtime.sim.verdicts` (``pose_error_m``, ``pose_error_deg``,
    ``joint_error_rad``, ``max_retreat_m``, ``saturated_fraction``, ``progress_rate``,
    ``retreated_at``), ``joint_limit_hits`` and ``sensing`` (the sensing keys, or null).
    """
    return Simulation(scenario, backend, controller, thresholds, log_every).run(
        progress, stop_event, interruptible)
