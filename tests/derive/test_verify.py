"""`vsgen verify`: every identity passes, the errata are reported as expected failures, the
JSON output and the exit code, a broken identity is caught, and SymPy agrees with SymEngine.

The full verification runs once, in process on the session's models, and its rows (the JSON
the command prints) are shared; the command line itself is run once, in the integration tier.
"""
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import symengine as se
import sympy as sp

from vsgen.derive import verify
from vsgen.derive.cli import verify_main
from vsgen.derive.geometry import CONFIGURATIONS
from vsgen.derive.identities import identities
from vsgen.derive.model import Model
from vsgen.derive.sampling import Evaluator, sample_state
from vsgen.derive.verify_eval import FastEvaluator

CONFIG_NAMES = list(CONFIGURATIONS)
KEYS = {"identity", "equation", "configuration", "method", "residual", "passed"}


def _vsgen() -> list[str]:
    exe = Path(sys.executable).with_name("vsgen")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "vsgen.cli"]


@pytest.fixture(scope="module")
def cli_run():
    proc = subprocess.run(_vsgen() + ["verify", "--json"], capture_output=True, text=True, timeout=300)
    return proc


@pytest.fixture(scope="module")
def rows(models):
    """What `vsgen verify --json` prints (verify.run's checks), on the shared models."""
    results = []
    for name in CONFIG_NAMES:
        results += verify.check_model(models[name])
        results.append(verify.finite_difference_check(models[name]))
    return json.loads(json.dumps([r.to_json() for r in results], ensure_ascii=False))


@pytest.fixture(scope="module")
def idents(models):
    return {name: {i.key: i for i in identities(m)} for name, m in models.items()}


def find(rows, configuration, identity_part, method_part=""):
    hits = [r for r in rows if r["configuration"] == configuration and identity_part in r["identity"]
            and method_part in r["method"]]
    assert hits, (configuration, identity_part, method_part)
    return hits


# --- the command line ----------------------------------------------------------------------

@pytest.mark.integration
def test_cli_json_exit_code_and_keys(cli_run, rows):
    assert cli_run.returncode == 0, cli_run.stderr
    assert "FAILED" not in cli_run.stderr
    cli_rows = json.loads(cli_run.stdout)
    assert [(r["configuration"], r["identity"], r["method"], r["passed"]) for r in cli_rows] == \
        [(r["configuration"], r["identity"], r["method"], r["passed"]) for r in rows]
    rows = cli_rows
    assert isinstance(rows, list) and rows
    for r in rows:
        assert isinstance(r, dict)
        assert KEYS <= set(r), set(r)
        assert isinstance(r["passed"], bool)
        assert r["residual"] is None or isinstance(r["residual"], (int, float))
    assert {r["configuration"] for r in rows} == set(CONFIG_NAMES)


@pytest.mark.integration
def test_every_check_passes(rows):
    failed = [(r["configuration"], r["identity"], r["method"]) for r in rows if not r["passed"]]
    assert not failed


@pytest.mark.integration
@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_every_identity_proved_and_checked(rows, idents, name):
    """Each identity that must hold has a passing symbolic proof and a passing numeric check."""
    for ident in idents[name].values():
        if not ident.holds:
            continue
        mine = [r for r in rows if r["configuration"] == name and r["identity"] == ident.identity]
        methods = {r["method"].split(",")[0].split(" (")[0] for r in mine}
        assert "numeric" in methods, ident.identity
        if ident.cleared is not None:
            assert "symbolic proof" in methods, ident.identity
        for r in mine:
            assert r["passed"], r
            if r["method"].startswith("numeric"):
                assert r["residual"] <= verify.NUMERIC_TOL, r


@pytest.mark.integration
@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_finite_difference_row(rows, name):
    (r,) = find(rows, name, "against finite differences", "finite difference")
    assert r["passed"] and r["residual"] <= verify.FD_TOL


# --- the errata rows -------------------------------------------------------------------------

def _refuted(r, erratum):
    assert r["expected"] == f"fails (erratum {erratum})", r
    assert r["passed"] is True, r
    assert r["residual"] > verify.REFUTED, r


