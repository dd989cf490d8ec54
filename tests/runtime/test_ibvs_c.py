"""IBVS's ideal loop in the laws' generated C (CIbvsLoop) against the numpy loop (IbvsLoop, L⁺e by
least squares) on the same backend functions, and its failure path (L rank deficient)."""
from __future__ import annotations

import numpy as np
import pytest

from vsgen.runtime import scenario as sc
from vsgen.runtime.backends.base import BackendError
from vsgen.runtime.backends.law_loop import CLawLoop
from vsgen.runtime.laws.base import LoopFailure
from vsgen.runtime.laws.ibvs import CIbvsLoop, IbvsLoop, IbvsState
from vsgen.runtime.sim.simulation import Simulation

T, DT = 0.3, 1e-3


def _controller(law: str, **over):
    s = sc.with_overrides(sc.load("S1"), {"integrator.T": T, "controller.law": law, **over})
    return Simulation(s, "c").controller


@pytest.mark.parametrize("law, over", [("ibvs_wrong", {}), ("ibvs_true", {}),
                                       ("ibvs_wrong", {"controller.ibvs_gain": 8.0,
                                                       "controller.u_max": 0.3})])
def test_the_c_loop_is_the_least_squares_loop(law, over) -> None:
    ctl = _controller(law, **over)
    c = ctl.loop()
    assert isinstance(c, CIbvsLoop)                    # the C backend takes the C loop
    s, n = ctl.scenario, round(T / DT)
    py = IbvsLoop(ctl.be, s, ctl._theta_used(), s.controller.ibvs_gain, s.controller.u_max)
    a, la = c.run(ctl.initial_state(c), DT, n)
    b, lb = py.run(IbvsState(np.array(s.q0, float), ctl._theta_used()), DT, n)
    motion = float(np.max(np.abs(lb["q"][-1] - lb["q"][0])))
    assert motion > 1e-3                               # the arm moved: the check can fail
    assert np.max(np.abs(a.q - b.q)) < 1e-9 * motion
    for key in ("u", "p", "p_hat", "z_hat", "scale"):
        np.testing.assert_allclose(la[key], lb[key], rtol=1e-8, atol=1e-9, err_msg=key)
    np.testing.assert_array_equal(la["theta_hat"], lb["theta_hat"])   # Θ stays frozen
    if "controller.u_max" in over:
        assert np.min(la["scale"]) < 1.0               # the limit acted in both


def test_a_different_gain_is_a_different_motion() -> None:
    """Mutation of the options: the C loop really uses the gain it is given."""
    ctl = _controller("ibvs_wrong")
    s = ctl.scenario
    one, two = (CIbvsLoop(ctl.be, s, ctl._theta_used(), g, None) for g in (1.0, 2.0))
    a, _ = one.run(one.initial_state(np.array(s.q0, float)), DT, 50)
    b, _ = two.run(two.initial_state(np.array(s.q0, float)), DT, 50)
    assert np.max(np.abs(a.q - b.q)) > 1e-6


def test_where_least_squares_fails_too_the_run_stops_with_the_rows_before() -> None:
    """Θ used = 0: no finite L (the predicted depths are 0); the C step fails, the
    least-squares step fails as well, and the loop raises IbvsLoop's failure at step 0."""
    ctl = _controller("ibvs_wrong")
    s = ctl.scenario
    dead = CIbvsLoop(ctl.be, s, np.zeros_like(ctl._theta_used()), 1.0, None)
    with pytest.raises(LoopFailure, match="least squares") as e:
        dead.run(dead.initial_state(np.array(s.q0, float)), DT, 20)
    assert e.value.at == 0 and e.value.logs is not None and len(e.value.logs["q"]) == 0
    with pytest.raises(LoopFailure, match="least squares"):
        dead.lsq.run(IbvsState(np.array(s.q0, float), dead.theta), DT, 20)


def test_a_chunk_with_failing_c_steps_is_the_least_squares_motion(monkeypatch) -> None:
    """The C run fails, the replay's C steps fail from the 8th on: those are taken by least
    squares, and the chunk is IbvsLoop's motion (a mutation of the fallback fails here)."""
    ctl = _controller("ibvs_wrong")
    s = ctl.scenario
    loop = ctl.loop()
    state = ctl.initial_state(loop)
    real_step, calls = CLawLoop.step, []

    def failing_run(self, *a, **k):
        raise BackendError("laws sim_run failed (code 7): not positive definite")

    def step(self, st, dt, method="rk4"):
        calls.append(st.t)
        if len(calls) > 7:
            raise BackendError("laws sim_step failed (code 7): not positive definite")
        return real_step(self, st, dt, method)
    monkeypatch.setattr(CLawLoop, "run", failing_run)
    monkeypatch.setattr(CLawLoop, "step", step)
    end, rows = loop.run(state, DT, 20)
    py = IbvsLoop(ctl.be, s, ctl._theta_used(), s.controller.ibvs_gain, s.controller.u_max)
    ref, ref_rows = py.run(IbvsState(np.array(s.q0, float), ctl._theta_used()), DT, 20)
    assert len(calls) == 20 and end.t == pytest.approx(20 * DT)
    np.testing.assert_allclose(end.q, ref.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rows["u"], ref_rows["u"], rtol=1e-9, atol=1e-12)
    assert np.max(np.abs(end.q - state.q)) > 1e-5                 # it moved
