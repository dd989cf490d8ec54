"""vsgen: the adaptive visual-servo regulation controller as verified symbolic derivations,
generated C and CasADi code, and a closed-loop simulator on that code.

The public Python API (imported lazily, so ``import vsgen`` stays cheap and pulls in no
symbolic engine)::

    import vsgen
    result = vsgen.simulate("S1")            # a SimResult
    result.summary["status"]

See :mod:`vsgen.api` for the functions and the README's "Python API" section.
"""
from __future__ import annotations

from importlib import metadata as _metadata
from typing import Any

try:
    __version__ = _metadata.version("vsgen")
except _metadata.PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__", "simulate", "load_scenario", "scenarios", "load_run", "SimResult",
           "VsgenError"]
_API = {"simulate", "load_scenario", "scenarios", "load_run", "SimResult"}


def __getattr__(name: str) -> Any:
    if name in _API:
        from vsgen import api
        return getattr(api, name)
    if name == "VsgenError":
        from vsgen.errors import VsgenError
        return VsgenError
    raise AttributeError(f"module 'vsgen' has no attribute {name!r}")
