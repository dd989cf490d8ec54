"""The C route: the generated sources compiled once per content hash, called through ctypes
with preallocated column-major buffers (CasADi's C API: arg, res, iw, w, mem)."""
from __future__ import annotations

import ctypes as ct
import hashlib
import json
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .base import Arm, Array, Backend, BackendError, ClosedLoopState, Fn, chain_inputs
from .compile import build
from .manifest import Manifest

DP = ct.POINTER(ct.c_double)
LP = ct.POINTER(ct.c_longlong)


def _ptr(a: Array) -> Any:
    return a.ctypes.data_as(DP)



def method_code(methods: dict[str, Any], method: str) -> int:
    """The C code of an integration method of the manifest's table (BackendError if unknown)."""
    if method not in methods:
        raise BackendError(f"integration method '{method}' is not known; allowed: "
                           f"{', '.join(sorted(methods))}")
    return int(methods[method])

class _CFunction:
    """One CasADi-generated C function with its buffers."""

    def __init__(self, lib: ct.CDLL, cname: str, in_sizes: list[int],
                 out_sizes: list[int]) -> None:
        self.name = cname
        self.f = getattr(lib, cname)
        self.f.restype = ct.c_int
        sz = [ct.c_longlong() for _ in range(4)]
        getattr(lib, cname + "_work")(*[ct.byref(s) for s in sz])
        n_arg, n_res, n_iw, n_w = (s.value for s in sz)
        self.ins = [np.zeros(n) for n in in_sizes]
        self.outs = [np.zeros(n) for n in out_sizes]
        self.arg = (DP * max(n_arg, 1))(*[_ptr(a) for a in self.ins])
        self.res = (DP * max(n_res, 1))(*[_ptr(a) for a in self.outs])
        self.iw = np.zeros(max(n_iw, 1), dtype=np.int64)
        self.w = np.zeros(max(n_w, 1))
        self._iw, self._w = self.iw.ctypes.data_as(LP), _ptr(self.w)

    def __call__(self, *flat: Array) -> list[Array]:
        for buf, a in zip(self.ins, flat, strict=False):
            buf[:] = a
        if self.f(self.arg, self.res, self._iw, self._w, 0) != 0:
            raise BackendError(f"generated function {self.name} returned an error")
        return [o.copy() for o in self.outs]


class CBackend(Backend):
    name = "c"

    def __init__(self, manifest: Manifest, configuration: str,
                 flags: list[str] | None = None) -> None:
        super().__init__(manifest, configuration)
        folder = manifest.root / configuration
        sources = [folder / s for s in self.spec["c_sources"]]
        self.library = build(sources, folder, self.spec["c_prefix"], flags)
        self.library_path = self.library.path
        try:
            self.lib = ct.CDLL(str(self.library_path))
        except OSError as exc:
            raise BackendError(f"cannot load {self.library_path}: {exc}; delete the cache "
                               f"folder {self.library_path.parent} to rebuild") from None
        prefix = self.spec["c_prefix"]
        self._fns: dict[str, _CFunction] = {}
        for fn, sig in self.spec["functions"].items():
            ins = [int(np.prod(i["shape"])) for i in sig["inputs"]]
            outs = [o["nnz"] for o in sig["outputs"]]
            self._fns[fn] = _CFunction(self.lib, f"{prefix}_{fn}", ins, outs)
            self._check_sizes(fn, prefix)
        nj = self.n_joints
        self._robot_fns = {n: _CFunction(self.lib, f"{prefix}_{n}", [nj, 16 * nj, 16 * nj, nj], o)
                           for n, o in (("fkine", [9, 3]), ("jacob0", [6 * nj]))}
        self.prefix = prefix

    def _build_info(self) -> dict[str, Any]:
        lib = self.library
        return {"library_sha256": lib.sha256, "compiler": f"{lib.compiler}: {lib.compiler_version}",
                "flags": " ".join(lib.flags)}

    def _check_sizes(self, fn: str, prefix: str) -> None:
        n_in = getattr(self.lib, f"{prefix}_{fn}_n_in")
        n_in.restype = ct.c_longlong
        if n_in() != len(self.spec["functions"][fn]["inputs"]):
            raise BackendError(f"{self.library_path}: {fn} has {n_in()} inputs, the manifest says "
                               f"{len(self.spec['functions'][fn]['inputs'])}: stale cache or manifest")

    def _impl(self, fn: str) -> Fn:
        f = self._fns[fn]
        outs = self.spec["functions"][fn]["outputs"]

        def run(*arrays: Array) -> tuple[Array, ...]:
            res = f(*[a.ravel(order="F") for a in arrays])
            return tuple(r.reshape(o["shape"], order="F") if o["shape"][1] != 1 and o["dense"] else r
                         for r, o in zip(res, outs, strict=False))
        return run

    def _robot(self, fn: str) -> Fn:
        f = self._robot_fns[fn]

        def run(q: Array, pre: Array, post: Array, offset: Array) -> tuple[Array, ...]:
            res = f(q, pre, post, offset)
            if fn == "fkine":
                return res[0].reshape(3, 3, order="F"), res[1]
            return (res[0].reshape(6, -1, order="F"),)
        return run

    def closed_loop(self, A_bar: ArrayLike, R_c: ArrayLike, p_c: ArrayLike,
                 x_p: ArrayLike, arm: Arm, p_d: ArrayLike, k: float, alpha: float,
                 epsilon: float, u_max: float, adapt: bool = True,
                    theta: ArrayLike | None = None) -> CClosedLoop:
        return CClosedLoop(self, A_bar, R_c, p_c, x_p, arm, p_d, k, alpha, epsilon, u_max, adapt,
                           theta)


