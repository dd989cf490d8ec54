"""The backend interface: the generated functions with checked inputs, natural numpy shapes.

Inputs are named as in the manifest (``R_r`` 3×3, ``x_r`` 3, ``J_r`` 6×n base-frame rows
[v; ω] for the tree's n joints, ``p`` 2N stacked [u1, v1, ...], ``x_p`` 3×N, ...). The arm of
``fkine``, ``jacob0`` and ``closed_loop`` is a runtime ``DH`` table or ``Chain``. A wrong name or shape raises
BackendError naming the function, the input and the expected shape.
"""
from __future__ import annotations

import functools
import platform
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vsgen.errors import BackendError as BackendError  # re-exported for the backends

from ..model.kinematics import DH, Chain, chain_of

if TYPE_CHECKING:
    from .manifest import Manifest

Arm = DH | Chain
Array = NDArray[np.float64]
Fn = Callable[..., tuple[Array, ...]]


_last_arm: tuple[Arm, tuple[Array, Array, Array]] | None = None


def chain_inputs(arm: Arm, n_joints: int) -> tuple[Array, Array, Array]:
    """The generated kinematics' inputs of an arm: pre and post (16n, column-major 4×4 blocks)
    and the joint offsets; BackendError if the arm has not ``n_joints`` joints."""
    if not isinstance(arm, (DH, Chain)):
        raise BackendError(f"the arm must be a DH table or a Chain "
                           f"(vsgen.runtime.model.kinematics), got {type(arm).__name__}")
    last = _last_arm
    if last is not None and last[0] is arm:     # the same (immutable) arm as the last call:
        pre, post, offset = last[1]              # no hashing of its tables by value
    else:
        pre, post, offset = _flat_chain(arm)
        globals()["_last_arm"] = (arm, (pre, post, offset))
    if offset.size != n_joints:
        raise BackendError(f"the arm has {offset.size} joints, the generated code is for {n_joints} "
                           f"(derive it with `vsgen derive --joints {offset.size}`)")
    return pre, post, offset


@functools.lru_cache(maxsize=64)
def _flat_chain(arm: Arm) -> tuple[Array, Array, Array]:
    # arms are immutable and hashable by value: the conversion (and the Chain's own checks) runs
    # once per arm, not at every kinematics call of a Python-driven loop
    chain = chain_of(arm) if isinstance(arm, DH) else arm

    def flat(T: ArrayLike) -> Array:
        out = np.ascontiguousarray(np.transpose(np.asarray(T, float), (0, 2, 1))).reshape(-1)
        out.setflags(write=False)
        return out
    offset = np.array(chain.offset, float).reshape(-1)
    offset.setflags(write=False)
    return flat(chain.pre), flat(chain.post), offset


@dataclass
class ClosedLoopState:
    """State of the adaptive loop as one flat vector x = [q, Θ̂, Γ (column-major), v_theta], with
    v_theta = Θ̃ᵀΓ⁻¹Θ̃ (``s`` in the kernel's layout) the parameter part of the Lyapunov function
    (NaN when the true Θ is unknown). The number of joints follows from the sizes:
    len(x) = n_joints + n_params + n_params² + 1."""

    x: Array
    n_params: int

    @property
    def n_joints(self) -> int:
        return int(self.x.size) - self.n_params - self.n_params * self.n_params - 1

    @property
    def q(self) -> Array:
        return self.x[:self.n_joints]

    @property
    def theta_hat(self) -> Array:
        n = self.n_joints
        return self.x[n:n + self.n_params]

    @property
    def Gamma(self) -> Array:
        m, n = self.n_params, self.n_joints
        return self.x[n + m:n + m + m * m].reshape(m, m, order="F")

    @property
    def v_theta(self) -> float:
        return float(self.x[-1])

    def copy(self) -> ClosedLoopState:
        return ClosedLoopState(self.x.copy(), self.n_params)

    @classmethod
    def initial(cls, q: ArrayLike, theta_hat: ArrayLike, Gamma: ArrayLike,
                theta: ArrayLike | None = None) -> ClosedLoopState:
        """The state at t = 0; v_theta = Θ̃ᵀΓ⁻¹Θ̃ with Γ⁻¹ exact when Γ is diagonal."""
        G = np.asarray(Gamma, float)
        v_theta = float("nan")
        if theta is not None:
            tt = np.asarray(theta, float) - np.asarray(theta_hat, float)
            d = np.diagonal(G)
            if np.array_equal(G, np.diag(d)):
                v_theta = float(tt @ (tt / d))
            else:
                v_theta = float(tt @ np.linalg.solve(G, tt))
        return cls.pack(q, theta_hat, G, v_theta)

    @classmethod
    def pack(cls, q: ArrayLike, theta_hat: ArrayLike, Gamma: ArrayLike,
             v_theta: float) -> ClosedLoopState:
        n_params = np.asarray(theta_hat).size
        x = np.concatenate([np.asarray(q, float), np.asarray(theta_hat, float),
                            np.asarray(Gamma, float).ravel(order="F"), [float(v_theta)]])
        return cls(x, n_params)


