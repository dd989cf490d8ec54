"""The transpose law with Θ̂ and Γ frozen at their initial values: u = −kΠ̂(Θ̂(0))ᵀe.

The same closed loop as :mod:`.adaptive` with the update switched off, so the two differ only
in adaptation (the comparison the paper's claim needs)."""
from __future__ import annotations

from typing import Any

from vsgen.runtime.laws.adaptive import AdaptiveLaw
from vsgen.runtime.laws.registry import register

__all__ = ["TransposeFrozen"]


@register
class TransposeFrozen(AdaptiveLaw):
    """u = −kΠ̂ᵀe with Θ̂ = Θ̂(0) throughout; V is still watched (Θ̃ is constant)."""

    name = "transpose_frozen"
    title = "transpose law, Θ̂ frozen"
    adapt = False

    def pre_run_args(self) -> dict[str, Any]:
        # the projection never acts with Θ̂ frozen: no warning about ẑ(0) < ε
        return {"alpha": self.alpha, "z_hat0": None, "epsilon": None}
