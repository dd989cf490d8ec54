"""V's monotonicity check is tied to the size of one integration step, not to |V|."""
import numpy as np

from vsgen.runtime.sim.monitors import HealthMonitor

P_IN = np.array([100.0, 100.0, 500.0, 100.0, 500.0, 400.0, 100.0, 400.0])
Z = np.full(4, 0.5)
U = np.full(6, 0.1)


def _run(values) -> HealthMonitor:
    m = HealthMonitor(width=640, height=480, n_points=4, dt=1e-3)
    for i, V in enumerate(values):
        m.sample(i * 1e-3, P_IN, Z, 0.4, U, 0.1, V=V)
    return m


def test_small_rise_of_a_large_V_is_counted():
    """|V| ≈ 1.35e6 (the parameter term), steps of −1e-6: a rise of 1e-5 is 10× a step and
    must count, although it is 1e-11 of |V| (a tolerance of 1e-9·|V| would miss it)."""
    V = list(1.35e6 - 1e-6 * np.arange(200))
    V.append(V[-1] + 1e-5)
    m = _run(V)
    assert m.v_increases == 1
    s = m.summary()
    assert s["v_max_increase"] == V[-1] - V[-2] and s["v_first_increase"] == 0.2


def test_round_off_is_not_an_increase():
    """A rise below the round-off of V and 1 % of the step is not counted."""
    V = list(10.0 - 1e-3 * np.arange(200))
    V.append(V[-1] + 5e-6)          # 0.5 % of the previous step
    m = _run(V)
    assert m.v_increases == 0
    assert m.summary()["v_max_increase"] == V[-1] - V[-2]     # reported, though not counted
