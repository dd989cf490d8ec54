"""The control-law classes: one registry is the only list of laws, nothing else names them, and
a new law is one class plus its registration."""
from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

import vsgen.runtime
from vsgen.runtime import laws
from vsgen.runtime import scenario as sc
from vsgen.runtime.io import simulate_cli
from vsgen.runtime.laws import registry
from vsgen.runtime.laws.ibvs import IbvsTrue
from vsgen.runtime.scenario import ScenarioError
from vsgen.runtime.sim.simulation import Simulation, simulate

RUNTIME = Path(vsgen.runtime.__file__).parent
PAPER_LAWS = ("adaptive", "ibvs_true", "ibvs_wrong", "transpose_frozen")
# the laws beyond the paper's (runtime/laws/dls.py, tests/runtime/test_laws_dls.py)
DLS_LAWS = ("dls", "dls_excite", "dls_frozen", "dls_gauge", "dls_history", "hybrid")
BUILTIN_LAWS = tuple(sorted(PAPER_LAWS + DLS_LAWS))


def test_registry_holds_the_laws_and_feeds_scenario_and_cli():
    assert laws.names() == BUILTIN_LAWS
    assert sc.LAWS == laws.names()
    choices = next(a.choices for a in simulate_cli._parser()._actions if a.dest == "controller")
    assert tuple(choices) == laws.names()
    for name in laws.names():
        assert laws.get(name).name == name


def _string_constants(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant)
            and isinstance(n.value, str)}


def test_no_law_name_is_spelled_outside_the_laws_package():
    offenders = []
    for path in RUNTIME.rglob("*.py"):
        rel = path.relative_to(RUNTIME)
        if rel.parts[0] == "laws":
            continue
        found = _string_constants(path) & set(BUILTIN_LAWS)
        if found:
            offenders.append(f"{rel}: {sorted(found)}")
    assert offenders == []


def test_the_checker_sees_a_law_name(tmp_path):
    # the static test above can fail: a module that compares a law name is caught
    bad = tmp_path / "m.py"
    bad.write_text('def f(law):\n    return law in ("adaptive", "x")\n')
    assert "adaptive" in _string_constants(bad)


def test_unknown_law_is_refused_with_the_registered_names():
    with pytest.raises(ScenarioError, match="controller.law") as e:
        sc.with_overrides(sc.load("S1"), {"controller.law": "pid"})
    assert all(name in str(e.value) for name in BUILTIN_LAWS)


def test_a_new_law_is_one_class_and_its_registration(monkeypatch):
    monkeypatch.setattr(registry, "_LAWS", dict(registry._LAWS))

    @registry.register
    class HalfGainIbvs(IbvsTrue):
        """IBVS with the true Jacobian at half the gain: a law defined in three lines."""
        name = "half_ibvs"
        title = "IBVS at half gain"

        def loop(self):
            lp = super().loop()
            lp.gain *= 0.5
            return lp

    assert "half_ibvs" in laws.names()
    s = sc.with_overrides(sc.load("S1"), {"integrator.T": 0.05, "controller.law": "half_ibvs"})
    full = simulate(s, "numpy", controller="ibvs_true")
    half = simulate(s, "numpy")
    assert half.law == "half_ibvs" and half.summary["controller"] == "half_ibvs"
    u_full, u_half = full.trajectory["u"][0], half.trajectory["u"][0]
    np.testing.assert_allclose(u_half, 0.5 * u_full, rtol=1e-12)


def test_registering_a_taken_name_is_an_error(monkeypatch):
    monkeypatch.setattr(registry, "_LAWS", dict(registry._LAWS))

    class Clash(IbvsTrue):
        name = "ibvs_true"
    with pytest.raises(ValueError, match="twice"):
        registry.register(Clash)


@pytest.mark.parametrize("law", PAPER_LAWS)
def test_each_law_reports_its_own_setup(law):
    sim = Simulation("S1", "numpy", controller=law)
    ctl = sim.controller
    assert type(ctl) is laws.get(law)
    fields = ctl.summary_fields()
    adapts = law in ("adaptive", "transpose_frozen")
    assert (fields["alpha"] is not None) == adapts == ctl.watch_v
    assert (fields["ibvs_gain"] is not None) == (not adapts)
    number, what = ctl.stability()
    assert number > 0 and what


def test_simulation_functions_stay_short():
    # the driver is small functions: none over ~60 lines in runtime/sim and runtime/laws
    # (monitors.py, the health checks, is outside this refactoring)
    long = []
    for sub in ("sim", "laws"):
        for path in (RUNTIME / sub).glob("*.py"):
            if path.name == "monitors.py":
                continue
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    n = node.end_lineno - node.lineno + 1
                    if n > 60:
                        long.append(f"{path.name}:{node.name} ({n} lines)")
    assert long == []
