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

    def to_dataframe(self) -> Any:
        """The trajectory as a ``pandas.DataFrame`` (one row per sample; needs the ``frames``
        extra); see :func:`vsgen.runtime.io.frames.to_dataframe` for the columns and units."""
        from vsgen.runtime.io.frames import to_dataframe  # pandas on demand
        return to_dataframe(self)

    def to_xarray(self) -> Any:
        """The trajectory as an ``xarray.Dataset`` (dimensions time, joint, point, param; needs
        the ``frames`` extra); see :func:`vsgen.runtime.io.frames.to_xarray`."""
        from vsgen.runtime.io.frames import to_xarray  # xarray on demand
        return to_xarray(self)