INFO_KEYS = ("u", "p", "z", "p_hat", "z_hat")


class _Stepper(Protocol):
    def step(self, state: ClosedLoopState, dt: float,
             method: str = ...) -> tuple[ClosedLoopState, dict[str, Any]]: ...


def run_by_steps(loop: _Stepper, state: ClosedLoopState, dt: float, n_steps: int,
                 method: str) -> tuple[ClosedLoopState, dict[str, NDArray[Any]]]:
    """``loop.run`` from ``loop.step``: the final state and, per step, the state at its start
    (q, theta_hat, s) and its info, as arrays with one row a step."""
    rows: dict[str, list[Any]] = {k: [] for k in ("q", "theta_hat", "v_theta", *INFO_KEYS, "scale", "proj_active")}
    for _ in range(n_steps):
        rows["q"].append(state.q.copy())
        rows["theta_hat"].append(state.theta_hat.copy())
        rows["v_theta"].append(state.v_theta)
        state, info = loop.step(state, dt, method=method)
        for k in INFO_KEYS:
            rows[k].append(np.asarray(info[k]))
        rows["scale"].append(info["scale"])
        rows["proj_active"].append(info["proj_active"])
    return state, {k: np.array(v) for k, v in rows.items()}


def as_input(fn: str, name: str, value: object, shape: tuple[int, ...]) -> Array:
    """Check and convert one input; vectors may be given as (n,) or (n, 1)."""
    try:
        a: Array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise BackendError(f"{fn}: input '{name}' must be numeric with shape {shape}") from None
    want = tuple(shape)
    if want == (1, 1) and a.ndim == 0:
        return a.reshape(1)
    if want[-1:] == (1,) and len(want) == 2:
        ok = a.shape in (want, want[:1])
    else:
        ok = a.shape == want
    if not ok:
        raise BackendError(f"{fn}: input '{name}' has shape {a.shape}, expected {want}")
    return a.reshape(want) if len(want) == 2 and want[1] != 1 else a.reshape(-1)


