"""Small-sample statistics of a paired comparison (numpy and the standard library only).

* :func:`wilson`: the Wilson score interval of a success fraction.
* :func:`quantile` and :func:`bootstrap_ci`: quantiles that never interpolate (a censored value,
  ``inf`` for "never reached", stays a sample value) and their percentile-bootstrap interval.
* :func:`sign_test`: the exact two-sided sign test of paired differences (ties dropped); on
  success/failure pairs it is the exact McNemar test.
* :func:`wilcoxon`: the two-sided Wilcoxon signed-rank test (exact distribution for small samples
  without ties, else the normal approximation with tie and continuity corrections).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["wilson", "quantile", "bootstrap_ci", "sign_test", "wilcoxon", "PairedTest", "paired_differences",
           "Z95", "EXACT_WILCOXON_MAX_N"]

Z95 = 1.959963984540054          # the standard normal's 97.5 % point
EXACT_WILCOXON_MAX_N = 50


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of k successes in n trials ((0, 1) when n = 0)."""
    if not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return 0.0, 1.0
    p = k / n
    d = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / d
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, centre - half), min(1.0, centre + half)


def quantile(x: ArrayLike, q: float) -> float:
    """The smallest sample value whose empirical CDF is >= q (numpy's ``inverted_cdf``).

    It never interpolates, so ``inf`` (a run that never reached a level) is a legitimate value:
    the median of [1, inf, inf] is inf, i.e. "not reached by half of the runs"."""
    a = np.asarray(x, dtype=float)
    if a.size == 0:
        return math.nan
    return float(np.quantile(a, q, method="inverted_cdf"))


def _sorted_quantile(s: NDArray[np.float64], q: float) -> NDArray[np.float64]:
    """:func:`quantile` of each row of the row-sorted ``s``."""
    n = s.shape[-1]
    k = max(int(math.ceil(q * n - 1e-12)) - 1, 0)
    return s[..., k]


def bootstrap_ci(x: ArrayLike, q: float, n_boot: int = 2000, level: float = 0.95,
                 seed: int = 0) -> tuple[float, float]:
    """Percentile-bootstrap interval of the ``q``-quantile (:func:`quantile`) of ``x``
    (``n_boot`` resamples with replacement, fixed seed: reproducible)."""
    a = np.asarray(x, dtype=float)
    if a.size == 0:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    boots = np.sort(a[rng.integers(0, a.size, size=(n_boot, a.size))], axis=1)
    vals = _sorted_quantile(boots, q)
    lo = (1.0 - level) / 2
    return quantile(vals, lo), quantile(vals, 1.0 - lo)


@dataclass(frozen=True)
class PairedTest:
    """A paired two-sided test: pairs kept (non-tied), how many favour each side, the p-value."""
    test: str
    n: int            # pairs used (ties dropped)
    positive: int     # differences > 0
    negative: int     # differences < 0
    ties: int
    p: float | None   # None when no pair is left
    method: str       # "exact" or "normal"


def _clean(d: ArrayLike) -> tuple[NDArray[np.float64], int]:
    a = np.asarray(d, dtype=float)
    a = a[~np.isnan(a)]
    nz = a[a != 0]
    return nz, int(a.size - nz.size)


def sign_test(d: ArrayLike) -> PairedTest:
    """Exact two-sided sign test of the differences ``d`` (zeros and NaN dropped; ±inf count).

    p = P(|K - n/2| >= |k - n/2|) for K ~ Binomial(n, 1/2), summed exactly with integers."""
    nz, ties = _clean(d)
    n, pos = int(nz.size), int(np.count_nonzero(nz > 0))
    if n == 0:
        return PairedTest("sign", 0, 0, 0, ties, None, "exact")
    lo = min(pos, n - pos)
    tail = sum(math.comb(n, i) for i in range(lo + 1))
    p = 1.0 if 2 * lo == n else min(1.0, 2 * tail / 2 ** n)
    return PairedTest("sign", n, pos, n - pos, ties, p, "exact")


def _ranks(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Ranks 1..n of ``a``, ties given their average rank."""
    order = np.argsort(a, kind="mergesort")
    s = a[order]
    ranks = np.empty(a.size)
    i = 0
    while i < a.size:
        j = i
        while j + 1 < a.size and s[j + 1] == s[i]:
            j += 1
        ranks[order[i:j + 1]] = 0.5 * (i + j) + 1.0
        i = j + 1
    return ranks


def _exact_wilcoxon_p(w_plus: float, n: int) -> float:
    """Two-sided exact p of W+ under H0 (no ties): counts of subsets of {1..n} by rank sum."""
    total = n * (n + 1) // 2
    counts = [0] * (total + 1)
    counts[0] = 1
    for r in range(1, n + 1):
        for s in range(total, r - 1, -1):
            counts[s] += counts[s - r]
    w = round(w_plus)
    low = min(w, total - w)
    tail = sum(counts[: low + 1])
    return min(1.0, 2 * tail / 2 ** n)


def wilcoxon(d: ArrayLike) -> PairedTest:
    """Two-sided Wilcoxon signed-rank test of the finite differences ``d`` (zeros dropped).

    Exact when n <= :data:`EXACT_WILCOXON_MAX_N` and no |d| ties; otherwise the normal
    approximation of W+ with the tie-corrected variance and a continuity correction of 1/2."""
    nz, ties = _clean(d)
    if np.any(~np.isfinite(nz)):
        raise ValueError("the Wilcoxon test needs finite differences (use the sign test for "
                         "censored values)")
    n = int(nz.size)
    pos = int(np.count_nonzero(nz > 0))
    if n == 0:
        return PairedTest("wilcoxon", 0, 0, 0, ties, None, "exact")
    r = _ranks(np.abs(nz))
    w_plus = float(r[nz > 0].sum())
    tied = np.unique(np.abs(nz)).size < n
    if n <= EXACT_WILCOXON_MAX_N and not tied:
        return PairedTest("wilcoxon", n, pos, n - pos, ties, _exact_wilcoxon_p(w_plus, n), "exact")
    mean = n * (n + 1) / 4
    _, cnt = np.unique(np.abs(nz), return_counts=True)
    var = n * (n + 1) * (2 * n + 1) / 24 - float(np.sum(cnt ** 3 - cnt)) / 48
    if var <= 0:
        return PairedTest("wilcoxon", n, pos, n - pos, ties, 1.0, "normal")
    z = max(abs(w_plus - mean) - 0.5, 0.0) / math.sqrt(var)
    p = math.erfc(z / math.sqrt(2))
    return PairedTest("wilcoxon", n, pos, n - pos, ties, min(1.0, p), "normal")


def paired_differences(a: Sequence[float | None], b: Sequence[float | None]) -> NDArray[np.float64]:
    """a − b per pair, NaN where either is missing (inf − inf is a tie: 0)."""
    out = np.full(len(a), math.nan)
    for i, (x, y) in enumerate(zip(a, b, strict=True)):
        if x is None or y is None:
            continue
        if math.isinf(x) and math.isinf(y) and (x > 0) == (y > 0):
            out[i] = 0.0
        else:
            out[i] = float(x) - float(y)
    return out
