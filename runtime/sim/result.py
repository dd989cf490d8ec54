"""The result of one closed-loop run: the logged trajectory, the summary and the events."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from numpy.typing import NDArray

from vsgen.runtime.scenario import Scenario
from vsgen.runtime.sim.monitors import SUCCESS

__all__ = ["SimResult"]


@dataclass
class SimResult:
    """One run: trajectory arrays, summary dict (see :func:`simulate`) and monitor events."""
    trajectory: dict[str, NDArray[Any]]
    summary: dict[str, Any]
    events: list[dict[str, Any]]
    scenario: Scenario
    law: str
    backend: str
    final_state: Any = field(default=None, repr=False)

    @property
    def status(self) -> str:
        """Final status (``converged``, ``ok``, ``stalled``, ``diverged``, ...)."""
        return str(self.summary["status"])

    @property
    def success(self) -> bool:
        """True only for ``converged`` and ``ok``."""
        return self.status in SUCCESS
