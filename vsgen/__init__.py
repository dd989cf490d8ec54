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

from typing import Any

__all__ = ["__version__", "simulate", "load_scenario", "scenarios", "new_scenario",
           "scenario_from", "load_run", "figures", "SimResult", "Scenario", "VsgenError",
           "FieldError"]
_API = {"simulate", "load_scenario", "scenarios", "new_scenario", "scenario_from", "load_run",
        "figures", "SimResult", "Scenario"}
_ERRORS = {"VsgenError", "FieldError"}


def _version() -> str:
    from importlib import metadata
    try:
        return metadata.version("vsgen")
    except metadata.PackageNotFoundError:  # a source tree that was never installed
        return "0+unknown"


def __getattr__(name: str) -> Any:
    """The API names and ``__version__``, made on first use (PEP 562)."""
    if name == "__version__":
        globals()["__version__"] = v = _version()
        return v
    if name in _API:
        from vsgen import api
        return getattr(api, name)
    if name in _ERRORS:
        from vsgen import errors
        return getattr(errors, name)
    raise AttributeError(f"module 'vsgen' has no attribute {name!r}")
