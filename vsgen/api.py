"""The public Python API of vsgen, for notebooks and scripts."""
from __future__ import annotations

import os
from typing import Any

from vsgen.runtime import scenario as _sc
from vsgen.runtime.sim.simulation import SimResult, Simulation

__all__ = ["simulate", "load_scenario", "scenarios", "SimResult"]


def scenarios() -> tuple[str, ...]:
    """The names of the built-in scenarios."""
    return tuple(_sc.BUILTIN)


def load_scenario(name_or_path: str | os.PathLike[str]) -> _sc.Scenario:
    """A validated scenario from a built-in name, a ``.toml`` file or a ``scenario.json``."""
    return _sc.load(name_or_path)


def simulate(scenario: Any, *, backend: str = "c", controller: str | None = None,
             overrides: dict[str, Any] | None = None, progress: bool = False) -> SimResult:
    """Run ``scenario`` (a Scenario, built-in name or file) in closed loop."""
    s = scenario if isinstance(scenario, _sc.Scenario) else _sc.load(scenario)
    if overrides:
        s = _sc.with_overrides(s, overrides)
    return Simulation(s, backend, controller).run(progress=progress, interruptible=False)
