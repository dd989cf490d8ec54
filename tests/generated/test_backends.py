"""The runtime backends: every public function agrees across the C, CasADi and numpy
routes and with direct SymEngine evaluation of the derivation's expressions; the C kernel's
controller step and closed loop agree with the numpy algorithm and the CasADi loop; bad input,
a manifest that does not match its files, a missing or failing compiler give a BackendError,
and compiled libraries are cached."""
from __future__ import annotations

import ctypes as ct
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import symengine as se

from vsgen.derive.geometry import CONFIGURATIONS
from vsgen.derive.layout import symbol_inputs, symbol_values
from vsgen.derive.model import Model
from vsgen.runtime.backends import BackendError, load_backend
from vsgen.runtime.backends import compile as compile_mod
from vsgen.runtime.backends.c_backend import CBackend
from vsgen.runtime.backends.casadi_backend import CasadiBackend
from vsgen.runtime.backends.closed_loop import update_terms
from vsgen.runtime.backends.manifest import generated_dir, load_manifest
from vsgen.runtime.backends.numpy_backend import NumpyBackend
from vsgen.runtime.sim.simulation import Simulation

CONFIGS = ("camera_in_hand", "fixed_camera")
BACKENDS = ("c", "casadi", "numpy")
FUNCTIONS = ("theta", "pixels", "predict", "regressors", "Pi", "control", "interaction",
             "depth_regressor")
N_SAMPLES = 100
TOL = 1e-12
FAST_FLAGS = ["-std=c99", "-O0", "-fPIC", "-shared"]   # for the tests that compile on purpose
DP = ct.POINTER(ct.c_double)
LP = ct.POINTER(ct.c_longlong)


# --- random inputs and the symbolic reference -----------------------------------------------

def rotation(rng) -> np.ndarray:
    """A uniformly random rotation (unit quaternion)."""
    w, x, y, z = (q := rng.normal(size=4)) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def intrinsics(rng) -> np.ndarray:
    fku, fkv = rng.uniform(500, 1200, 2)
    phi = rng.uniform(np.radians(80), np.radians(100))
    u0, v0 = rng.uniform(200, 400, 2)
    return np.array([[fku, fku / np.tan(phi), u0], [0.0, fkv / np.sin(phi), v0]])


def rel_err(got, want) -> float:
    got, want = np.asarray(got, float), np.asarray(want, float)
    assert got.shape == want.shape, (got.shape, want.shape)
    return float(np.max(np.abs(got - want)) / max(float(np.max(np.abs(want))), 1e-300))