@pytest.mark.integration
def test_erratum1_printed_rate_refuted(rows):
    for part in ("(10) as printed, base-frame J_r", "(10) as printed, EE-frame J_e", "(14) as printed"):
        (r,) = find(rows, "camera_in_hand", part, "numeric")
        _refuted(r, 1)
    (r,) = find(rows, "camera_in_hand", "R_r transposed and mixed Jacobian", "numeric")
    assert r["passed"] and r["residual"] <= verify.NUMERIC_TOL
    for name in CONFIG_NAMES:
        for r in find(rows, name, "dm̄_i/dt = corrected closed form"):
            assert r["passed"] and r["expected"] == "holds"


@pytest.mark.integration
@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_erratum2_printed_38_refuted(rows, name):
    (r,) = find(rows, name, "(38) as printed", "numeric")
    _refuted(r, 2)
    for r in find(rows, name, "with the corrected (38)"):
        assert r["passed"] and r["expected"] == "holds"


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_erratum2_printed_38_refuted_for_every_point(models, name):
    """p̃_i = W̄_i[Θ̃1i; Θ̃2i]/z_i for every point; the printed [Θ̂1i; Θ̃2i] fails for every point."""
    m = models[name]
    par, n = m.param, m.n_points
    ev = Evaluator(m)
    rng = np.random.default_rng(8)
    W1 = [par.W1(i) for i in range(n)]
    W2 = [par.W2(i) for i in range(n)]
    worst_ok, worst_printed = np.zeros(n), np.full(n, np.inf)
    for _ in range(10):
        st = sample_state(m, ev, rng)
        p_hat = st["vector"][ev.symbols.index(m.s.p_hat[0]):][: 2 * n]
        tt = st["theta"] - st["theta_hat"]
        for i in range(n):
            w1 = ev(W1[i], st).reshape(2, -1)
            w2 = ev(W2[i], st).reshape(1, -1)
            Wb = np.hstack([w1, -p_hat[2 * i: 2 * i + 2, None] * w2])
            t1, t2 = par.theta1[i], par.theta2[i]
            p_tilde = st["p"][2 * i: 2 * i + 2] - p_hat[2 * i: 2 * i + 2]
            ok = Wb @ np.concatenate([tt[t1], tt[t2]]) / st["z"][i]
            printed = Wb @ np.concatenate([st["theta_hat"][t1], tt[t2]]) / st["z"][i]
            worst_ok[i] = max(worst_ok[i], verify.relative_residual(p_tilde, ok))
            worst_printed[i] = min(worst_printed[i], verify.relative_residual(p_tilde, printed))
    assert np.all(worst_ok < 1e-9), worst_ok
    assert np.all(worst_printed > verify.REFUTED), worst_printed


@pytest.mark.integration
@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_erratum3_printed_52_refuted(rows, name):
    (r,) = find(rows, name, "Ā_e1 in every block", "numeric")
    _refuted(r, 3)


@pytest.mark.integration
@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_erratum4_B1_and_Pi_of_57_hold(rows, name):
    """(18) is what "(19)" means; Π = (B1 + ½E1C1)J_r of (57) holds."""
    for part in ("Z ė = B1 J_r u", "Ż e = E1 C1 J_r u", "Π = (B1 + ½E1C1) J_r"):
        hits = [r for r in find(rows, name, part) if "as printed" not in r["identity"]]
        assert {r["method"].split(" (")[0].split(",")[0] for r in hits} == {"symbolic proof", "numeric"}
        assert all(r["passed"] and r["expected"] == "holds" for r in hits)


@pytest.mark.integration
@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_erratum6_W3_zero_columns_row(rows, name):
    (r,) = find(rows, name, "W3 uses 117 of p = 120 entries", "structural")
    assert r["expected"] == "fails (erratum 6)" and r["passed"] and r["residual"] == 3


