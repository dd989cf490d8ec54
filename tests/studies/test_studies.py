"""Slow studies (`pytest -m slow`): the SymPy reference proofs of every identity, and Monte Carlo
campaigns of S1 and S2 with the default random starts and calibration errors."""
import json
import subprocess
import sys

import pytest

from vsgen.derive import verify

pytestmark = pytest.mark.slow


def test_sympy_reference_proves_every_identity():
    results, _ = verify.run(n_states=50, engine="sympy")
    proofs = [r for r in results if r.method.startswith("symbolic proof (sympy)")]
    assert len(proofs) >= 20
    assert all(r.passed for r in results), [r.identity for r in results if not r.passed]


@pytest.mark.parametrize("name, min_rate", [("S1", 0.9), ("S2", 0.8)])
def test_monte_carlo_success_rate(tmp_path, name, min_rate):
    out = tmp_path / name
    proc = subprocess.run([sys.executable, "-m", "vsgen.cli", "sweep", name, "--runs", "40",
                           "--seed", "11", "--out", str(out)], capture_output=True, text=True,
                          timeout=1200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] and summary["runs"] == 40
    assert summary["success_rate"] >= min_rate, summary["status_counts"]
