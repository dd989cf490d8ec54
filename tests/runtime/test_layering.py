"""Data flows one way: derive -> generated -> runtime. The runtime never imports the symbolic
engines, even while running a closed loop on every backend."""
import subprocess
import sys

CODE = """
import sys
from vsgen.runtime import scenario
from vsgen.runtime.sim import simulation as simulate
from vsgen.runtime.backends import load_backend
s = scenario.with_overrides(scenario.load("S1"), {"integrator.T": 0.01})
for b in ("c", "casadi", "numpy"):
    simulate.simulate(s, backend=b)
bad = sorted(m for m in sys.modules if m.split(".")[0] in ("sympy", "symengine") or m.startswith("vsgen.derive"))
print("BAD", bad)
"""


def test_runtime_does_not_import_symbolic_engines():
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "BAD []" in out.stdout, out.stdout