@pytest.mark.integration
@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_erratum7_lyapunov_row(rows, name):
    (r,) = find(rows, name, "dV/dt = ", "numeric")
    assert r["expected"] == "holds (erratum 7)" and r["passed"] and r["residual"] <= verify.NUMERIC_TOL


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_erratum7_alpha_max_z_suffices(models, name):
    """V̇ along (27), (44), (48) from the definitions: ≤ −k|Π̂ᵀe|² with α = max z; with
    α < min z and e = 0 it is positive, so max z is the threshold (V̇ ≤ 0 at α = max z; the
    conclusions W̄Θ̃ → 0 need α > max z strictly)."""
    m = models[name]
    n, p = m.n_points, m.p
    ev = Evaluator(m)
    rng = np.random.default_rng(9)
    Wbar, Pi_u = se.DenseMatrix(m.Wbar), se.DenseMatrix(m.Pi_u)
    W3 = se.DenseMatrix(m.W3)
    Pi_hat = m.Pi_nu_of(se.DenseMatrix(p, 1, list(m.theta_hat)))
    i_nu, i_pd, i_ph = (ev.symbols.index(s[0]) for s in (m.s.nu, m.s.p_d, m.s.p_hat))
    k, done = 0.01, 0
    while done < 8:
        st = sample_state(m, ev, rng)
        if np.min(st["z"]) < 0.1:               # points in front of the camera (eq. 34)
            continue
        done += 1
        for alpha_of, zero_e in ((np.max, False), (lambda z: 0.5 * np.min(z), True)):
            vec = st["vector"].copy()
            if zero_e:
                vec[i_pd: i_pd + 2 * n] = st["p"]
            e = st["p"] - vec[i_pd: i_pd + 2 * n]
            Ph = ev(Pi_hat, {"vector": vec}).reshape(2 * n, 6)
            u = -k * Ph.T @ e                       # (27), J_r = I without loss
            vec[i_nu: i_nu + 6] = u
            s = {"vector": vec}
            Wb = ev(Wbar, s).reshape(2 * n, p)
            W3u = ev(W3, s).reshape(2 * n, p)
            tt = st["theta"] - st["theta_hat"]
            p_tilde = st["p"] - vec[i_ph: i_ph + 2 * n]
            alpha = alpha_of(st["z"])
            # V = ½eᵀZe + ½Θ̃ᵀΓ⁻¹Θ̃: eᵀ(Zė + ½Że) = eᵀΠu (20); dΘ̃/dt = −Γ(αW̄ᵀp̃ + W3ᵀe) (44);
            # d(Γ⁻¹)/dt = 2W̄ᵀW̄ (48)
            Vdot = e @ ev(Pi_u, s) - tt @ (alpha * Wb.T @ p_tilde + W3u.T @ e) + np.sum((Wb @ tt) ** 2)
            scale = np.sum((Wb @ tt) ** 2) * alpha / np.min(st["z"]) + k * np.sum((Ph.T @ e) ** 2)
            if zero_e:
                assert Vdot > 0.1 * np.sum((Wb @ tt) ** 2)
            else:
                assert Vdot <= -k * np.sum((Ph.T @ e) ** 2) + 1e-9 * scale


@pytest.mark.integration
@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_erratum8_rank_rows(rows, name):
    (r,) = find(rows, name, "rank ∫W̄ᵀW̄ = 119 of 120", "numeric")
    assert r["expected"] == "fails (erratum 8)" and r["passed"]
    (r,) = find(rows, name, "λmin/λmax of ∫_window Π̂Π̂ᵀ (8×8)", "regulation trajectory")
    assert r["expected"] == "fails (erratum 8)" and r["passed"] and r["residual"] < verify.PE_DECAY
    for r in find(rows, name, "W̄(p̂) Θ̂ = 0"):
        assert r["passed"]