# the canonical state order of ClosedLoopState
STATE_ORDER = ("q", "theta_hat", "Gamma", "s")


class KernelLayout:
    """The kernel's blocks by name, from the manifest's ``kernel.layout``: packs parameters,
    views info and log rows, and maps the state to ClosedLoopState's order."""

    def __init__(self, kern: dict[str, Any]) -> None:
        self.blocks = {b: {e["name"]: (int(e["offset"]), int(e["size"])) for e in entries}
                       for b, entries in kern["layout"].items()}

    def size(self, block: str) -> int:
        return sum(n for _, n in self.blocks[block].values())

    def pack(self, block: str, values: dict[str, ArrayLike]) -> Array:
        """One flat block from arrays by name (column-major); every entry must be given."""
        entries = self.blocks[block]
        if set(values) != set(entries):
            raise BackendError(f"kernel {block}: got {sorted(values)}, the layout has {sorted(entries)}")
        out = np.empty(self.size(block))
        for name, (offset, n) in entries.items():
            v = np.asarray(values[name], float).ravel(order="F")
            if v.size != n:
                raise BackendError(f"kernel {block} entry '{name}': {v.size} values, the layout says {n}")
            out[offset:offset + n] = v
        return out

    def view(self, block: str, flat: NDArray[Any], name: str) -> NDArray[Any]:
        """Entry ``name`` of a block (the last axis of ``flat``), as a view."""
        offset, n = self.blocks[block][name]
        return flat[..., offset:offset + n]

    def order(self, block: str, canonical: tuple[str, ...]) -> NDArray[np.intp] | None:
        """Indices taking the kernel's block to the canonical order (None: already in it)."""
        idx = np.concatenate([np.arange(o, o + n) for o, n in
                              (self.blocks[block][name] for name in canonical)])
        return None if np.array_equal(idx, np.arange(idx.size)) else idx


