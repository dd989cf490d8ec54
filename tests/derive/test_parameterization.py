"""Θ by monomial extraction and merging (eqs. 21, 32-33, 43, Remark 5; docs/parameterization.md#theta).

Only facts stated by the paper or docs/parameterization.md are asserted: p = 120 = 12 common + 4 × 27,
r1 = 26, r2 = 13, W̄ 26 nonzeros a row, W3 24, three zero columns of W3 (the offset inner
products, erratum 6), and that every Θ name says what the entry is.
"""
import dataclasses
import re

import numpy as np
import pytest
import symengine as se

from vsgen.derive.errors import DerivationError
from vsgen.derive.geometry import CAMERA_IN_HAND, CONFIGURATIONS, FIXED_CAMERA
from vsgen.derive.model import Model

CONFIG_NAMES = list(CONFIGURATIONS)
N_POINTS = 4

# a readable Θ name: a sum of terms, each a camera product (m_jk of M = Ā R_c, c_k of r_c3)
# times geometric unknowns (pc_k, or coordinate k of point i as xk_i)
TERM = r"(m[12][123]|c[123])((?:\*(?:x[123]_\d+|pc[123]))*)"
NAME = re.compile(rf"^{TERM}(\+{TERM})*$")


def random_unknowns(m: Model, rng):
    """Random numbers for every unknown (any numbers: Θ entries are polynomials)."""
    A = rng.normal(size=(2, 3))
    R_c = rng.normal(size=(3, 3))
    p_c = rng.normal(size=3)
    x_p = rng.normal(size=(3, m.n_points))
    vals = {}
    for sym, v in zip(m.x.A_bar, A.ravel(), strict=False):
        vals[sym] = v
    for sym, v in zip(m.x.R_c, R_c.ravel(), strict=False):
        vals[sym] = v
    for sym, v in zip(m.x.p_c, p_c, strict=False):
        vals[sym] = v
    for i, pt in enumerate(m.x.points):
        for k in range(3):
            vals[pt[k]] = x_p[k, i]
    return vals, {"M": A @ R_c, "c": R_c[2], "p_c": p_c, "x_p": x_p}


def name_value(name: str, num: dict) -> float:
    """What a Θ name says, computed from Ā, R_c, p_c, x_p directly."""
    total = 0.0
    for term in name.split("+"):
        factors = term.split("*")
        cam = factors[0]
        if cam.startswith("m"):
            val = num["M"][int(cam[1]) - 1, int(cam[2]) - 1]
        else:
            val = num["c"][int(cam[1]) - 1]
        for g in factors[1:]:
            if g.startswith("pc"):
                val *= num["p_c"][int(g[2]) - 1]
            else:
                k, i = g[1:].split("_")
                val *= num["x_p"][int(k) - 1, int(i) - 1]
        total += val
    return total