@pytest.fixture(scope="module")
def sampled(models):
    out = {}
    for name, m in models.items():
        ev = FastEvaluator(m)
        rng = np.random.default_rng(0)
        out[name] = (m, ev, [sample_state(m, ev, rng) for _ in range(5)], rng)
    return out


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_erratum8_excitation_row_flips_under_persistent_motion(sampled, name):
    """Mutation: a motion that never stops keeps λmin of the window integral away from 0, so
    the 'expected failure of (50)' row must fail; the regulation motion makes it pass."""
    m, ev, states, _ = sampled[name]
    assert verify.excitation_check(m, ev, states, "regulation").passed
    moving = verify.excitation_check(m, ev, states, "persistent")
    assert not moving.passed and moving.residual > 0.1


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_erratum8_rank_row_fails_when_motion_is_too_poor(sampled, name):
    """Mutation: three poses give 3·2N = 24 rows < p − 1, so the rank row must fail."""
    m, ev, states, rng = sampled[name]
    assert not verify.identifiability_check(m, ev, states[0], rng, n_poses=3).passed


ERRATA = Path(__file__).resolve().parents[2] / "ERRATA.md"


def _measured_block() -> tuple[str, list[tuple[str, str, str, str]]]:
    text = ERRATA.read_text(encoding="utf-8")
    start = text.index("<!-- measured:")
    body, block = text[:start], text[start:text.index("-->", start)]
    lines = [ln.split(" | ") for ln in block.splitlines()[1:] if ln.strip()]
    return body, [tuple(x.strip() for x in ln) for ln in lines]


@pytest.mark.integration
def test_errata_numbers_match_verify(rows):
    """Every number ERRATA.md quotes in its measured block comes from today's verify: refuted
    residuals (≥ 1e-3) to 3 significant digits, round-off residuals to their order of magnitude;
    each listed number also appears in the text."""
    body, entries = _measured_block()
    assert len(entries) >= 20
    for cfg, ident, method, quoted in entries:
        hits = [r for r in rows if r["configuration"] == cfg and r["identity"].startswith(ident)
                and r["method"].startswith(method)]
        hits = [r for r in hits if r["identity"] == ident] or hits    # exact name first
        assert len(hits) == 1, (cfg, ident, method, len(hits))
        got, want = hits[0]["residual"], float(quoted)
        if want >= 1e-3:
            assert f"{got:.2e}" == quoted, (ident, cfg, got, quoted)
        else:
            assert got < 1e-3 and abs(np.log10(max(got, 1e-17) / max(want, 1e-17))) < 1, (ident, cfg, got, quoted)
        assert quoted in body, f"{quoted} ({ident}, {cfg}) is listed but not quoted in ERRATA.md"


@pytest.mark.integration
def test_errata_check_catches_a_stale_number(rows, tmp_path, monkeypatch):
    """Mutation: a stale residual (the 1.77 of an older verify) must fail the comparison."""
    text = ERRATA.read_text(encoding="utf-8").replace(
        "camera_in_hand | p̃ = F1 W̄ [Θ̂1ᵀ Θ̃2ᵀ]ᵀ, (38) as printed | numeric | 1.96e+00",
        "camera_in_hand | p̃ = F1 W̄ [Θ̂1ᵀ Θ̃2ᵀ]ᵀ, (38) as printed | numeric | 1.77e+00")
    stale = tmp_path / "ERRATA.md"
    stale.write_text(text, encoding="utf-8")
    monkeypatch.setattr(sys.modules[__name__], "ERRATA", stale)
    with pytest.raises(AssertionError):
        test_errata_numbers_match_verify(rows)


@pytest.mark.integration
@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_erratum9_sign_branch_rows(rows, name):
    hits = find(rows, name, "Θ → −Θ")
    assert len(hits) == 2 and all(r["passed"] for r in hits)


# --- a broken identity is caught -----------------------------------------------------------

ARGS = ["--configuration", "camera_in_hand", "--states", "5"]


