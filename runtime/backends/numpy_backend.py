"""The plain-numpy route: the generated numpy module, numpy robot kinematics; no CasADi."""
from __future__ import annotations

import importlib.util
from typing import Any

import numpy as np

from ..model import kinematics
from .base import Array, Backend, BackendError, Fn
from .manifest import Manifest

MAX_CHAINS = 8   # arms whose chain form is kept (a run uses one)


class NumpyBackend(Backend):
    name = "numpy"

    def __init__(self, manifest: Manifest, configuration: str) -> None:
        super().__init__(manifest, configuration)
        path = manifest.root / configuration / "numpy_functions.py"
        spec = importlib.util.spec_from_file_location(f"vsgen_generated_{configuration}_np", path)
        if spec is None or spec.loader is None:
            raise BackendError(f"cannot load the generated numpy module {path}")
        self.mod: Any = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(self.mod)
        # the arms' chains by value: each is built and validated once, not at every call
        self._chains: dict[tuple[bytes, ...], kinematics.Chain] = {}

    def _impl(self, fn: str) -> Fn:
        m = self.mod
        if fn == "theta":
            return lambda *a: (m.theta(*a),)
        if fn == "Pi":
            return lambda R_r, x_r, J_r, p, p_d, Th: (m.Pi_nu(R_r, x_r, p, p_d, Th) @ J_r,)
        if fn == "control":
            def control(R_r: Array, x_r: Array, J_r: Array, p: Array, p_d: Array, Th: Array,
                        k: Array) -> tuple[Array]:
                return (-k[0] * (m.Pi_nu(R_r, x_r, p, p_d, Th) @ J_r).T @ (p - p_d),)
            return control
        if fn == "interaction":
            def interaction(R_r: Array, x_r: Array, J_r: Array, p: Array,
                            Th: Array) -> tuple[Array]:
                G, depths = m.interaction_nu(R_r, x_r, p, Th)
                return ((G / depths[:, None]) @ J_r,)
            return interaction
        if fn == "depth_regressor":
            return lambda *a: (m.depth_regressor(*a),)
        if fn == "core":
            raise NotImplementedError("core is the C kernel's entry; use the parts on this route")
        f: Fn = getattr(m, fn)
        return f

    def _robot(self, fn: str) -> Fn:
        built = self._chains

        def chain(pre: Array, post: Array, offset: Array) -> kinematics.Chain:
            def blocks(flat: Array) -> Array:
                return np.transpose(flat.reshape(-1, 4, 4), (0, 2, 1))   # column-major 4×4s
            key = tuple(np.asarray(a, float).tobytes() for a in (pre, post, offset))
            if key not in built:
                if len(built) >= MAX_CHAINS:
                    built.clear()
                built[key] = kinematics.Chain(pre=blocks(pre), post=blocks(post), offset=offset)
            return built[key]
        if fn == "fkine":
            return lambda q, *arm: kinematics.fkine(q, chain(*arm))
        return lambda q, *arm: (kinematics.jacob0(q, chain(*arm)),)
