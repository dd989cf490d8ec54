"""The CasADi route: ``Function.load`` of the generated .casadi files; no compiler needed."""
from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from .base import Array, Backend, BackendError, Fn
from .manifest import Manifest


class CasadiBackend(Backend):
    name = "casadi"

    def __init__(self, manifest: Manifest, configuration: str) -> None:
        super().__init__(manifest, configuration)
        folder = manifest.root / configuration
        self._fns: dict[str, Any] = {}
        for fn, spec in self.spec["functions"].items():
            try:
                self._fns[fn] = ca.Function.load(str(folder / spec["file"]))
            except RuntimeError as exc:
                raise BackendError(f"cannot load {folder / spec['file']}: {exc}") from None
            got = [self._fns[fn].name_in(i) for i in range(self._fns[fn].n_in())]
            want = [i["name"] for i in spec["inputs"]]
            if got != want:
                raise BackendError(f"{spec['file']} has inputs {got}, the manifest says {want}: "
                                   f"generated/ is inconsistent; run `vsgen derive`")
        self._robot_fns = {n: ca.Function.load(str(manifest.root / path))
                           for n, path in manifest.data["robot"]["functions"].items()}

    def _impl(self, fn: str) -> Fn:
        f = self._fns[fn]
        shapes = [tuple(o["shape"]) for o in self.spec["functions"][fn]["outputs"]]

        def run(*arrays: Array) -> tuple[Array, ...]:
            out = f.call([ca.DM(a) for a in arrays])
            return tuple(np.array(o.full()).reshape(s) if s[1] != 1 else np.array(o.full()).ravel()
                         for o, s in zip(out, shapes, strict=False))
        return run

    def _robot(self, fn: str) -> Fn:
        f = self._robot_fns[fn]

        def run(q: Array, pre: Array, post: Array, offset: Array) -> tuple[Array, ...]:
            out = f.call([ca.DM(q), ca.DM(pre), ca.DM(post), ca.DM(offset)])
            arrs = [np.array(o.full()) for o in out]
            return tuple(a.ravel() if a.shape[1] == 1 else a for a in arrs)
        return run