@pytest.mark.integration
def test_broken_identity_makes_verify_fail(monkeypatch, capsys):
    original = verify.identities

    def broken(m):
        out = original(m)
        for ident in out:
            if ident.key == "W3":               # Πu = W3Θ with its first row perturbed by 1 %
                bump = ident.rhs[0] * se.Rational(1, 100)
                ident.rhs = [ident.rhs[0] + bump] + list(ident.rhs[1:])
                a, b = ident.cleared[0]
                ident.cleared = [(a, b + bump)] + list(ident.cleared[1:])
        return out

    monkeypatch.setattr(verify, "identities", broken)
    rc = verify_main(ARGS)
    err = capsys.readouterr().err
    assert rc != 0
    failed = [line for line in err.splitlines() if "FAILED" in line]
    assert any("Π u = W3 Θ (21)" in line and "symbolic proof" in line for line in failed), err
    assert any("Π u = W3 Θ (21)" in line and "numeric" in line for line in failed), err
    assert all("Π u = W3 Θ" in line for line in failed), err


@pytest.mark.integration
def test_dropped_W3_column_makes_verify_fail(monkeypatch, capsys):
    original = Model.W3.func

    def dropped(self):
        if "_dropped_W3" not in self.__dict__:
            W = original(self)
            j = next(c for c in range(W.cols) if any(W[r, c] != 0 for r in range(W.rows)))
            self.__dict__["_dropped_W3"] = se.DenseMatrix(
                W.rows, W.cols, [0 if c == j else W[r, c] for r in range(W.rows) for c in range(W.cols)])
        return self.__dict__["_dropped_W3"]

    monkeypatch.setattr(Model, "W3", property(dropped))
    rc = verify_main(ARGS)
    err = capsys.readouterr().err
    assert rc != 0
    assert "FAILED Π u = W3 Θ (21)" in err, err
    assert "FAILED Π u = W3 Θ against finite differences" in err, err


# --- SymPy as the reference engine ---------------------------------------------------------

@pytest.mark.integration
@pytest.mark.parametrize("name, keys", [("camera_in_hand", ["W3", "z", "B1", "ptilde"]),
                                         ("fixed_camera", ["W3", "z"])])
def test_sympy_proofs_agree_with_symengine(idents, name, keys):
    for key in keys:
        ident = idents[name][key]
        assert verify.prove(ident, engine="sympy") is True, key
        assert verify.prove(ident, engine="symengine") is True, key


def test_sympy_proof_rejects_a_false_identity(idents):
    for key in ("W3", "z", "B1"):
        ident = idents["camera_in_hand"][key]
        first = ident.cleared[0]
        bad = se.Symbol("pc1") ** 2
        first = (first[0] + bad, first[1]) if isinstance(first, tuple) else first + bad
        wrong = dataclasses.replace(ident, cleared=[first] + list(ident.cleared[1:]))
        assert verify.prove(wrong, engine="sympy") is False, key
        assert verify.prove(wrong, engine="symengine") is False, key


def _sym_matrix(prefix, rows, cols):
    return sp.Matrix(rows, cols, [sp.Symbol(f"{prefix}{i + 1}{j + 1}") for i in range(rows) for j in range(cols)])


def _sym_vector(names):
    return sp.Matrix([sp.Symbol(s) for s in names])


