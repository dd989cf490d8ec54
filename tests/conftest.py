"""Shared fixtures: the symbolic derivation and derived trees, each made once per session.

Single-threaded BLAS for the tests, as the `vsgen` command sets it (small matrices, 2 cores)."""
from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


@pytest.fixture(scope="session")
def models() -> dict[str, Any]:
    """The paper's matrices of both configurations at N = 4 (a ``Model`` derives each matrix
    the first time it is asked for and keeps it). Shared: read it, never modify it."""
    from vsgen.derive.geometry import CONFIGURATIONS
    from vsgen.derive.model import Model
    return {name: Model(cfg, 4) for name, cfg in CONFIGURATIONS.items()}


@pytest.fixture(scope="session")
def derived_tree(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., Path]:
    """``derived_tree(points=4, joints=6)``: a tree written by ``vsgen derive --out`` (a
    subprocess with a fixed hash seed), derived once per session and size. Shared: read it,
    copy it to change it."""
    trees: dict[tuple[int, int], Path] = {}

    def tree(points: int = 4, joints: int = 6) -> Path:
        if (points, joints) not in trees:
            out = tmp_path_factory.mktemp(f"derived_N{points}_n{joints}") / "generated"
            subprocess.run([sys.executable, "-m", "vsgen", "derive", "--out", str(out),
                            "--points", str(points), "--joints", str(joints)],
                           check=True, capture_output=True, timeout=1800,
                           env={**os.environ, "PYTHONHASHSEED": "0"})
            trees[points, joints] = out
        return trees[points, joints]

    return tree
