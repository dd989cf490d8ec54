"""Single-threaded BLAS for the tests, as the `vsgen` command sets it (small matrices, 2 cores)."""
import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
