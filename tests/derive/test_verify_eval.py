"""The verification's evaluator (derive/verify_eval.py): an identity side compiled from its
SymEngine text gives the values of SymEngine's own Lambdify at every state, expressions it
cannot print exactly fall back to Lambdify, and the gathered symbol vector is the table's."""
from __future__ import annotations

import numpy as np
import pytest
import symengine as se

from vsgen.derive.identities import identities
from vsgen.derive.layout import symbol_values
from vsgen.derive.sampling import Evaluator, sample_state
from vsgen.derive.verify_eval import FastEvaluator


@pytest.fixture(scope="module")
def sampled(models):
    m = models["camera_in_hand"]
    ev = FastEvaluator(m)
    rng = np.random.default_rng(3)
    return m, ev, [sample_state(m, ev, rng) for _ in range(4)]


def test_compiled_sides_match_lambdify_at_every_state(sampled):
    m, ev, states = sampled
    plain = Evaluator(m)
    vectors = np.array([st["vector"] for st in states])
    for key in ("W3", "z", "ptilde"):
        ident = next(i for i in identities(m) if i.key == key)
        got = ev.many(ident.rhs, vectors)
        assert ev._function(ident.rhs) is not None          # the compiled route, not Lambdify
        ref = np.array([plain(se.DenseMatrix(len(ident.rhs), 1, list(ident.rhs)), st)
                        for st in states])
        assert got.shape == ref.shape == (len(states), len(ident.rhs))
        assert np.allclose(got, ref, rtol=1e-12, atol=1e-12 * np.max(np.abs(ref)))


def test_a_float_constant_or_an_unknown_function_falls_back_to_lambdify(sampled):
    m, ev, states = sampled
    x, y = m.s.nu[0], m.s.nu[1]
    vectors = np.array([st["vector"] for st in states])
    i, j = ev.symbols.index(x), ev.symbols.index(y)
    for exprs, want in (([x * se.RealDouble(1 / 3), y], [vectors[:, i] / 3, vectors[:, j]]),
                        ([se.sin(x) + 1], [np.sin(vectors[:, i]) + 1])):
        got = ev.many(exprs, vectors)
        assert ev._function(exprs) is None
        assert np.allclose(got, np.array(want).T, rtol=1e-15)


def test_constants_broadcast_to_every_state(sampled):
    _, ev, states = sampled
    vectors = np.array([st["vector"] for st in states])
    got = ev.many([se.Integer(0), se.Rational(1, 3)], vectors)
    assert got.shape == (len(states), 2) and np.all(got[:, 0] == 0) and np.all(got[:, 1] == 1 / 3)


def test_gathered_vector_is_the_tables(sampled):
    m, ev, states = sampled
    rng = np.random.default_rng(0)
    arrays = {"A_bar": rng.normal(size=(2, 3)), "R_r": rng.normal(size=(3, 3)),
              "x_p": rng.normal(size=(3, m.n_points)), "p": rng.normal(size=2 * m.n_points),
              "Theta": rng.normal(size=m.p)}          # R_c, p_c, nu, ... absent: zeros
    assert np.array_equal(ev.vector(arrays), symbol_values(ev.names, arrays, ev.table))
