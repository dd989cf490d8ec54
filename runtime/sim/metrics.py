"""The one definition of the pixel-error figure every output reports (docs/conventions.md#data-conventions)."""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def rms_per_point(e: NDArray[np.float64]) -> NDArray[np.float64] | float:
    """RMS pixel error per point sqrt(Σ_i |e_i|² / N) of e (2N,) or of each row of e (T, 2N)."""
    e = np.asarray(e, dtype=float)
    n = e.shape[-1] // 2
    r = np.sqrt(np.sum(e * e, axis=-1) / n)
    return float(r) if r.ndim == 0 else r
