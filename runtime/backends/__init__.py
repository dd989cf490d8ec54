"""Backends that load a configuration's generated functions behind one API.

``load_backend(configuration, backend)`` with backend ``"c"`` (the generated C compiled into
a per-user cache, called through ctypes), ``"casadi"`` (``Function.load`` of the .casadi
files, no compiler) or ``"numpy"`` (the generated plain-numpy module).
"""
from __future__ import annotations

import os
from typing import Any

from .base import Backend, BackendError, ClosedLoopState
from .manifest import Manifest, load_manifest

BACKENDS = ("c", "casadi", "numpy")


def load_backend(configuration: str, backend: str = "c", *, allow_modified: bool = False,
                 manifest: Manifest | None = None, n_points: int | None = None,
                 n_joints: int | None = None, generated: str | os.PathLike[str] | None = None,
                 **options: Any) -> Backend:
    """The functions of ``configuration`` on the chosen backend.

    The code is ``manifest``'s, else that of the tree for ``n_points`` points and ``n_joints``
    joints (None: the package's): the folder ``generated`` (which must match), the package's
    generated/, or the user cache, derived there once by a subprocess when missing.
    Every generated file of the configuration is first checked against the sha256 sums in
    manifest.json: a modified one raises ProvenanceError (exit code 2) naming it, unless
    ``allow_modified`` (then ``backend.provenance()["modified_files"]`` lists it)."""
    if backend not in BACKENDS:
        raise BackendError(f"backend '{backend}' is not known; allowed: {', '.join(BACKENDS)}")
    if manifest is None:
        from .locate import find_manifest
        manifest = find_manifest(n_points, n_joints, generated)
    if configuration not in manifest.configurations:
        raise BackendError(f"configuration '{configuration}' is not in the generated manifest; "
                           f"allowed: {', '.join(sorted(manifest.configurations))}")
    modified = manifest.check_provenance(configuration, allow_modified)
    be = _construct(manifest, configuration, backend, options)
    be.modified_files = modified
    return be


def _construct(manifest: Manifest, configuration: str, backend: str,
               options: dict[str, Any]) -> Backend:
    if backend == "c":
        from .c_backend import CBackend
        return CBackend(manifest, configuration, **options)
    if backend == "casadi":
        from .casadi_backend import CasadiBackend
        return CasadiBackend(manifest, configuration)
    if backend == "numpy":
        from .numpy_backend import NumpyBackend
        return NumpyBackend(manifest, configuration)
    raise AssertionError(backend)  # pragma: no cover (checked above)


__all__ = ["load_manifest", "load_backend", "Backend", "BackendError", "ClosedLoopState", "Manifest", "BACKENDS"]
