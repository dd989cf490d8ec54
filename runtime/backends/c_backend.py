"""The C route: the generated sources compiled once per content hash, called through ctypes
with preallocated column-major buffers (CasADi's C API: arg, res, iw, w, mem)."""
from __future__ import annotations

import ctypes as ct

import numpy as np

from vsgen.runtime.backends.base import Backend, BackendError, ClosedLoopState
from vsgen.runtime.backends.compile import library

DP = ct.POINTER(ct.c_double)
LP = ct.POINTER(ct.c_longlong)


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(DP)


class _CFunction:
    """One CasADi-generated C function with its buffers."""

    def __init__(self, lib, cname: str, in_sizes: list[int], out_sizes: list[int]):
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

    def __call__(self, *flat):
        for buf, a in zip(self.ins, flat):
            buf[:] = a
        if self.f(self.arg, self.res, self._iw, self._w, 0) != 0:
            raise BackendError(f"generated function {self.name} returned an error")
        return [o.copy() for o in self.outs]


class CBackend(Backend):
    name = "c"

    def __init__(self, manifest, configuration: str, flags: list[str] | None = None):
        super().__init__(manifest, configuration)
        folder = manifest.root / configuration
        sources = [folder / s for s in self.spec["c_sources"]]
        self.library_path = library(sources, folder, self.spec["c_prefix"], flags)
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
        self._robot_fns = {n: _CFunction(self.lib, f"{prefix}_{n}", [6] * 5, o)
                           for n, o in (("fkine", [9, 3]), ("jacob0", [36]))}
        self.prefix = prefix

    def _check_sizes(self, fn: str, prefix: str) -> None:
        n_in = getattr(self.lib, f"{prefix}_{fn}_n_in")
        n_in.restype = ct.c_longlong
        if n_in() != len(self.spec["functions"][fn]["inputs"]):
            raise BackendError(f"{self.library_path}: {fn} has {n_in()} inputs, the manifest says "
                               f"{len(self.spec['functions'][fn]['inputs'])}: stale cache or manifest")

    def _impl(self, fn: str):
        f = self._fns[fn]
        outs = self.spec["functions"][fn]["outputs"]

        def run(*arrays):
            res = f(*[a.ravel(order="F") for a in arrays])
            return tuple(r.reshape(o["shape"], order="F") if o["shape"][1] != 1 and o["dense"] else r
                         for r, o in zip(res, outs))
        return run

    def _robot(self, fn: str):
        f = self._robot_fns[fn]

        def run(q, dh):
            res = f(q, dh.a, dh.d, dh.alpha, dh.offset)
            if fn == "fkine":
                return res[0].reshape(3, 3, order="F"), res[1]
            return (res[0].reshape(6, 6, order="F"),)
        return run

    def closed_loop(self, A_bar, R_c, p_c, x_p, dh, p_d, k, alpha, epsilon, u_max, adapt=True,
                    theta=None):
        return CClosedLoop(self, A_bar, R_c, p_c, x_p, dh, p_d, k, alpha, epsilon, u_max, adapt,
                           theta)