@pytest.mark.integration
@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_sympy_reference_rebuild_of_21_and_33(models, name):
    """(21) and (33) proved in SymPy from the geometry alone: Πu = Ā_ei ṁ̄_i + ½ż_i e_i rebuilt
    with SymPy's own differentiation along Ṙ_r = S(ω)R_r, ẋ_r = v, against the engine's W3 Θ;
    z_i = r_c3ᵀ(...) against the engine's W2 Θ2i. The engine's ``cleared`` lists are already
    expanded by SymEngine, so this is the independent check."""
    m = models[name]
    par, n = m.param, m.n_points
    A, R_c, R_r = _sym_matrix("a", 2, 3), _sym_matrix("Rc", 3, 3), _sym_matrix("Rr", 3, 3)
    x_r, p_c = _sym_vector(["xr1", "xr2", "xr3"]), _sym_vector(["pc1", "pc2", "pc3"])
    nu = _sym_vector([f"nu{k}" for k in range(1, 7)])
    v, w = nu[:3, 0], nu[3:, 0]

    def S(a):
        return sp.Matrix([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])

    R_dot = S(w) * R_r

    def ddt(expr):
        return (sum((sp.diff(expr, R_r[j, k]) * R_dot[j, k] for j in range(3) for k in range(3)), sp.S(0))
                + sum((sp.diff(expr, x_r[j]) * v[j] for j in range(3)), sp.S(0)))

    theta = sp.Matrix([sp.sympify(e.expr) for e in par.entries])
    W3 = sp.Matrix([[sp.sympify(m.W3[r, j]) for j in range(m.p)] for r in range(2 * n)])
    W3theta = W3 * theta
    for i in range(n):
        x = _sym_vector([f"x{k}_{i + 1}" for k in (1, 2, 3)])
        mbar = m.config.mbar(R_c, R_r, x_r, p_c, x)
        mdot = mbar.applyfunc(ddt)
        u, vv = sp.Symbol(f"u_{i + 1}"), sp.Symbol(f"v_{i + 1}")
        ud, vd = sp.Symbol(f"ud_{i + 1}"), sp.Symbol(f"vd_{i + 1}")
        Bm = (A - sp.Matrix([[0, 0, u], [0, 0, vv]])) * mdot            # Ā_ei ṁ̄_i = B1 J_r u
        Pi_u = [Bm[0] + mdot[2] * (u - ud) / 2, Bm[1] + mdot[2] * (vv - vd) / 2]
        for a in range(2):
            assert sp.expand(Pi_u[a] - W3theta[2 * i + a]) == 0, (i, a)
        W2 = sp.Matrix([[sp.sympify(par.Zd[i, j]) for j in par.theta2[i]]])
        z_param = (W2 * sp.Matrix([theta[j] for j in par.theta2[i]]))[0]
        assert sp.expand(mbar[2] - z_param) == 0, i
    # and the rebuild is sharp: a wrong sign of ω is not W3 Θ
    x = _sym_vector(["x1_1", "x2_1", "x3_1"])
    wrong = (A * (m.config.mbar(R_c, R_r, x_r, p_c, x))).applyfunc(
        lambda e: ddt(e).subs({w[0]: -w[0], w[1]: -w[1], w[2]: -w[2]}, simultaneous=True))
    assert sp.expand(wrong[0] - W3theta[0].subs({sp.Symbol("u_1"): 0, sp.Symbol("ud_1"): 0})) != 0


def test_require_all_raises_verification_error_naming_the_failures():
    """The one place VerificationError comes from: a row whose outcome differs from its expectation."""
    from vsgen.derive.verify import CheckResult, require_all
    from vsgen.errors import VerificationError
    fields = CheckResult.__dataclass_fields__
    base = {name: None for name in fields}
    ok = CheckResult(**{**base, "identity": "ok row", "equation": "(1)", "configuration": "c",
                        "method": "numeric", "residual": 0.0, "expected": "holds", "passed": True})
    bad = CheckResult(**{**base, "identity": "bad row", "equation": "(27)", "configuration": "c",
                         "method": "numeric", "residual": 0.5, "expected": "holds", "passed": False})
    require_all([ok])
    with pytest.raises(VerificationError, match=r"bad row \(27\).*residual 0\.5") as e:
        require_all([ok, bad])
    assert e.value.exit_code == 1 and "ok row" not in str(e.value)


def test_pose_pixels_are_sample_states_and_keep_the_random_stream(models):
    """The finite-difference check's pixels: those of sample_state at the pose, bit for bit,
    with the same draws (every later configuration of the check stays the same)."""
    from vsgen.derive.sampling import random_rotation
    m = models["camera_in_hand"]
    ev = FastEvaluator(m)
    st = sample_state(m, ev, np.random.default_rng(0))
    R, x = random_rotation(np.random.default_rng(1)), np.array([0.1, -0.2, 0.3])
    a, b = np.random.default_rng(7), np.random.default_rng(7)
    s = sample_state(m, ev, a, physical=st["phys"], R_r=R, x_r=x, nu=np.zeros(6))
    p, z = verify._pose_pixels(m, ev, b, st["phys"], R, x)
    assert np.array_equal(p, s["p"]) and np.array_equal(z, s["z"])
    assert a.random() == b.random()
