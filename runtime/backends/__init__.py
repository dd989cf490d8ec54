"""Backends that load a configuration's generated functions behind one API.

``load_backend(configuration, backend)`` with backend ``"c"`` (the generated C compiled into
a per-user cache, called through ctypes), ``"casadi"`` (``Function.load`` of the .casadi
files, no compiler) or ``"numpy"`` (the generated plain-numpy module).
"""
from __future__ import annotations

from vsgen.runtime.backends.base import Backend, BackendError, ClosedLoopState
from vsgen.runtime.backends.manifest import Manifest, load_manifest

BACKENDS = ("c", "casadi", "numpy")


def load_backend(configuration: str, backend: str = "c", **options) -> Backend:
    """The functions of ``configuration`` on the chosen backend."""
    manifest = load_manifest()
    if configuration not in manifest.configurations:
        raise BackendError(f"configuration '{configuration}' is not in the generated manifest; "
                           f"allowed: {', '.join(sorted(manifest.configurations))}")
    if backend == "c":
        from vsgen.runtime.backends.c_backend import CBackend
        return CBackend(manifest, configuration, **options)
    if backend == "casadi":
        from vsgen.runtime.backends.casadi_backend import CasadiBackend
        return CasadiBackend(manifest, configuration)
    if backend == "numpy":
        from vsgen.runtime.backends.numpy_backend import NumpyBackend
        return NumpyBackend(manifest, configuration)
    raise BackendError(f"backend '{backend}' is not known; allowed: {', '.join(BACKENDS)}")


__all__ = ["load_backend", "Backend", "BackendError", "ClosedLoopState", "Manifest", "BACKENDS"]