class CClosedLoop:
    """The whole RK4/Euler step in the generated kernel: one C call per step."""

    def __init__(self, be: CBackend, A_bar, R_c, p_c, x_p, dh, p_d, k, alpha, epsilon, u_max, adapt,
                 theta=None):
        kern = be.spec["kernel"]
        self.p, self.n = be.p, be.n_points
        lib, pre = be.lib, be.prefix
        for fn in ("work_size", "iwork_size"):
            getattr(lib, f"{pre}_{fn}").restype = ct.c_int
        size = getattr(lib, f"{pre}_work_size")()
        if size != kern["work_size"]:
            raise BackendError(f"{be.library_path}: kernel work size {size} differs from the manifest's "
                               f"{kern['work_size']}: the library or the manifest is stale; run "
                               f"`vsgen derive` and delete {be.library_path}")
        self.work = np.zeros(size)
        self.iwork = np.zeros(getattr(lib, f"{pre}_iwork_size")(), dtype=np.int64)
        self.params = np.concatenate([
            np.asarray(A_bar, float).ravel(order="F"), np.asarray(R_c, float).ravel(order="F"),
            np.asarray(p_c, float).ravel(), np.asarray(x_p, float).ravel(order="F"),
            dh.a, dh.d, dh.alpha, dh.offset, np.asarray(p_d, float),
            [k, alpha, epsilon, u_max, 1.0 if adapt else 0.0],
            np.zeros(be.p) if theta is None else np.asarray(theta, float)])
        self.theta = None if theta is None else np.asarray(theta, float)
        if self.params.size != kern["n_params"]:
            raise BackendError(f"closed loop: {self.params.size} parameters, the kernel expects {kern['n_params']}")
        self.n_state, self.n_info = kern["n_state"], kern["n_info"]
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

    def initial_state(self, q0, theta_hat0, Gamma0) -> ClosedLoopState:
        return ClosedLoopState.initial(q0, theta_hat0, Gamma0, self.theta)

    def _info(self, info: np.ndarray) -> dict:
        """Views into this step's own info array (no copies)."""
        n = self.n
        p = info[6:6 + 2 * n]
        return {"u": info[:6], "p": p, "z": info[6 + 2 * n:6 + 3 * n],
                "p_hat": info[6 + 3 * n:6 + 5 * n], "z_hat": info[6 + 5 * n:6 + 6 * n],
                "e": p - self._p_d, "scale": float(info[6 + 6 * n]),
                "proj_active": int(info[7 + 6 * n])}

    def step(self, state: ClosedLoopState, dt: float, method: str = "rk4"):
        x_next = np.empty(self.n_state)
        info = np.empty(self.n_info)
        x = state.x if state.x.flags.c_contiguous else np.ascontiguousarray(state.x)
        self._step(x.ctypes.data, self._pp, float(dt), 1 if method == "euler" else 0,
                   x_next.ctypes.data, info.ctypes.data, self._pw, self._piw)
        self.info = info                          # the kernel's raw info of the last call
        return ClosedLoopState(x_next, self.p), self._info(info)

    def evaluate(self, state: ClosedLoopState) -> dict:
        dx = np.empty(self.n_state)
        info = np.empty(self.n_info)
        x = np.ascontiguousarray(state.x, dtype=float)
        self._rhs(x.ctypes.data, self._pp, dx.ctypes.data, info.ctypes.data, self._pw, self._piw)
        self.info = info
        return self._info(info)

    def run(self, state: ClosedLoopState, dt: float, n_steps: int, method: str = "rk4"):
        """``n_steps`` steps in one C call; per step the state at its start (q, theta_hat, s)
        and its info, as arrays with one row a step (as ``base.run_by_steps``)."""
        n, p, k = self.n, self.p, int(n_steps)
        small = np.empty((k, 6 + p + 1))
        info = np.empty((k, self.n_info))
        x_final = np.empty(self.n_state)
        x = np.ascontiguousarray(state.x, dtype=float)
        self._run(x.ctypes.data, self._pp, float(dt), 1 if method == "euler" else 0, k,
                  x_final.ctypes.data, small.ctypes.data, info.ctypes.data, self._x_buf.ctypes.data,
                  self._pw, self._piw)
        logs = {"q": small[:, :6], "theta_hat": small[:, 6:6 + p], "s": small[:, -1],
                "u": info[:, :6], "p": info[:, 6:6 + 2 * n], "z": info[:, 6 + 2 * n:6 + 3 * n],
                "p_hat": info[:, 6 + 3 * n:6 + 5 * n], "z_hat": info[:, 6 + 5 * n:6 + 6 * n],
                "scale": info[:, 6 + 6 * n], "proj_active": info[:, 7 + 6 * n].astype(np.int64)}
        return ClosedLoopState(x_final, p), logs
