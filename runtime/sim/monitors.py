"""Health monitors of a closed-loop run, and the rule that turns a run into its final status.

Every detected event is logged with its time (and the point index where one applies) as
``{"time": t, "kind": kind, "detail": text[, "point": i]}`` (points numbered from 1) and the
counts go into the summary. What is watched, and the documented thresholds (:class:`Thresholds`):

Before the run (:meth:`HealthMonitor.pre_run`, events at t = 0)
  * ``gain_above_stability_limit``: the fastest mode of the error dynamics linearised at t = 0,
    ``k·λmax(Z⁻¹Π̂Π̂ᵀ)·dt`` (true depths Z; for IBVS ``λ·max|eig(L L̂⁺)|·dt``), exceeds the
    integrator's stability limit on the negative real axis (RK4 2.785, Euler 2).
  * ``alpha_below_max_depth``: α < max_i z_i(0) (docs/errata-background.md#erratum-7: the
    Lyapunov step needs α > max z).
  * ``predicted_depth_below_epsilon`` (some ẑ_i(0) < ε), ``sign_flip`` (sign-branch guard).

Every sample (:meth:`HealthMonitor.check_rows` on a chunk of samples, numpy over the rows:
:mod:`~vsgen.runtime.sim.row_checks`; :meth:`HealthMonitor.sample` for one; the first three stop
the run, checked in this order)
  * ``diverged``: a non-finite state/output, RMS error > ``diverge_factor`` × its initial value
    (or × ``tol_px`` if that is larger), a pixel coordinate beyond ``pixel_limit`` in magnitude,
    or chatter, the signature of a gain above the discrete stability limit: the applied u
    reverses direction (uₙ·uₙ₋₁ < 0, both |u|∞ > ``stall_u``) in ``chatter_reversals`` of the
    last ``chatter_window`` steps. A smooth solution never does that at 1 kHz; S1 with
    k = 4e-4 does ~26 times in 100 steps while its error stays bounded near 0.4 px (a chaotic
    numerical oscillation, not a solution of the ODE), every stable reference run 0 times.
  * ``depth_lost``: a true depth z_i ≤ 0 (point index).
  * ``fov_exit``: a true feature point outside [0, width] × [0, height] (point index).
  * ``stalled`` (does not stop): |u|∞ < ``stall_u`` continuously for more than ``stall_time``
    while the RMS error is above ``tol_px``.
  * ``v_increase``: V(t+dt) − V(t) > ``v_step_rel``·|V(t) − V(t−dt)| + ``v_ulps``·eps·|V(t)|
    (counted; first time and largest relative counted increase reported, and
    ``v_max_increase``, the largest one-step rise of V whether counted or not). The tolerance is
    the size of what the integrator can get wrong in one step: a fraction of the step's own
    change (RK4's local error at the stability numbers of these runs is far below 1 % of
    the increment) plus the round-off of evaluating V. A tolerance relative to |V| alone
    would be dominated by the parameter term Θ̃ᵀΓ⁻¹Θ̃ and exceed the late steps' change by
    orders of magnitude. Not applied to the IBVS baselines, which have no V.
  * ``projection`` (edge-triggered; active steps counted) and ``sign_flip``.

Every ``check_period`` seconds (:meth:`HealthMonitor.periodic`)
  * ``alpha_below_depth``: a true depth exceeds α (once).
  * ``J_r_near_singular``: σ_min(J_r) < ``sigma_J`` (PUMA wrist/elbow singularities).
  * ``Pi_hat_ill_conditioned``: σ_min(Π̂)/σ_max(Π̂) < ``sigma_Pi_rel`` (Π̂ 2N×6 loses rank: the
    transpose law then has a direction it cannot correct). For IBVS the same test on L̂.
  Both are edge-triggered (an event when the condition starts); the minima are in the summary.

With a sensing model (:mod:`vsgen.runtime.scenario.sensing`), every sample also
  * ``fov_exit`` with ``on_fov_exit = "continue"``: logged when a point leaves (edge-triggered),
    the run goes on with the feature dropped; ``features_lost`` stops the run when fewer than
    ``min_features`` (3) features remain visible.
  * ``joint_limit``: a joint newly stopped at q_min/q_max (counted: ``joint_limit_hits``).
  * the chatter test is off when noise enters the loop (noise reverses a small u at every
    frame; that is not numerical instability).

Final status (:func:`final_status`), with ``rms_final`` the RMS pixel error per point
``sqrt(Σ_i |e_i|² / N)`` at the last sample, in this order:
  ``interrupted`` (user stop), then a stopping monitor (``diverged``, ``depth_lost``,
  ``fov_exit``, ``features_lost``), else ``converged`` if rms_final ≤ 0.5 px, ``ok`` if
  0.5 < rms_final < 1 px, else ``retreated`` if the retreat rule of
  :mod:`~vsgen.runtime.sim.verdicts` fired, ``stalled`` if the progress rule (or the |u| stall
  above) fired, else ``not_converged``. Only ``converged`` and ``ok`` are successes
  (:data:`SUCCESS`).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from vsgen.runtime.sim.row_checks import Rows, check_rows

__all__ = ["Thresholds", "HealthMonitor", "final_status", "STATUSES", "SUCCESS", "STOPPING",
           "STABILITY_LIMIT", "CONVERGED_PX", "OK_PX", "singular_values"]

STATUSES = ("converged", "ok", "stalled", "retreated", "diverged", "fov_exit", "depth_lost",
            "features_lost", "not_converged", "interrupted")
SUCCESS = ("converged", "ok")
STOPPING = ("diverged", "depth_lost", "fov_exit", "features_lost")
# |R(z)| <= 1 on the negative real axis: RK4 up to z = -2.785, explicit Euler up to z = -2.
STABILITY_LIMIT = {"rk4": 2.785, "euler": 2.0}
CONVERGED_PX = 0.5
OK_PX = 1.0


@dataclass(frozen=True)
class Thresholds:
    """Monitor thresholds (units: px, rad/s, s; see the module docstring)."""
    tol_px: float = 1.0            # RMS error above which a tiny |u| is a stall
    stall_u: float = 1e-4          # |u|inf below this (rad/s) counts as "not moving"
    stall_time: float = 0.5        # s of continuous "not moving" before a stall is declared
    diverge_factor: float = 10.0   # RMS error above this multiple of its initial value
    pixel_limit: float = 1e4       # |pixel coordinate| beyond this is divergence
    v_step_rel: float = 1e-2       # V increase counted above this × the previous step's |ΔV| ...
    v_ulps: float = 64.0           # ... plus this many ulps of |V| (round-off of V)
    chatter_window: int = 100      # steps in the sliding window of the chatter test
    chatter_reversals: int = 10    # reversals of u within the window that mean instability
    sigma_J: float = 1e-3          # σmin(J_r) below this: near a kinematic singularity
    sigma_Pi_rel: float = 1e-4     # σmin/σmax of Π̂ (or L̂) below this: rank loss
    check_period: float = 0.01     # s between the σ checks
    max_events_per_kind: int = 20  # further events of a kind are counted, not listed
    min_features: int = 3          # fewer visible features than this: features_lost


def final_status(rms_final: float, stop: str | None, stalled: bool,
                 interrupted: bool = False, retreated: bool = False) -> str:
    """The run's status from its last RMS error and what the monitors saw (module docstring)."""
    if interrupted:
        return "interrupted"
    if stop is not None:
        return stop
    if not math.isfinite(rms_final):
        return "diverged"
    if rms_final <= CONVERGED_PX:
        return "converged"
    if rms_final < OK_PX:
        return "ok"
    if retreated:
        return "retreated"
    return "stalled" if stalled else "not_converged"