class Backend:
    """Common front: input checking by the manifest's signatures, and the closed loop."""

    name = "abstract"

    def __init__(self, manifest: Manifest, configuration: str) -> None:
        self.manifest = manifest
        self.configuration = configuration
        self.spec = manifest.config(configuration)
        self.layout = manifest.layout(configuration)
        self.n_params = self.spec["sizes"]["p"]
        self.n_points = self.spec["sizes"]["N"]
        self.n_joints = manifest.n_joints
        self.modified_files: list[str] = []     # set by load_backend(..., allow_modified=True)

    def _build_info(self) -> dict[str, Any]:
        """What built the code this backend runs (the C backend adds its library)."""
        return {"library_sha256": None, "compiler": None, "flags": None}

    def provenance(self) -> dict[str, Any]:
        """Which code ran, and on what: versions, hashes, the modified generated files."""
        def version(dist: str) -> str | None:
            try:
                return metadata.version(dist)
            except metadata.PackageNotFoundError:
                return None
        from vsgen import __version__  # here: the top package imports the runtime lazily
        return {"vsgen_version": __version__, "backend": self.name,
                "manifest_sha256": self.manifest.sha256, **self._build_info(),
                "python": platform.python_version(), "numpy": np.__version__,
                "casadi": version("casadi"), "platform": platform.platform(),
                "modified_files": list(self.modified_files)}

    # -- to be provided by each backend: callables on checked, natural-shape arrays --------
    def _impl(self, fn: str) -> Fn:
        raise NotImplementedError

    def _robot(self, fn: str) -> Fn:
        raise NotImplementedError

    def call(self, fn: str, *args: ArrayLike, **kwargs: ArrayLike) -> tuple[Array, ...]:
        """Call a public function by name with positional or named inputs."""
        sig = self.spec["functions"].get(fn)
        if sig is None:
            raise BackendError(f"no generated function '{fn}'; allowed: "
                               f"{', '.join(sorted(self.spec['functions']))}")
        names = [i["name"] for i in sig["inputs"]]
        if len(args) > len(names):
            raise BackendError(f"{fn}: takes {len(names)} inputs ({', '.join(names)}), got {len(args)}")
        values = dict(zip(names, args, strict=False))
        for k, v in kwargs.items():
            if k not in names:
                raise BackendError(f"{fn}: unknown input '{k}'; inputs are {', '.join(names)}")
            if k in values:
                raise BackendError(f"{fn}: input '{k}' given twice")
            values[k] = v
        missing = [n for n in names if n not in values]
        if missing:
            raise BackendError(f"{fn}: missing input(s) {', '.join(missing)}")
        arrays = [as_input(fn, i["name"], values[i["name"]], tuple(i["shape"])) for i in sig["inputs"]]
        return self._impl(fn)(*arrays)

    def theta(self, A_bar: ArrayLike, R_c: ArrayLike, p_c: ArrayLike, x_p: ArrayLike) -> Array:
        return self.call("theta", A_bar, R_c, p_c, x_p)[0]

    def pixels(self, A_bar: ArrayLike, R_c: ArrayLike, p_c: ArrayLike, x_p: ArrayLike,
               R_r: ArrayLike, x_r: ArrayLike) -> tuple[Array, ...]:
        return self.call("pixels", A_bar, R_c, p_c, x_p, R_r, x_r)

    def predict(self, R_r: ArrayLike, x_r: ArrayLike, Theta: ArrayLike) -> tuple[Array, ...]:
        return self.call("predict", R_r, x_r, Theta)

    def regressors(self, R_r: ArrayLike, x_r: ArrayLike, J_r: ArrayLike, u: ArrayLike,
                   p: ArrayLike, p_d: ArrayLike, p_hat: ArrayLike) -> tuple[Array, ...]:
        return self.call("regressors", R_r, x_r, J_r, u, p, p_d, p_hat)

    def Pi(self, R_r: ArrayLike, x_r: ArrayLike, J_r: ArrayLike, p: ArrayLike, p_d: ArrayLike,
           Theta: ArrayLike) -> Array:
        return self.call("Pi", R_r, x_r, J_r, p, p_d, Theta)[0]

    def control(self, R_r: ArrayLike, x_r: ArrayLike, J_r: ArrayLike, p: ArrayLike,
                p_d: ArrayLike, Theta_hat: ArrayLike, k: ArrayLike) -> Array:
        return self.call("control", R_r, x_r, J_r, p, p_d, Theta_hat, k)[0]

    def interaction(self, R_r: ArrayLike, x_r: ArrayLike, J_r: ArrayLike, p: ArrayLike,
                    Theta: ArrayLike) -> Array:
        return self.call("interaction", R_r, x_r, J_r, p, Theta)[0]

    def depth_regressor(self, R_r: ArrayLike, x_r: ArrayLike) -> Array:
        return self.call("depth_regressor", R_r, x_r)[0]

    def _joints(self, q: ArrayLike) -> Array:
        return as_input("fkine", "q", q, (self.n_joints,))

    def fkine(self, q: ArrayLike, arm: Arm) -> tuple[Array, ...]:
        """(R_r, x_r) of the arm (a DH table or a Chain) at q, by the generated kinematics."""
        chain = chain_inputs(arm, self.n_joints)
        return self._robot("fkine")(self._joints(q), *chain)

    def jacob0(self, q: ArrayLike, arm: Arm) -> Array:
        """The 6×n base-frame geometric Jacobian, rows [v; ω], by the generated kinematics."""
        chain = chain_inputs(arm, self.n_joints)
        return self._robot("jacob0")(self._joints(q), *chain)[0]

    def closed_loop(self, A_bar: ArrayLike, R_c: ArrayLike, p_c: ArrayLike, x_p: ArrayLike,
                    arm: Arm, p_d: ArrayLike, k: float, alpha: float, epsilon: float,
                    u_max: float, adapt: bool = True,
                    theta: ArrayLike | None = None) -> Any:
        """The closed loop; ``theta`` (the true Θ) enables s = Θ̃ᵀΓ⁻¹Θ̃ for V."""
        from .closed_loop import PythonClosedLoop
        chain_inputs(arm, self.n_joints)
        return PythonClosedLoop(self, A_bar, R_c, p_c, x_p, arm, p_d, k, alpha, epsilon, u_max,
                                adapt, theta)
