"""The paired statistics against published values and against sums computed another way."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from vsgen.studies import stats


@pytest.mark.parametrize("k, n, lo, hi", [
    (0, 10, 0.0, 0.2775),       # Newcombe (1998), Wilson score interval, 95 %
    (10, 10, 0.7225, 1.0),
    (5, 10, 0.2366, 0.7634),
    (1, 29, 0.0061, 0.1718),
])
def test_wilson_matches_published_values(k, n, lo, hi):
    got = stats.wilson(k, n)
    assert got == pytest.approx((lo, hi), abs=5e-5)


def test_wilson_is_not_the_wald_interval():
    # mutation: the textbook Wald interval p ± z sqrt(p(1-p)/n) collapses to (0, 0) at 0/10
    p = 0.0
    wald = (p - stats.Z95 * math.sqrt(p * (1 - p) / 10), p + stats.Z95 * math.sqrt(p * (1 - p) / 10))
    assert stats.wilson(0, 10)[1] > wald[1] + 0.2
    with pytest.raises(ValueError):
        stats.wilson(11, 10)


def _sign_p_by_enumeration(n: int, k: int) -> float:
    """P(|K − n/2| >= |k − n/2|) counted over all 2^n sign patterns."""
    far = sum(1 for signs in itertools.product((0, 1), repeat=n)
              if abs(sum(signs) - n / 2) >= abs(k - n / 2))
    return far / 2 ** n


@pytest.mark.parametrize("n, k", [(10, 2), (10, 5), (9, 0), (12, 9), (1, 1)])
def test_sign_test_exact_p_equals_enumeration(n, k):
    d = [1.0] * k + [-1.0] * (n - k) + [0.0, 0.0]   # ties are dropped
    t = stats.sign_test(d)
    assert (t.n, t.positive, t.negative, t.ties) == (n, k, n - k, 2)
    assert t.p == pytest.approx(_sign_p_by_enumeration(n, k), rel=1e-12)


def test_sign_test_known_value_and_censored_values():
    assert stats.sign_test([1] * 2 + [-1] * 8).p == pytest.approx(0.109375)
    t = stats.sign_test([math.inf, -1.0, -2.0, math.nan])   # inf counts, NaN (missing) dropped
    assert (t.n, t.positive, t.negative) == (3, 1, 2)
    assert stats.sign_test([0.0, 0.0]).p is None


def _wilcoxon_p_by_enumeration(d: np.ndarray) -> float:
    """Two-sided p of W+ over all 2^n sign flips of the ranks (no ties)."""
    r = np.argsort(np.argsort(np.abs(d))) + 1.0
    w = r[d > 0].sum()
    total = r.sum()
    lo = min(w, total - w)
    sums = [sum(r[i] for i in range(len(r)) if s[i]) for s in itertools.product((0, 1), repeat=len(r))]
    return min(1.0, 2 * sum(1 for s in sums if s <= lo) / len(sums))


def test_wilcoxon_exact_equals_enumeration():
    rng = np.random.default_rng(3)
    for shift in (0.0, 0.4, 1.5):
        d = rng.normal(shift, 1.0, size=10)
        t = stats.wilcoxon(d)
        assert t.method == "exact"
        assert t.p == pytest.approx(_wilcoxon_p_by_enumeration(d), rel=1e-12)


def test_wilcoxon_known_value_and_normal_approximation(monkeypatch):
    # all 8 differences positive: W+ = 36, the exact two-sided p is 2/256
    assert stats.wilcoxon(np.arange(1.0, 9.0)).p == pytest.approx(2 / 256)
    rng = np.random.default_rng(5)
    for shift in (0.0, 0.3, 0.6):
        d = rng.normal(shift, 1.0, size=40)
        exact = stats.wilcoxon(d)
        monkeypatch.setattr(stats, "EXACT_WILCOXON_MAX_N", 0)
        approx = stats.wilcoxon(d)
        monkeypatch.undo()
        assert (exact.method, approx.method) == ("exact", "normal")
        assert approx.p == pytest.approx(exact.p, abs=0.01)
    with pytest.raises(ValueError):
        stats.wilcoxon([1.0, math.inf])


def test_quantile_keeps_never_reached_values():
    assert stats.quantile([1.0, math.inf, math.inf], 0.5) == math.inf
    assert stats.quantile([1.0, 2.0, math.inf, math.inf], 0.5) == 2.0
    assert stats.quantile([3.0, 1.0, 2.0, 4.0], 0.9) == 4.0


def test_bootstrap_interval_covers_and_narrows():
    rng = np.random.default_rng(0)
    small, big = rng.normal(5, 1, 20), rng.normal(5, 1, 400)
    lo_s, hi_s = stats.bootstrap_ci(small, 0.5)
    lo_b, hi_b = stats.bootstrap_ci(big, 0.5)
    assert lo_s <= stats.quantile(small, 0.5) <= hi_s and lo_b < 5 < hi_b
    assert hi_b - lo_b < 0.5 * (hi_s - lo_s)
    assert stats.bootstrap_ci(small, 0.5) == (lo_s, hi_s)     # seeded: reproducible
    # the vectorised resample quantile is numpy's inverted_cdf, row by row
    rows = np.sort(rng.normal(size=(50, 7)), axis=1)
    for q in (0.1, 0.5, 0.9, 1.0):
        want = [np.quantile(r, q, method="inverted_cdf") for r in rows]
        np.testing.assert_array_equal(stats._sorted_quantile(rows, q), want)


def test_paired_differences_ties_of_never():
    d = stats.paired_differences([math.inf, 2.0, None, 1.0], [math.inf, 1.0, 3.0, math.inf])
    assert d[0] == 0 and d[1] == 1.0 and math.isnan(d[2]) and d[3] == -math.inf