def expr_value(expr, vals) -> float:
    return float(se.sympify(expr).subs(vals))


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_sizes(models, name):
    m = models[name]
    par = m.param
    assert m.p == 120
    common = [e for e in par.entries if e.point is None]
    assert len(common) == 12
    for i in range(N_POINTS):
        assert len([e for e in par.entries if e.point == i]) == 27
        assert len(par.theta1[i]) == 26            # r1
        assert len(par.theta2[i]) == 13            # r2
        assert (par.W1(i).rows, par.W1(i).cols) == (2, 26)
        assert (par.W2(i).rows, par.W2(i).cols) == (1, 13)
        # the common entries are shared by every point's Θ1i/Θ2i
        common_idx = {j for j, e in enumerate(par.entries) if e.point is None}
        assert common_idx <= set(par.theta1[i]) | set(par.theta2[i])
    assert (m.W3.rows, m.W3.cols) == (8, 120)
    assert (m.Wbar.rows, m.Wbar.cols) == (8, 120)


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_row_nonzeros(models, name):
    m = models[name]
    for r in range(2 * N_POINTS):
        assert sum(1 for j in range(m.p) if m.Wbar[r, j] != 0) == 26, f"W̄ row {r + 1}"
        assert sum(1 for j in range(m.p) if m.W3[r, j] != 0) == 24, f"W3 row {r + 1}"


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_W3_zero_columns_are_offset_inner_products(models, name):
    """Erratum 6: W3 uses 117 of the 120 entries; the three unused ones are m1·p_c, m2·p_c, c·p_c."""
    m = models[name]
    par = m.param
    zero = [j for j in range(m.p) if all(m.W3[r, j] == 0 for r in range(2 * N_POINTS))]
    assert len(zero) == 3
    vals, num = random_unknowns(m, np.random.default_rng(3))
    expected = sorted([num["M"][0] @ num["p_c"], num["M"][1] @ num["p_c"], num["c"] @ num["p_c"]])
    got = sorted(expr_value(par.entries[j].expr, vals) for j in zero)
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    for j in zero:
        assert par.entries[j].point is None            # shared by all points
        assert par.entries[j].coeff_kind == "constant"  # a constant column, gone after d/dt


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_names_unique_and_readable(models, name):
    names = models[name].param.names
    assert len(set(names)) == len(names)
    bad = [n for n in names if not NAME.match(n)]
    assert not bad, f"unreadable Θ names: {bad}"
    assert "m11*pc1+m12*pc2+m13*pc3" in names
    if name == "camera_in_hand":
        assert "m12*x3_2" in names


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_names_evaluate_to_their_meaning(models, name):
    m = models[name]
    rng = np.random.default_rng(7)
    for _ in range(2):
        vals, num = random_unknowns(m, rng)
        for e in m.param.entries:
            want = name_value(e.name, num)
            got = expr_value(e.expr, vals)
            assert got == pytest.approx(want, rel=1e-11, abs=1e-12), e.name
    # the two examples spelled out
    vals, num = random_unknowns(m, rng)
    by_name = {e.name: e for e in m.param.entries}
    if name == "camera_in_hand":
        assert expr_value(by_name["m12*x3_2"].expr, vals) == pytest.approx(
            num["M"][0, 1] * num["x_p"][2, 1], rel=1e-12)
    assert expr_value(by_name["m11*pc1+m12*pc2+m13*pc3"].expr, vals) == pytest.approx(
        num["M"][0] @ num["p_c"], rel=1e-12)


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_merged_columns_are_distinct(models, name):
    """After merging identical columns no two entries of Θ have the same coefficient column."""
    m = models[name]
    par = m.param
    cols = set()
    for j in range(m.p):
        col = tuple(str(par.N[r, j]) for r in range(2 * N_POINTS)) + \
            tuple(str(par.Zd[i, j]) for i in range(N_POINTS))
        assert col not in cols, par.entries[j].name
        cols.add(col)


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_theta_reproduces_numerators_and_depths(models, name):
    """N Θ = Ā m̄_i and Zd Θ = z_i at random unknowns and signals (eqs. 32-33)."""
    m = models[name]
    par = m.param
    rng = np.random.default_rng(11)
    vals, _ = random_unknowns(m, rng)
    vals.update({s: v for s, v in zip(list(m.s.R_r) + list(m.s.x_r), rng.normal(size=12), strict=False)})
    theta = se.DenseMatrix(m.p, 1, [se.sympify(e.expr).subs(vals) for e in par.entries])
    n = (par.N * theta).subs(vals)
    z = (par.Zd * theta).subs(vals)
    for i in range(N_POINTS):
        for a in range(2):
            assert float(n[2 * i + a]) == pytest.approx(float(m.numerators[i][a].subs(vals)), rel=1e-11)
        assert float(z[i]) == pytest.approx(float(m.z[i].subs(vals)), rel=1e-11)


# --- geometry that cannot be parameterized -------------------------------------------------

def _with_mbar(f, base=CAMERA_IN_HAND):
    return dataclasses.replace(base, name=f"{base.name}_broken", mbar=f)


def _in_hand(R_c, R_r, x_r, p_c, x_i):
    return CAMERA_IN_HAND.mbar(R_c, R_r, x_r, p_c, x_i)


@pytest.mark.parametrize("make, names", [
    (lambda R_c, R_r, x_r, p_c, x_i: _in_hand(R_c, R_r, x_r, p_c, x_i) / x_i[0], ["x1_1"]),
    (lambda R_c, R_r, x_r, p_c, x_i: _in_hand(R_c, R_r, x_r, p_c, x_i) * se.sin(p_c[0]), ["sin(pc1)"]),
    (lambda R_c, R_r, x_r, p_c, x_i: _in_hand(R_c, R_r, x_r, p_c, x_i)
     + se.DenseMatrix([0, 0, se.sqrt(p_c[1])]), ["pc2"]),
], ids=["1/x1_i", "sin(pc1)", "sqrt(pc2)"])
def test_non_polynomial_geometry_rejected(make, names):
    m = Model(_with_mbar(make), N_POINTS)
    with pytest.raises(DerivationError) as err:
        _ = m.param
    msg = str(err.value)
    assert "not polynomial" in msg
    for n in names:
        assert n in msg, msg


@pytest.mark.parametrize("make, names", [
    (lambda R_c, R_r, x_r, p_c, x_i: _in_hand(R_c, R_r, x_r, p_c, x_i)
     + se.DenseMatrix([se.sin(p_c[0] * R_r[0, 0]), 0, 0]), ["sin(", "pc1", "Rr11"]),
    (lambda R_c, R_r, x_r, p_c, x_i: _in_hand(R_c, R_r, x_r, p_c, x_i) * se.exp(x_i[0] * x_r[1]),
     ["exp(", "x1_1", "xr2"]),
], ids=["sin(pc1*Rr11)", "exp(x1_i*xr2)"])
def test_non_separable_geometry_rejected(make, names):
    m = Model(_with_mbar(make), N_POINTS)
    with pytest.raises(DerivationError) as err:
        _ = m.param
    msg = str(err.value)
    assert "cannot be separated" in msg
    for n in names:
        assert n in msg, msg


def test_fixed_camera_non_separable_rejected():
    bad = _with_mbar(lambda R_c, R_r, x_r, p_c, x_i: FIXED_CAMERA.mbar(R_c, R_r, x_r, p_c, x_i)
                     * se.cos(p_c[2] * x_r[0]), FIXED_CAMERA)
    with pytest.raises(DerivationError, match="cannot be separated"):
        _ = Model(bad, N_POINTS).param
