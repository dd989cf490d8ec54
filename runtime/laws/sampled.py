"""The camera-rate loop of a law when the scenario has a sensing model (``scenario.sensing``
active): the adaptive law runs it in the generated C entry point ``<prefix>_sensing_run`` on
the C backend and on the backend's functions elsewhere; the laws of :mod:`.dls` (command
"dls") likewise, in ``<prefix>_law_sensing_run`` on the C backend
(:mod:`vsgen.runtime.backends.c_law_sampled`) and on the backend's functions elsewhere; IBVS
runs it on the backend's functions (its ideal loop is Python too). See
:mod:`vsgen.runtime.backends.sampled` and :mod:`vsgen.runtime.backends.law_sampled`."""
from __future__ import annotations

from typing import Any

from vsgen.runtime.backends.sampled import PythonSampledLoop
from vsgen.runtime.backends.sampling import make_plan

__all__ = ["sampled_loop"]


def sampled_loop(controller: Any, command: str, **options: Any) -> Any:
    """The sampled loop of ``controller`` (a :class:`~vsgen.runtime.laws.base.Controller`);
    ``command``: "transpose" (u = −kΠ̂ᵀe), "pseudo_inverse" (u = −λL⁺e) or "dls" (the laws of
    :mod:`.dls`, ``options``: ``opts``, their :class:`~vsgen.runtime.backends.law_loop.LawOptions`)."""
    s, be, dt = controller.scenario, controller.be, controller.dt
    n_steps = max(1, round(s.integrator.T / dt))
    plan = make_plan(s, n_steps, dt)
    if command == "dls":
        if getattr(be, "name", "") == "c":
            from vsgen.runtime.backends.c_law_sampled import CLawSampledLoop
            return CLawSampledLoop(be, s, plan, options["opts"])
        from vsgen.runtime.backends.law_sampled import PythonLawSampledLoop
        return PythonLawSampledLoop(be, s, plan, options["opts"])
    if command == "transpose" and getattr(be, "name", "") == "c":
        from vsgen.runtime.backends.c_sampled import CSampledLoop
        return CSampledLoop(be, s, plan, **options)
    return PythonSampledLoop(be, s, plan, command, **options)
