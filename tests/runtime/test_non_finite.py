"""Non-finite matrices never reach LAPACK (it prints to stdout on them, then fails): the
monitors' singular values raise first, the conditioning figure marks them, and IBVS stops."""
from __future__ import annotations

import numpy as np
import pytest

from vsgen.runtime.io.figures.geometry import _conds
from vsgen.runtime.sim.monitors import singular_values


def test_singular_values_refuse_a_non_finite_matrix_and_agree_otherwise() -> None:
    A = np.arange(12.0).reshape(3, 4) + np.eye(3, 4)
    np.testing.assert_array_equal(singular_values(A), np.linalg.svd(A, compute_uv=False))
    for bad in (np.nan, np.inf):
        B = A.copy()
        B[1, 2] = bad
        with pytest.raises(np.linalg.LinAlgError, match="non-finite"):
            singular_values(B)
        with pytest.raises(np.linalg.LinAlgError):
            singular_values(np.stack([A, B]))


def test_the_conditioning_of_a_non_finite_matrix_is_infinite() -> None:
    good = np.diag([4.0, 2.0, 1.0])
    bad = good.copy()
    bad[0, 0] = np.nan
    c = _conds([good, bad, np.zeros((3, 3))])
    assert c[0] == pytest.approx(4.0) and np.isinf(c[1]) and np.isinf(c[2])
