"""The monitors on a chunk of samples (numpy over the rows) against the same samples checked
one at a time: every event, count and carried state agrees, whatever the chunk boundaries."""
from __future__ import annotations

import numpy as np
import pytest

from vsgen.runtime.sim.monitors import HealthMonitor
from vsgen.runtime.sim.row_checks import Rows

N_ROWS = 1500


def _series(seed: int) -> Rows:
    """Samples that trip every non-stopping check: V rises, stalls, projection on and off, a
    point leaving and re-entering the image, joint-limit hits, u reversing now and then."""
    rng = np.random.default_rng(seed)
    t = np.arange(N_ROWS) * 1e-3
    p = np.tile([100.0, 100.0, 500.0, 100.0, 500.0, 400.0, 100.0, 400.0], (N_ROWS, 1))
    p[300:340, 2] = 700.0                       # point 2 outside for 40 samples
    p[900:905, 7] = -3.0                        # point 4 briefly outside
    z = np.full((N_ROWS, 4), 0.5)
    u = rng.normal(size=(N_ROWS, 6)) * 0.1
    u[::7] *= -1.0
    u[600:1300] *= 1e-5                         # |u| tiny: a stall while rms > tol
    uinf = np.max(np.abs(u), axis=1)
    rms = np.full(N_ROWS, 5.0)
    dV = np.full(N_ROWS, -1e-3)
    dV[rng.integers(0, N_ROWS, 200)] = 5e-6     # rises within the tolerance (1 % of |ΔV|)
    dV[rng.integers(0, N_ROWS, 40)] = 0.5       # counted increases
    V = 10.0 + np.cumsum(dV)
    proj = (rng.random(N_ROWS) < 0.05).astype(np.int64)
    hits = (rng.random(N_ROWS) < 0.01).astype(np.int64)
    return Rows(t=t, p=p, z=z, rms=rms, u=u, uinf=uinf, V=V, finite=np.ones(N_ROWS, bool),
                proj_active=proj, n_visible=np.full(N_ROWS, 4), limit_hits=hits,
                q=rng.normal(size=(N_ROWS, 6)))


def _cut(r: Rows, a: int, b: int) -> Rows:
    return Rows(**{k: None if v is None else v[a:b] for k, v in vars(r).items()})


def _mon() -> HealthMonitor:
    return HealthMonitor(width=640, height=480, n_points=4, dt=1e-3, fov_continue=True,
                         chatter=False)


def _state(m: HealthMonitor) -> dict:
    keys = ("v_increases", "v_max_increase", "v_first_increase", "v_max_rel_increase",
            "stalled", "stall_time", "projection_steps", "joint_limit_hits", "_n_reversals",
            "_still_since", "_V_prev", "_dV_prev", "_proj_prev", "stop")
    return {k: getattr(m, k) for k in keys} | {"events": m.events, "counts": m.event_counts,
                                                "outside": m._outside.tolist()}


@pytest.mark.parametrize("seed", [1, 2])
def test_chunks_agree_with_one_sample_at_a_time(seed: int) -> None:
    r = _series(seed)
    one = _mon()
    for j in range(N_ROWS):
        assert one.check_rows(_cut(r, j, j + 1)) == (1, None)
    rng = np.random.default_rng(seed + 10)
    cuts = np.unique(np.r_[0, rng.integers(1, N_ROWS, 30), N_ROWS])
    chunked = _mon()
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        assert chunked.check_rows(_cut(r, a, b)) == (b - a, None)
    assert _state(chunked) == _state(one)
    kinds = one.event_counts
    for kind in ("v_increase", "stalled", "projection", "fov_exit", "joint_limit"):
        assert kinds.get(kind), kind            # the series really trips each check


def test_the_first_stopping_row_ends_the_chunk() -> None:
    r = _series(3)
    r.z[777, 2] = -0.1                         # depth lost at row 777
    m = _mon()
    assert m.check_rows(_cut(r, 700, 900)) == (78, "depth_lost")
    assert m.events[-1]["kind"] == "depth_lost" and m.events[-1]["point"] == 3
    assert m.events[-1]["time"] == pytest.approx(0.777)
    r.n_visible[750] = 2                        # features lost earlier: it wins
    m = _mon()
    assert m.check_rows(_cut(r, 700, 900)) == (51, "features_lost")
    m = _mon()
    chatter = HealthMonitor(width=640, height=480, n_points=4, dt=1e-3)
    u = np.tile(np.full(6, 0.1), (60, 1)) * ((-1.0) ** np.arange(60))[:, None]
    rows = Rows(t=np.arange(60) * 1e-3, p=r.p[:60], z=r.z[:60], rms=np.ones(60), u=u,
                uinf=np.full(60, 0.1), V=None, finite=np.ones(60, bool),
                proj_active=np.zeros(60, int))
    checked, stop = chatter.check_rows(rows)
    assert stop == "diverged" and checked == 11 and "10 of the last 11" in chatter.events[-1]["detail"]