def singular_values(M: np.ndarray) -> np.ndarray:
    """The singular values of M (a matrix or a stack); LinAlgError if M is not finite, raised
    before LAPACK sees it (LAPACK prints to stdout on a non-finite input, then fails)."""
    if not np.all(np.isfinite(M)):
        raise np.linalg.LinAlgError("a non-finite matrix")
    return np.linalg.svd(M, compute_uv=False)


class HealthMonitor:
    """Watches one run; :meth:`sample` returns a stopping status or None."""

    def __init__(self, *, width: float, height: float, n_points: int, dt: float,
                 thresholds: Thresholds | None = None, watch_v: bool = True,
                 fov_continue: bool = False, chatter: bool = True) -> None:
        self.th = thresholds or Thresholds()
        self.fov_continue, self.chatter = fov_continue, chatter
        self._outside = np.zeros(int(n_points), dtype=bool)
        self.joint_limit_hits = 0
        self.W, self.H, self.n_points, self.dt = float(width), float(height), int(n_points), float(dt)
        self.watch_v = watch_v
        self.events: list[dict[str, Any]] = []
        self._kind_counts: dict[str, int] = {}
        self._inv_hi = 1.0 / np.tile([self.W, self.H], self.n_points)
        self.rms0: float | None = None
        self.stop: str | None = None
        # chatter
        self._u_prev: np.ndarray | None = None
        self._u_prev_inf = 0.0
        self._reversals: deque[bool] = deque(maxlen=self.th.chatter_window)
        self._n_reversals = 0
        # stall
        self._still_since: float | None = None
        self.stalled = False
        self.stall_time: float | None = None
        # V
        self._V_prev: float | None = None
        self._dV_prev = 0.0
        self.v_increases = 0
        self.v_max_increase = 0.0
        self.v_first_increase: float | None = None
        self.v_max_rel_increase = 0.0
        # projection and sign guard
        self.projection_steps = 0
        self._proj_prev = False
        self.sign_flips = 0
        # depths against alpha
        self.alpha: float | None = None
        self._alpha_warned = False
        # periodic
        self.period_steps = max(1, int(round(self.th.check_period / self.dt)))
        self.sigma_min_J = math.inf
        self.sigma_rel_Pi = math.inf
        self._J_low = False
        self._Pi_low = False
        self.stability_number: float | None = None

    # ------------------------------------------------------------ events
    def event(self, t: float, kind: str, detail: str, point: int | None = None,
              **extra: Any) -> None:
        """Log an event (listed up to ``max_events_per_kind`` a kind, always counted)."""
        n = self._kind_counts.get(kind, 0) + 1
        self._kind_counts[kind] = n
        if n > self.th.max_events_per_kind:
            return
        ev: dict[str, Any] = {"time": float(t), "kind": kind, "detail": detail}
        if point is not None:
            ev["point"] = int(point)
        ev.update(extra)
        self.events.append(ev)

    @property
    def event_counts(self) -> dict[str, int]:
        """How many times each kind of event happened (including unlisted ones)."""
        return dict(self._kind_counts)

    # ------------------------------------------------------------ before the run
    def pre_run(self, *, method: str, stability_number: float, what: str, alpha: float | None,
                z0: np.ndarray, z_hat0: np.ndarray | None, epsilon: float | None) -> None:
        """Warnings before the run (events at t = 0); see the module docstring."""
        self.stability_number = float(stability_number)
        limit = STABILITY_LIMIT[method]
        if not self.stability_number <= limit:
            self.event(0.0, "gain_above_stability_limit",
                       f"{what} = {self.stability_number:.3g} exceeds the {method} stability "
                       f"limit {limit} at t = 0: the discrete loop may diverge (lower the gain "
                       "or dt)",
                       value=self.stability_number, limit=limit)
        self.alpha = alpha
        zmax = float(np.max(z0))
        if alpha is not None and alpha < zmax:
            self._alpha_warned = True
            self.event(0.0, "alpha_below_max_depth",
                       f"alpha = {alpha:.4g} < max true depth {zmax:.4g} m: the Lyapunov step "
                       "needs alpha > max z_i (docs/errata-background.md#erratum-7); V may increase or the run stall",
                       point=int(np.argmax(z0)) + 1)
        if z_hat0 is not None and epsilon is not None:
            for i in np.flatnonzero(np.asarray(z_hat0) < epsilon):
                self.event(0.0, "predicted_depth_below_epsilon",
                           f"predicted depth of point {i + 1} at t = 0 is {z_hat0[i]:.4g} m "
                           f"< epsilon = {epsilon:g} m (the projection will act)", point=i + 1)

    # ------------------------------------------------------------ every sample
    def check_rows(self, rows: Rows) -> tuple[int, str | None]:
        """Check a chunk of samples in order (:func:`~vsgen.runtime.sim.row_checks.check_rows`):
        (rows checked, "diverged" / "depth_lost" / "fov_exit" / "features_lost" or None)."""
        return check_rows(self, rows)

    def sample(self, t: float, p: np.ndarray, z: np.ndarray, rms: float, u: np.ndarray,
               u_inf: float, V: float | None = None, finite: bool = True,
               proj_active: int = 0) -> str | None:
        """Check one sample (a chunk of one row); returns the stopping status or None."""
        rows = Rows(t=np.array([t], float), p=np.asarray(p, float)[None],
                    z=np.asarray(z, float)[None], rms=np.array([rms], float),
                    u=np.asarray(u, float)[None], uinf=np.array([u_inf], float),
                    V=None if V is None else np.array([V], float),
                    finite=np.array([finite]), proj_active=np.array([proj_active]))
        return check_rows(self, rows)[1]

    def sensing(self, t: float, n_visible: int, limit_hits: int, q: np.ndarray) -> str | None:
        """The sensing model's checks of one sample: joint limits, features left."""
        if limit_hits:
            self.joint_limit_hits += limit_hits
            self.event(t, "joint_limit", self.joint_limit_detail(limit_hits, q))
        if n_visible < self.th.min_features:
            return self.features_lost(t, n_visible)
        return None

    @staticmethod
    def joint_limit_detail(limit_hits: int, q: np.ndarray) -> str:
        """The text of a ``joint_limit`` event."""
        return (f"{limit_hits} joint(s) stopped at a position limit "
                f"(q = {np.array2string(np.asarray(q), precision=3)})")

    def features_lost(self, t: float, n_visible: int) -> str:
        """Stop: fewer than ``min_features`` features in the image."""
        return self._stop(t, "features_lost", f"only {n_visible} feature(s) left in the "
                          f"image (fewer than {self.th.min_features})")

    def _depth_lost(self, t: float, z: np.ndarray) -> str:
        i = int(np.argmin(z))
        return self._stop(t, "depth_lost", f"true depth of point {i + 1} is {z[i]:.4g} m "
                          "(behind the camera)", point=i + 1)

    def reset_v(self) -> None:
        """Forget the previous V (after a deliberate jump such as a sign flip)."""
        self._V_prev = None

    def sign_flip(self, t: float, detail: str) -> None:
        """Record a sign-branch flip Θ̂ → −Θ̂."""
        self.sign_flips += 1
        self.reset_v()
        self.event(t, "sign_flip", detail)

    def _stop(self, t: float, status: str, detail: str, point: int | None = None) -> str:
        self.stop = status
        self.event(t, status, detail, point=point)
        return status

    # ------------------------------------------------------------ periodic
    def periodic(self, t: float, J_r: np.ndarray | None, Pi: np.ndarray | None,
                 what: str = "Pi_hat", z: np.ndarray | None = None) -> None:
        """σ_min checks of J_r and of Π̂ (or L̂), and true depths against α; call every
        ``period_steps`` samples. Raises LinAlgError on a non-finite matrix (after the checks
        that could be made)."""
        sJ = sPi = None
        try:
            if J_r is not None:
                sJ = singular_values(J_r)
            if Pi is not None:
                sPi = singular_values(Pi)
        except np.linalg.LinAlgError:
            self.periodic_values(t, sJ, None, what, z)
            raise
        self.periodic_values(t, sJ, sPi, what, z)

    def periodic_values(self, t: float, sv_J: np.ndarray | None, sv_Pi: np.ndarray | None,
                        what: str = "Pi_hat", z: np.ndarray | None = None) -> None:
        """:meth:`periodic` from the singular values (descending) of J_r and Π̂ (None: skip)."""
        th = self.th
        if z is not None and self.alpha is not None and not self._alpha_warned:
            zmax = float(np.max(z))
            if zmax > self.alpha:
                self._alpha_warned = True
                self.event(t, "alpha_below_depth", f"true depth {zmax:.4g} m exceeds alpha = "
                           f"{self.alpha:.4g} (docs/errata-background.md#erratum-7)", point=int(np.argmax(z)) + 1)
        if sv_J is not None:
            smin = float(sv_J[-1])
            self.sigma_min_J = min(self.sigma_min_J, smin)
            low = smin < th.sigma_J
            if low and not self._J_low:
                self.event(t, "J_r_near_singular", f"sigma_min(J_r) = {smin:.3g} < "
                           f"{th.sigma_J:g} (kinematic singularity)", value=smin)
            self._J_low = low
        if sv_Pi is not None:
            s = sv_Pi
            rel = float(s[-1] / s[0]) if s[0] > 0 else 0.0
            self.sigma_rel_Pi = min(self.sigma_rel_Pi, rel)
            low = rel < th.sigma_Pi_rel
            if low and not self._Pi_low:
                self.event(t, f"{what}_ill_conditioned", f"sigma_min/sigma_max of {what} = "
                           f"{rel:.3g} < {th.sigma_Pi_rel:g}", value=rel)
            self._Pi_low = low

    # ------------------------------------------------------------ summary
    def summary(self) -> dict[str, Any]:
        """Monitor fields of the run summary."""
        def fin(x: float) -> float | None:
            return None if x is None or not math.isfinite(x) else float(x)
        return {
            "projection_steps": self.projection_steps,
            "sign_flips": self.sign_flips,
            "v_increases": self.v_increases if self.watch_v else None,
            "v_first_increase": self.v_first_increase,
            "v_max_increase": self.v_max_increase if self.watch_v else None,
            "v_max_rel_increase": self.v_max_rel_increase if self.watch_v else None,
            "stall_time": self.stall_time,
            "sigma_min_J": fin(self.sigma_min_J),
            "sigma_rel_min_Pi": fin(self.sigma_rel_Pi),
            "stability_number": self.stability_number,
            "event_counts": self.event_counts,
            "thresholds": asdict(self.th),
        }