def layout_hash(layout: dict[str, Any]) -> str:
    """sha256 (16 hex digits) of the resolved layout's canonical JSON, as the kernel carries."""
    text = json.dumps(layout, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _check_layout_hash(be: CBackend, kern: dict[str, Any]) -> None:
    """A manifest layout that is not the one the kernel was built with (even a reordering that
    keeps every size) stops here."""
    fn = getattr(be.lib, f"{be.prefix}_layout_hash")
    fn.restype = ct.c_char_p
    built, described = fn().decode(), layout_hash(kern["layout"])
    if built != described:
        raise BackendError(f"{be.library_path}: the kernel was built for layout {built}, the "
                           f"manifest describes layout {described}: generated/ is inconsistent; "
                           f"run `vsgen derive`")


class CClosedLoop:
    """The whole RK4/Euler step in the generated kernel: one C call per step."""

    def __init__(self, be: CBackend, A_bar: ArrayLike, R_c: ArrayLike, p_c: ArrayLike,
                 x_p: ArrayLike, arm: Arm, p_d: ArrayLike, k: float, alpha: float,
                 epsilon: float, u_max: float, adapt: bool,
                 theta: ArrayLike | None = None) -> None:
        kern = be.spec["kernel"]
        self.n_params, self.n = be.n_params, be.n_points
        self.errors = kern["errors"]
        self.methods = kern["methods"]
        lib, pre = be.lib, be.prefix
        for fn in ("work_size", "iwork_size"):
            getattr(lib, f"{pre}_{fn}").restype = ct.c_int
        size = getattr(lib, f"{pre}_work_size")()
        if size != kern["work_size"]:
            raise BackendError(f"{be.library_path}: kernel work size {size} differs from the manifest's "
                               f"{kern['work_size']}: the library or the manifest is stale; run "
                               f"`vsgen derive` and delete {be.library_path}")
        _check_layout_hash(be, kern)
        self.work = np.zeros(size)
        self.iwork = np.zeros(getattr(lib, f"{pre}_iwork_size")(), dtype=np.int64)
        self.layout = lay = KernelLayout(kern)
        chain = dict(zip(("pre", "post", "offset"), chain_inputs(arm, be.n_joints), strict=False))
        self.params = lay.pack("params", {
            "A_bar": A_bar, "R_c": R_c, "p_c": p_c, "x_p": x_p, **chain, "p_d": p_d, "k": k, "alpha": alpha,
            "epsilon": epsilon, "u_max": u_max, "adapt": 1.0 if adapt else 0.0,
            "Theta": np.zeros(be.n_params) if theta is None else theta})
        self.theta = None if theta is None else np.asarray(theta, float)
        self.n_state, self.n_info = kern["n_state"], kern["n_info"]
        self._to_state = lay.order("state", STATE_ORDER)       # kernel -> ClosedLoopState
        self._from_state = None if self._to_state is None else np.argsort(self._to_state)
        self.info = np.zeros(self.n_info)
        self._step = getattr(lib, f"{pre}_sim_step")
        # raw addresses (c_void_p) keep the per-step call cheap; the arrays are kept alive here
        VP = ct.c_void_p
        self._step.argtypes = [VP, VP, ct.c_double, ct.c_int, VP, VP, VP, VP]
        self._run = getattr(lib, f"{pre}_sim_run")
        self._run.argtypes = [VP, VP, ct.c_double, ct.c_int, ct.c_int, VP, VP, VP, VP, VP, VP]
        self._x_buf = np.empty(kern["n_state"])
        self._rhs = getattr(lib, f"{pre}_rhs")
        self._rhs.argtypes = [VP, VP, VP, VP, VP, VP]
        self._pp = self.params.ctypes.data
        self._pw, self._piw = self.work.ctypes.data, self.iwork.ctypes.data
        self._p_d = np.asarray(p_d, float).copy()

    def initial_state(self, q0: ArrayLike, theta_hat0: ArrayLike,
                      Gamma0: ArrayLike) -> ClosedLoopState:
        return ClosedLoopState.initial(q0, theta_hat0, Gamma0, self.theta)

    def _method(self, method: str) -> int:
        return method_code(self.methods, method)

    def _check(self, entry: str, status: int) -> None:
        """BackendError naming the kernel entry point and the stage that failed."""
        if status == 0:
            return
        err = self.errors.get(str(status))
        what = (f"the generated function {err['function']} returned an error" if err and err["function"]
                else err["what"] if err else f"unknown return code {status}")
        raise BackendError(f"kernel {entry} failed (code {status}): {what}")

    def _kernel_x(self, state: ClosedLoopState) -> np.ndarray:
        x = np.ascontiguousarray(state.x, dtype=float)
        return x if self._from_state is None else x[self._from_state]

    def _state(self, x: np.ndarray) -> ClosedLoopState:
        return ClosedLoopState(x if self._to_state is None else x[self._to_state], self.n_params)

    def _info(self, info: Array) -> dict[str, Any]:
        """Views into this step's own info array (no copies), by the layout's names."""
        lay = self.layout
        v = {name: lay.view("info", info, name) for name in ("u", "p", "z", "p_hat", "z_hat")}
        return {**v, "e": v["p"] - self._p_d, "scale": float(lay.view("info", info, "scale")[0]),
                "proj_active": int(lay.view("info", info, "projections")[0])}

    def step(self, state: ClosedLoopState, dt: float,
             method: str = "rk4") -> tuple[ClosedLoopState, dict[str, Any]]:
        code = self._method(method)
        x_next = np.empty(self.n_state)
        info = np.empty(self.n_info)
        x = self._kernel_x(state)
        self._check("sim_step", self._step(x.ctypes.data, self._pp, float(dt), code,
                                           x_next.ctypes.data, info.ctypes.data, self._pw, self._piw))
        self.info = info                          # the kernel's raw info of the last call
        return self._state(x_next), self._info(info)

    def evaluate(self, state: ClosedLoopState) -> dict[str, Any]:
        dx = np.empty(self.n_state)
        info = np.empty(self.n_info)
        x = self._kernel_x(state)
        self._check("rhs", self._rhs(x.ctypes.data, self._pp, dx.ctypes.data, info.ctypes.data,
                                     self._pw, self._piw))
        self.info = info
        return self._info(info)

    def run(self, state: ClosedLoopState, dt: float, n_steps: int,
            method: str = "rk4") -> tuple[ClosedLoopState, dict[str, Any]]:
        """``n_steps`` steps in one C call; per step the state at its start (q, theta_hat, s)
        and its info, as arrays with one row a step (as ``base.run_by_steps``)."""
        code = self._method(method)
        lay, k = self.layout, int(n_steps)
        small = np.empty((k, lay.size("small")))
        info = np.empty((k, self.n_info))
        x_final = np.empty(self.n_state)
        x = self._kernel_x(state)
        self._check("sim_run", self._run(x.ctypes.data, self._pp, float(dt), code, k,
                                         x_final.ctypes.data, small.ctypes.data, info.ctypes.data,
                                         self._x_buf.ctypes.data, self._pw, self._piw))
        logs = {name: lay.view("small", small, name) for name in ("q", "theta_hat")}
        logs["v_theta"] = lay.view("small", small, "s")[:, 0]
        for name in ("u", "p", "z", "p_hat", "z_hat"):
            logs[name] = lay.view("info", info, name)
        logs["scale"] = lay.view("info", info, "scale")[:, 0]
        logs["proj_active"] = lay.view("info", info, "projections")[:, 0].astype(np.int64)
        return self._state(x_final), logs
