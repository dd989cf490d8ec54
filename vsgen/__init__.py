"""vsgen: the adaptive visual-servo regulation controller as verified symbolic derivations,
generated C and CasADi code, and a closed-loop simulator on that code.

The public Python API (imported lazily, so ``import vsgen`` stays cheap and pulls in no
symbolic engine)::

    import vsgen
    result = vsgen.simulate("S1")            # a SimResult
    result.summary["status"]

See :mod:`vsgen.api` for the functions and ``docs/python-api.md``.
"""
from __future__ import annotations

from importlib import metadata as _metadata
from typing import Any

try:
    __version__ = _metadata.version("vsgen")
except _metadata.PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__", "simulate", "load_scenario", "scenarios", "new_scenario",
           "scenario_from", "load_run", "figures", "SimResult", "Scenario", "VsgenError",
           "FieldError"]
_API = {"simulate", "load_scenario", "scenarios", "new_scenario", "scenario_from", "load_run",
        "figures", "SimResult", "Scenario"}
_ERRORS = {"VsgenError", "FieldError"}


def __getattr__(name: str) -> Any:
    """The API names, imported on first use (PEP 562)."""
    if name in _API:
        from vsgen import api
        return getattr(api, name)
    if name in _ERRORS:
        from vsgen import errors
        return getattr(errors, name)
    raise AttributeError(f"module 'vsgen' has no attribute {name!r}")