class Reference:
    """The derivation's expressions, lambdified over every symbol of the model."""

    def __init__(self, m: Model):
        self.m = m
        n, p = m.n_points, m.p
        syms = (list(m.x.all()) + list(m.s.R_r) + list(m.s.x_r) + list(m.s.nu) + list(m.s.p)
                + list(m.s.p_d) + list(m.s.p_hat) + list(m.theta_hat))
        self.names = [s.name for s in syms]
        assert len(set(self.names)) == len(self.names)
        th = se.DenseMatrix(p, 1, list(m.theta_hat))
        num = [v for blk in m.numerators for v in blk]
        n_hat, z_hat = m.param.N * th, m.param.Zd * th
        G, depths = m.interaction_nu(th)
        exprs = {
            "Theta": list(m.param.theta()),
            "p": [num[r] / m.z[r // 2] for r in range(2 * n)], "z": list(m.z),
            "p_hat": [n_hat[r] / z_hat[r // 2] for r in range(2 * n)], "z_hat": list(z_hat),
            "Zd": list(m.param.Zd), "W3": list(m.W3), "Wbar": list(m.Wbar),
            "Pi_nu": list(m.Pi_nu_of(th)), "G": list(G), "depths": list(depths),
            "Pi_nu_physical": list(m.Pi_nu),          # B1 + ½E1C1 in the physical unknowns
        }
        self.shapes = {"Theta": (p,), "p": (2 * n,), "z": (n,), "p_hat": (2 * n,), "z_hat": (n,),
                       "Zd": (n, p), "W3": (2 * n, p), "Wbar": (2 * n, p), "Pi_nu": (2 * n, 6),
                       "G": (2 * n, 6), "depths": (2 * n,), "Pi_nu_physical": (2 * n, 6)}
        self.fns = {k: se.Lambdify(syms, v, real=True) for k, v in exprs.items()}

    def vector(self, d: dict) -> np.ndarray:
        """The symbol values of one input set, by the symbol names of derive/symbols.py."""
        arrays = {**d, "nu": d["J_r"] @ d["u"]}
        return symbol_values(self.names, arrays, symbol_inputs(self.m.n_points, self.m.p))


    def __call__(self, key: str, vectors: np.ndarray) -> np.ndarray:
        out = np.asarray(self.fns[key](vectors), dtype=float)
        return out.reshape((len(vectors),) + self.shapes[key])


def sample_inputs(ref: Reference, rng, count: int) -> list[dict]:
    """Random physical unknowns, poses, Jacobians, motions, estimates; depths away from 0."""
    n, p = ref.m.n_points, ref.m.p
    out: list[dict] = []
    while len(out) < count:
        batch = []
        for _ in range(2 * count):
            batch.append({"A_bar": intrinsics(rng), "R_c": rotation(rng), "p_c": rng.uniform(-0.3, 0.3, 3),
                          "x_p": rng.uniform(-1, 1, (3, n)), "R_r": rotation(rng),
                          "x_r": rng.uniform(-1, 1, 3), "J_r": rng.normal(size=(6, 6)),
                          "u": rng.normal(size=6), "k": float(rng.uniform(0.1, 3.0)),
                          "p": np.zeros(2 * n), "p_d": rng.uniform(0, 640, 2 * n),
                          "p_hat": np.zeros(2 * n), "Theta": np.zeros(p)})
        V = np.array([ref.vector(d) for d in batch])
        z, pix, theta = ref("z", V), ref("p", V), ref("Theta", V)
        for d, zz, pp, th in zip(batch, z, pix, theta, strict=False):
            d["p"], d["z"], d["theta_true"] = pp, zz, th
            d["Theta"] = th * (1 + 0.2 * rng.normal(size=p))
        V = np.array([ref.vector(d) for d in batch])
        ph, zh = ref("p_hat", V), ref("z_hat", V)
        for d, a, b in zip(batch, ph, zh, strict=False):
            if min(np.min(np.abs(d["z"])), np.min(np.abs(b))) >= 0.1 and len(out) < count:
                d["p_hat"], d["z_hat"] = a, b
                out.append(d)
    return out


def expected(ref: Reference, fn: str, samples: list[dict]) -> list[tuple[np.ndarray, ...]]:
    """Each function's outputs from the lambdified derivation (compositions in numpy)."""
    V = np.array([ref.vector(d) for d in samples])
    if fn == "theta":
        return [(t,) for t in ref("Theta", V)]
    if fn == "pixels":
        return list(zip(ref("p", V), ref("z", V), strict=False))
    if fn == "predict":
        return list(zip(ref("p_hat", V), ref("z_hat", V), strict=False))
    if fn == "depth_regressor":
        return [(z,) for z in ref("Zd", V)]
    if fn == "regressors":
        return list(zip(ref("W3", V), ref("Wbar", V), strict=False))
    if fn == "Pi":
        return [(P @ d["J_r"],) for P, d in zip(ref("Pi_nu", V), samples, strict=False)]
    if fn == "control":
        return [(-d["k"] * (P @ d["J_r"]).T @ (d["p"] - d["p_d"]),)
                for P, d in zip(ref("Pi_nu", V), samples, strict=False)]
    if fn == "interaction":
        return [((G / dep[:, None]) @ d["J_r"],)
                for G, dep, d in zip(ref("G", V), ref("depths", V), samples, strict=False)]
    raise KeyError(fn)


def args_of(be, fn: str, d: dict) -> dict:
    names = [i["name"] for i in be.spec["functions"][fn]["inputs"]]
    alias = {"Theta_hat": "Theta"}
    return {k: d[alias.get(k, k)] for k in names}


# --- fixtures ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def refs(models):
    return {cfg: Reference(models[cfg]) for cfg in CONFIGS}


@pytest.fixture(scope="module")
def samples(refs):
    return {cfg: sample_inputs(refs[cfg], np.random.default_rng(1000 + k), N_SAMPLES)
            for k, cfg in enumerate(CONFIGS)}


@pytest.fixture(scope="module")
def backends():
    return {cfg: {b: load_backend(cfg, b) for b in BACKENDS} for cfg in CONFIGS}


@pytest.fixture
def tree_copy(tmp_path):
    """generated/ as a tree of symlinks (cheap); tests replace or delete single entries."""
    dst = tmp_path / "generated"
    shutil.copytree(generated_dir(), dst, copy_function=os.symlink,
                    ignore=shutil.ignore_patterns("__pycache__"))
    return dst


@pytest.fixture(scope="session")
def session_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("vsgen_cache")


# --- agreement -----------------------------------------------------------------------------

def test_samples_are_varied(samples, refs):
    for cfg in CONFIGS:
        s = samples[cfg]
        assert len(s) >= 100
        Rs = np.array([d["R_r"] for d in s])
        assert np.allclose(np.einsum("nij,nik->njk", Rs, Rs), np.eye(3), atol=1e-12)
        assert np.allclose(np.linalg.det(Rs), 1.0)
        assert np.std(Rs[:, 0, 0]) > 0.2 and np.std([d["J_r"][2, 3] for d in s]) > 0.5
        assert len({round(d["k"], 12) for d in s}) == len(s)


@pytest.mark.parametrize("fn", FUNCTIONS)
@pytest.mark.parametrize("cfg", CONFIGS)
def test_function_agrees_across_backends_and_derivation(backends, refs, samples, cfg, fn):
    want = expected(refs[cfg], fn, samples[cfg])
    worst = {b: 0.0 for b in BACKENDS}
    for d, ref_out in zip(samples[cfg], want, strict=False):
        for b in BACKENDS:
            be = backends[cfg][b]
            got = be.call(fn, **args_of(be, fn, d))
            assert len(got) == len(ref_out), (b, fn)
            for g, w in zip(got, ref_out, strict=False):
                assert np.all(np.isfinite(g)), (b, fn)
                worst[b] = max(worst[b], rel_err(g, w))
    assert max(worst.values()) <= TOL, f"{cfg}.{fn}: worst relative error per backend {worst}"


@pytest.mark.parametrize("cfg", CONFIGS)
def test_named_methods_match_call(backends, samples, cfg):
    """The convenience methods route to the same functions with the same argument order."""
    d = samples[cfg][0]
    for b in BACKENDS:
        be = backends[cfg][b]
        assert rel_err(be.theta(d["A_bar"], d["R_c"], d["p_c"], d["x_p"]), d["theta_true"]) <= TOL
        assert rel_err(be.Pi(d["R_r"], d["x_r"], d["J_r"], d["p"], d["p_d"], d["Theta"]),
                       be.call("Pi", **args_of(be, "Pi", d))[0]) == 0.0
        assert rel_err(be.control(d["R_r"], d["x_r"], d["J_r"], d["p"], d["p_d"], d["Theta"], d["k"]),
                       be.call("control", **args_of(be, "control", d))[0]) == 0.0
        assert rel_err(be.depth_regressor(d["R_r"], d["x_r"]),
                       be.call("depth_regressor", R_r=d["R_r"], x_r=d["x_r"])[0]) == 0.0


@pytest.mark.parametrize("cfg", CONFIGS)
def test_derivation_identities_at_the_true_theta(backends, refs, samples, cfg):
    """Cross-checks through independent paths: p̂(Θ) = p, Π(Θ) = (B1 + ½E1C1)J_r (eq. 57 in the
    physical unknowns), W3Θ = Πu (eq. 21), W̄(p̂)Θ = Z(p − p̂) and W̄(p̂)Θ̂ = 0 (eq. 43), and
    ṗ = L(Θ)u against a central difference of the true projection along the motion."""
    be, ref = backends[cfg]["casadi"], refs[cfg]
    ss = samples[cfg][:25]
    V = np.array([ref.vector(d) for d in ss])
    Pi_phys = ref("Pi_nu_physical", V)
    for d, Pp in zip(ss, Pi_phys, strict=False):
        th, n = d["theta_true"], be.n_points
        R_r, x_r, J_r = d["R_r"], d["x_r"], d["J_r"]
        p_hat, z_hat = be.predict(R_r, x_r, th)
        assert rel_err(p_hat, d["p"]) < 1e-11 and rel_err(z_hat, d["z"]) < 1e-11
        Pi = be.Pi(R_r, x_r, J_r, d["p"], d["p_d"], th)
        assert rel_err(Pi, Pp @ J_r) < 1e-11
        W3, Wbar = be.regressors(R_r, x_r, J_r, d["u"], d["p"], d["p_d"], d["p_hat"])
        assert rel_err(W3 @ th, Pi @ d["u"]) < 1e-10
        zz = np.repeat(d["z"], 2)
        assert rel_err(Wbar @ th, zz * (d["p"] - d["p_hat"])) < 1e-9
        assert np.max(np.abs(Wbar @ d["Theta"])) <= 1e-9 * np.max(np.abs(Wbar)) * np.max(np.abs(d["Theta"])) * be.n_params
        L = be.interaction(R_r, x_r, J_r, d["p"], th)
        nu = J_r @ d["u"]
        h = 1e-6

        def moved(t):
            w = nu[3:] * t
            a = np.linalg.norm(w)
            K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
            E = np.eye(3) + (np.sin(a) / a) * K + ((1 - np.cos(a)) / a ** 2) * K @ K
            return be.pixels(d["A_bar"], d["R_c"], d["p_c"], d["x_p"], E @ R_r, x_r + nu[:3] * t)[0]
        fd = (moved(h) - moved(-h)) / (2 * h)
        assert rel_err(L @ d["u"], fd) < 1e-5, n


# --- the C kernel --------------------------------------------------------------------------

def controller_step_c(be, d, Gamma, alpha, u_max):
    lib, pre = be.lib, be.prefix
    f = getattr(lib, f"{pre}_controller_step")
    f.restype = ct.c_int
    f.argtypes = [DP] * 7 + [ct.c_double] * 3 + [DP] * 6 + [LP]
    for name in ("work_size", "iwork_size"):
        getattr(lib, f"{pre}_{name}").restype = ct.c_int
    work = np.full(getattr(lib, f"{pre}_work_size")(), np.nan)
    iwork = np.zeros(getattr(lib, f"{pre}_iwork_size")(), dtype=np.int64)
    n, p = be.n_points, be.n_params
    out = {"u": np.full(6, np.nan), "p_hat": np.full(2 * n, np.nan), "z_hat": np.full(n, np.nan),
           "theta_dot": np.full(p, np.nan), "Gamma_dot": np.full(p * p, np.nan)}
    ins = [np.asarray(a, dtype=float).ravel(order="F").copy()          # column-major, contiguous
           for a in (d["R_r"], d["x_r"], d["J_r"], d["p"], d["p_d"], d["Theta"], Gamma)]
    ret = f(*[a.ctypes.data_as(DP) for a in ins], float(d["k"]), float(alpha), float(u_max),
            *[o.ctypes.data_as(DP) for o in out.values()], work.ctypes.data_as(DP),
            iwork.ctypes.data_as(LP))
    assert ret == 0
    out["Gamma_dot"] = out["Gamma_dot"].reshape(p, p, order="F")
    return out


def random_spd(rng, p: int) -> np.ndarray:
    A = rng.normal(size=(p, p))
    scale = np.exp(rng.uniform(-3, 1, p))
    G = scale[:, None] * (A @ A.T / p + 0.05 * np.eye(p)) * scale[None, :]
    return 0.5 * (G + G.T)


@pytest.mark.parametrize("saturate", [False, True])
@pytest.mark.parametrize("cfg", CONFIGS)
def test_kernel_controller_step_matches_numpy_update_terms(backends, samples, cfg, saturate):
    c, cas = backends[cfg]["c"], backends[cfg]["casadi"]
    rng = np.random.default_rng(7 + saturate)
    n_scaled = 0
    for d in samples[cfg][:20]:
        Gamma = random_spd(rng, c.n_params)
        assert np.min(np.linalg.eigvalsh(Gamma)) > 0
        alpha = float(rng.uniform(0.5, 20))
        u = cas.control(d["R_r"], d["x_r"], d["J_r"], d["p"], d["p_d"], d["Theta"], d["k"])
        u_max = 0.5 * np.max(np.abs(u)) if saturate else 0.0
        scale = u_max / np.max(np.abs(u)) if saturate else 1.0
        n_scaled += scale < 1
        u = u * scale
        p_hat, z_hat = cas.predict(d["R_r"], d["x_r"], d["Theta"])
        W3, Wbar = cas.regressors(d["R_r"], d["x_r"], d["J_r"], u, d["p"], d["p_d"], p_hat)
        td, Gd, _ = update_terms(Gamma, W3, Wbar, d["p"] - d["p_d"], d["p"] - p_hat, alpha)
        got = controller_step_c(c, d, Gamma, alpha, u_max)
        for key, want in (("u", u), ("p_hat", p_hat), ("z_hat", z_hat), ("theta_dot", td),
                          ("Gamma_dot", Gd)):
            err = rel_err(got[key], want)
            assert err <= TOL, f"{cfg} controller_step {key}: relative error {err:.3g}"
        assert np.array_equal(got["Gamma_dot"], got["Gamma_dot"].T), "Γ̇ is not exactly symmetric"
    assert n_scaled == (20 if saturate else 0)


def _loops(backends, name: str, cfg: str):
    c, cas = backends[cfg]["c"], backends[cfg]["casadi"]
    sim = Simulation(name, backend=c)
    s, ctl = sim.scenario, sim.scenario.controller
    assert s.configuration == cfg and s.integrator.method == "rk4"
    args = (s.A_bar, s.R_c, s.p_c, s.x_p, s.dh, s.p_d, ctl.k, sim.alpha, ctl.epsilon, ctl.u_max)
    loops = {b.name: b.closed_loop(*args, adapt=True, theta=sim.theta) for b in (c, cas)}
    G0 = np.diag(sim.gamma0_diag)
    states = {k: lp.initial_state(np.asarray(s.q0, float), sim.theta_hat0.copy(), G0) for k, lp in loops.items()}
    return loops, states, float(s.integrator.dt), c.n_params


@pytest.mark.parametrize("name, cfg", [("S1", "camera_in_hand"), ("S2", "fixed_camera")])
def test_c_closed_loop_matches_casadi_over_20_rk4_steps(backends, name, cfg):
    loops, states, dt, p = _loops(backends, name, cfg)
    assert type(loops["c"]).__name__ == "CClosedLoop" and type(loops["casadi"]).__name__ == "PythonClosedLoop"
    assert np.array_equal(states["c"].x, states["casadi"].x)
    blocks = {"q": slice(0, 6), "theta_hat": slice(6, 6 + p), "Gamma": slice(6 + p, 6 + p + p * p),
              "v_theta": slice(6 + p + p * p, None)}
    x0 = states["c"].x.copy()
    for step in range(20):
        infos = {}
        for k in ("c", "casadi"):
            states[k], infos[k] = loops[k].step(states[k], dt, method="rk4")
        for key in ("u", "p", "z", "p_hat", "z_hat", "e"):
            err = rel_err(infos["c"][key], infos["casadi"][key])
            assert err <= 1e-9, f"{name} step {step} info {key}: relative error {err:.3g}"
        assert infos["c"]["scale"] == pytest.approx(infos["casadi"]["scale"], rel=1e-9)
        assert infos["c"]["proj_active"] == infos["casadi"]["proj_active"]
        for blk, sl in blocks.items():
            err = rel_err(states["c"].x[sl], states["casadi"].x[sl])
            assert err <= 1e-9, f"{name} after step {step + 1}: {blk} relative error {err:.3g}"
    moved = np.max(np.abs(states["c"].x[6:6 + p] - x0[6:6 + p])) / np.max(np.abs(x0[6:6 + p]))
    assert moved > 1e-9, "Θ̂ did not change: the comparison would be vacuous"
    assert np.max(np.abs(states["c"].q - x0[:6])) > 1e-6
    assert np.max(np.abs(states["c"].Gamma - x0[6 + p:6 + p + p * p].reshape(p, p, order="F"))) > 0


# --- bad input -----------------------------------------------------------------------------

WITH_R_r = [f for f in FUNCTIONS if f not in ("theta",)]


@pytest.mark.parametrize("b", BACKENDS)
@pytest.mark.parametrize("fn", WITH_R_r)
def test_wrong_shape_names_function_and_input(backends, samples, fn, b):
    be = backends["fixed_camera"][b]
    kwargs = args_of(be, fn, samples["fixed_camera"][0])
    kwargs["R_r"] = np.zeros((3, 2))
    with pytest.raises(BackendError) as ei:
        be.call(fn, **kwargs)
    msg = str(ei.value)
    assert fn in msg and "R_r" in msg and "(3, 2)" in msg, msg


@pytest.mark.parametrize("b", BACKENDS)
def test_wrong_length_and_type(backends, samples, b):
    be = backends["camera_in_hand"][b]
    d = samples["camera_in_hand"][0]
    with pytest.raises(BackendError, match=r"predict.*Theta"):
        be.predict(d["R_r"], d["x_r"], d["Theta"][:-1])
    with pytest.raises(BackendError, match=r"theta.*x_p"):
        be.theta(d["A_bar"], d["R_c"], d["p_c"], d["x_p"].T)
    with pytest.raises(BackendError, match=r"depth_regressor.*R_r"):
        be.depth_regressor("not a matrix", d["x_r"])


@pytest.mark.parametrize("b", BACKENDS)
def test_unknown_or_missing_input_names(backends, samples, b):
    be = backends["camera_in_hand"][b]
    d = samples["camera_in_hand"][0]
    with pytest.raises(BackendError) as ei:
        be.call("predict", R_r=d["R_r"], x_r=d["x_r"], Theta=d["Theta"], theta_bogus=1.0)
    assert "predict" in str(ei.value) and "theta_bogus" in str(ei.value)
    with pytest.raises(BackendError) as ei:
        be.call("control", R_r=d["R_r"], x_r=d["x_r"], J_r=d["J_r"], p=d["p"], p_d=d["p_d"], Theta=d["Theta"], k=1.0)
    assert "control" in str(ei.value) and "Theta" in str(ei.value)
    with pytest.raises(BackendError, match="predict.*x_r"):
        be.call("predict", R_r=d["R_r"], Theta=d["Theta"])
    with pytest.raises(BackendError, match="no_such_function"):
        be.call("no_such_function", 1)


def test_unknown_backend_or_configuration():
    with pytest.raises(BackendError, match="fortran"):
        load_backend("camera_in_hand", "fortran")
    with pytest.raises(BackendError, match="eye_to_hand"):
        load_backend("eye_to_hand", "casadi")


def _load_everything(root: Path, cfg: str) -> None:
    m = load_manifest(root)
    CasadiBackend(m, cfg)
    NumpyBackend(m, cfg)


MISSING = [
    "fixed_camera/Pi.casadi",
    "camera_in_hand/regressors.casadi",
    "fixed_camera/vsgen_fixed_camera_kernel.c",
    "fixed_camera/vsgen_fixed_camera_functions.h",
    "robot/jacob0.casadi",
    "fixed_camera/numpy_functions.py",
]


@pytest.mark.parametrize("rel", MISSING)
def test_missing_generated_file_is_a_backend_error(tree_copy, rel):
    _load_everything(tree_copy, "fixed_camera")          # the intact copy loads
    (tree_copy / rel).unlink()
    with pytest.raises(BackendError) as ei:
        _load_everything(tree_copy, "fixed_camera")
    assert Path(rel).name in str(ei.value), str(ei.value)


def test_manifest_missing_or_invalid(tmp_path):
    with pytest.raises(BackendError, match="manifest.json"):
        load_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text("{ not json")
    with pytest.raises(BackendError, match="JSON"):
        load_manifest(tmp_path)


def test_no_compiler_suggests_casadi(monkeypatch, tmp_path):
    monkeypatch.setenv("CC", "vsgen-no-such-compiler")
    monkeypatch.setenv("VSGEN_CACHE", str(tmp_path / "cache"))
    with pytest.raises(BackendError) as ei:
        load_backend("fixed_camera", "c")
    msg = str(ei.value)
    assert "casadi" in msg and "vsgen-no-such-compiler" in msg, msg
    be = load_backend("fixed_camera", "casadi")                # the suggested route works
    assert be.name == "casadi"
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").iterdir())


@pytest.mark.integration
def test_compiler_failure_reports_compiler_output(monkeypatch, tmp_path, tree_copy):
    monkeypatch.setenv("VSGEN_CACHE", str(tmp_path / "cache"))
    src = tree_copy / "fixed_camera" / "vsgen_fixed_camera_functions.c"
    text = src.read_text()
    src.unlink()
    marker = "vsgen test: this source is broken on purpose"
    src.write_text(text.replace("#include <math.h>", f"#include <math.h>\n#error {marker}", 1)
                   if "#include <math.h>" in text else f"#error {marker}\n" + text)
    with pytest.raises(BackendError) as ei:
        CBackend(load_manifest(tree_copy), "fixed_camera")
    msg = str(ei.value)
    assert marker in msg and "error" in msg and "vsgen_fixed_camera_functions.c" in msg, msg
    cache = tmp_path / "cache"
    leftovers = [f for f in cache.glob("*") if f.suffix != ".lock"] if cache.exists() else []
    assert leftovers == [], f"a failed build left {leftovers}"   # the lock file holds no result


@pytest.mark.integration
def test_cache_is_reused_and_keyed_by_content(monkeypatch, session_cache, tree_copy):
    monkeypatch.setenv("VSGEN_CACHE", str(session_cache))
    compiles: list[list[str]] = []          # the links: one per library built
    objects: list[str] = []                 # the sources compiled to objects
    real_run = subprocess.run

    def spy(cmd, *a, **kw):
        if "-o" in cmd:
            (objects.append(cmd[cmd.index("-c") + 1]) if "-c" in cmd else compiles.append(list(cmd)))
        return real_run(cmd, *a, **kw)
    monkeypatch.setattr(compile_mod.subprocess, "run", spy)

    first = CBackend(load_manifest(), "fixed_camera", flags=FAST_FLAGS)
    path = first.library_path
    assert path.parent == session_cache and path.exists()
    assert len(compiles) == 1
    sources = load_manifest().config("fixed_camera")["c_sources"]
    assert sorted(Path(o).name for o in objects) == sorted(sources), "each source compiled once"
    stat = path.stat()
    second = CBackend(load_manifest(), "fixed_camera", flags=FAST_FLAGS)
    assert second.library_path == path
    assert len(compiles) == 1, "the second load recompiled"
    assert path.stat().st_mtime_ns == stat.st_mtime_ns and path.stat().st_ino == stat.st_ino
    d = np.random.default_rng(3)
    R, x = rotation(d), d.uniform(-1, 1, 3)
    assert rel_err(second.depth_regressor(R, x), first.depth_regressor(R, x)) == 0.0

    # a changed source (here a header comment) is a new key: rebuilt, the old entry untouched
    hdr = tree_copy / "fixed_camera" / "vsgen_fixed_camera_kernel.h"
    text = hdr.read_text()
    hdr.unlink()
    hdr.write_text(text + "\n/* changed */\n")
    third = CBackend(load_manifest(tree_copy), "fixed_camera", flags=FAST_FLAGS)
    assert third.library_path != path and len(compiles) == 2
    assert path.stat().st_mtime_ns == stat.st_mtime_ns


@pytest.mark.integration
@pytest.mark.parametrize("backend", ["c", "casadi"])
@pytest.mark.parametrize("eps_shift", [None, 0.05])
def test_integrated_s_equals_theta_tilde_gamma_inverse_theta_tilde(backends, backend, eps_shift):
    """s carried by the closed loop obeys ds/dt = 2|W̄Θ̃|² − 2Θ̃ᵀΓ⁻¹Θ̂̇; it must stay equal to
    Θ̃ᵀΓ⁻¹Θ̃ computed from the integrated Γ, also while the projection acts (ε raised above the
    predicted depths so that the constraint binds)."""
    be = backends["camera_in_hand"][backend]
    sim = Simulation("S1", backend=be)
    s, ctl = sim.scenario, sim.scenario.controller
    eps = ctl.epsilon
    if eps_shift is not None:
        R_r, x_r = be.fkine(s.q0, s.dh)
        eps = float(np.max(be.predict(R_r, x_r, sim.theta_hat0)[1])) + eps_shift
    loop = be.closed_loop(s.A_bar, s.R_c, s.p_c, s.x_p, s.dh, s.p_d, ctl.k, sim.alpha, eps,
                          ctl.u_max, adapt=True, theta=sim.theta)
    state = loop.initial_state(np.asarray(s.q0, float), sim.theta_hat0.copy(), np.diag(sim.gamma0_diag))
    n_steps, projected = 200, 0
    for _ in range(n_steps):
        state, info = loop.step(state, float(s.integrator.dt))
        projected += info["proj_active"]
    tt = sim.theta - state.theta_hat
    direct = float(tt @ np.linalg.solve(state.Gamma, tt))
    assert state.v_theta == pytest.approx(direct, rel=1e-7)
    assert (projected > 0) == (eps_shift is not None)


@pytest.mark.integration
def test_cached_library_is_used_without_a_compiler(monkeypatch, tmp_path):
    """Once built, a library for the same sources and flags loads on a machine with no compiler."""
    monkeypatch.setenv("VSGEN_CACHE", str(tmp_path / "cache"))
    from vsgen.runtime.backends.c_backend import CBackend
    m = load_manifest()
    first = CBackend(m, "fixed_camera")
    monkeypatch.setenv("CC", "no-such-compiler-vsgen")
    again = CBackend(m, "fixed_camera")
    assert again.library_path == first.library_path


@pytest.mark.parametrize("cfg", sorted(CONFIGURATIONS))
def test_header_work_size_constants_match_the_kernel(cfg):
    import re
    be = load_backend(cfg, "c")
    pre = be.spec["c_prefix"]
    header = (be.manifest.root / cfg / f"{pre}_kernel.h").read_text()
    consts = {k: int(v) for k, v in re.findall(rf"#define {pre}_(I?WORK_SIZE) (\d+)", header)}
    for name in ("work_size", "iwork_size"):
        getattr(be.lib, f"{pre}_{name}").restype = ct.c_int
    assert consts["WORK_SIZE"] == getattr(be.lib, f"{pre}_work_size")() == be.spec["kernel"]["work_size"]
    assert consts["IWORK_SIZE"] == getattr(be.lib, f"{pre}_iwork_size")() == be.spec["kernel"]["iwork_size"]
