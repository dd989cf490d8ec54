"""The one layout table: the kernel's blocks and the symbol -> input map.

Unit tests check the committed tree against the table; the integration tests derive with a
permuted table (every block reversed), compile it, and show the C side still agrees with the
Python side, and that a manifest whose layout no longer matches its kernel (same sizes,
different order) is refused."""
from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest

from vsgen.derive import emit, layout
from vsgen.runtime import scenario as sc
from vsgen.runtime.backends import BackendError
from vsgen.runtime.backends.c_backend import CBackend, KernelLayout
from vsgen.runtime.backends.casadi_backend import CasadiBackend
from vsgen.runtime.backends.manifest import generated_dir, load_manifest

CONFIGS = ("camera_in_hand", "fixed_camera")


def test_blocks_are_contiguous_and_named_once():
    for name, entries in layout.BLOCKS.items():
        names = [n for n, _ in entries]
        assert len(set(names)) == len(names), name
    sizes = {"P": 7, "N": 4, "NR": 8, "NJ": 6, "PP": 8, "NS": 14, "W3_NNZ": 3, "WB_NNZ": 5, "ZD_NNZ": 2,
             "CASADI_W": 11}
    for entries in layout.BLOCKS.values():
        block = layout.resolve(entries, sizes)
        ends = [int(e["offset"]) + int(e["size"]) for e in block]
        assert [int(e["offset"]) for e in block[1:]] == ends[:-1]
        assert layout.total(block) == ends[-1]


@pytest.mark.parametrize("cfg", CONFIGS)
def test_header_defines_and_manifest_come_from_the_table(cfg):
    m = load_manifest()
    kern = m.config(cfg)["kernel"]
    header = (m.root / cfg / f"vsgen_{cfg}_kernel.h").read_text()
    defines = dict(re.findall(rf"#define vsgen_{cfg}_(\w+) (\d+)\b", header))
    for block, tag in (("params", "PARAM"), ("state", "STATE"), ("small", "SMALL"), ("info", "INFO")):
        entries = kern["layout"][block]
        assert [e["name"] for e in entries] == [n for n, _ in layout.BLOCKS[block]]
        for e in entries:
            assert int(defines[f"{tag}_{e['name'].upper()}"]) == e["offset"]
        assert int(defines[f"{tag}_SIZE"]) == sum(e["size"] for e in entries)
    assert kern["n_params"] == layout.total(kern["layout"]["params"])
    assert kern["work_size"] == layout.total(kern["layout"]["work"])
    kernel_c = (m.root / cfg / f"vsgen_{cfg}_kernel.c").read_text()
    assert not re.search(r"params \+ \d|info \+ \d|\bx \+ 6\b", kernel_c), "hand-written offset"


def test_symbol_table_covers_every_model_symbol(models):
    m = models["camera_in_hand"]
    table = layout.symbol_inputs(4, m.p)
    syms = (list(m.x.all()) + list(m.s.R_r) + list(m.s.x_r) + list(m.s.nu) + list(m.s.p)
            + list(m.s.p_d) + list(m.s.p_hat) + list(m.theta_hat))
    assert {str(s) for s in syms} == set(table)
    arrays = {"R_r": np.arange(9.0).reshape(3, 3), "x_p": np.arange(12.0).reshape(3, 4)}
    vals = layout.symbol_values(["Rr23", "x3_2", "u_1"], arrays, table)
    assert list(vals) == [5.0, 9.0, 0.0]


def test_kernel_layout_packs_and_views_by_name():
    kern = {"layout": {"params": [{"name": "b", "offset": 0, "size": 2},
                                  {"name": "a", "offset": 2, "size": 1}]}}
    lay = KernelLayout(kern)
    flat = lay.pack("params", {"a": 7.0, "b": [1.0, 2.0]})
    assert list(flat) == [1.0, 2.0, 7.0]
    assert list(lay.view("params", flat, "a")) == [7.0]
    with pytest.raises(BackendError, match="'b': 3 values"):
        lay.pack("params", {"a": 7.0, "b": [1.0, 2.0, 3.0]})
    with pytest.raises(BackendError, match="layout has"):
        lay.pack("params", {"a": 7.0})


def _reversed_blocks() -> dict[str, tuple]:
    return {name: tuple(reversed(entries)) for name, entries in layout.BLOCKS.items()}


@pytest.fixture(scope="module")
def permuted_tree(tmp_path_factory):
    out = tmp_path_factory.mktemp("permuted") / "generated"
    emit.generate(out, 4, blocks=_reversed_blocks())
    return out


def _three_steps(be, s):
    th = be.theta(s.A_bar, s.R_c, s.p_c, s.x_p)
    loop = be.closed_loop(s.A_bar, s.R_c, s.p_c, s.x_p, s.dh, s.p_d, s.controller.k, 11.0,
                          s.controller.epsilon, 1.0, theta=th)
    st = loop.initial_state(s.q0, be.theta(s.A_bar_hat, s.R_c_hat, s.p_c_hat, s.x_p_hat),
                            1e-6 * np.eye(be.n_params))
    infos = []
    for _ in range(3):
        st, info = loop.step(st, 1e-3)
        infos.append({k: np.array(v, copy=True) for k, v in info.items()})
    run_state, logs = loop.run(loop.initial_state(s.q0, st.theta_hat, st.Gamma), 1e-3, 2)
    return st, infos, run_state, logs


@pytest.mark.integration
@pytest.mark.parametrize("cfg", CONFIGS)
def test_permuted_layout_c_agrees_with_python(permuted_tree, tmp_path, monkeypatch, cfg):
    monkeypatch.setenv("VSGEN_CACHE", str(tmp_path / "cache"))
    m = load_manifest(permuted_tree)
    kern = m.config(cfg)["kernel"]
    assert kern["layout"]["params"][0]["name"] == "Theta"        # really permuted
    assert kern["layout"]["state"][0]["name"] == "s"
    s = sc.load("S1" if cfg == "camera_in_hand" else "S2")
    c_state, c_info, c_run, c_logs = _three_steps(CBackend(m, cfg), s)
    py_state, py_info, py_run, py_logs = _three_steps(CasadiBackend(load_manifest(), cfg), s)
    for got, want in ((c_state.q, py_state.q), (c_state.theta_hat, py_state.theta_hat),
                      (c_state.Gamma, py_state.Gamma), (c_run.x, py_run.x)):
        assert np.max(np.abs(got - want)) <= 1e-9 * np.max(np.abs(want))
    assert c_state.v_theta == pytest.approx(py_state.v_theta, rel=1e-9)
    for a, b in zip(c_info, py_info, strict=False):
        for key in ("u", "p", "z", "p_hat", "z_hat"):
            assert np.allclose(a[key], b[key], rtol=1e-9, atol=1e-12), key
        assert a["scale"] == pytest.approx(b["scale"], rel=1e-12)
    for key in ("q", "theta_hat", "v_theta", "u", "p_hat", "z_hat", "scale"):
        assert np.allclose(c_logs[key], py_logs[key], rtol=1e-9, atol=1e-12), key


@pytest.mark.integration
def test_same_size_reordering_of_the_manifest_is_refused(tmp_path, monkeypatch):
    monkeypatch.setenv("VSGEN_CACHE", str(tmp_path / "cache"))
    tree = tmp_path / "generated"
    shutil.copytree(generated_dir(), tree, ignore=shutil.ignore_patterns("__pycache__"))
    path = tree / "manifest.json"
    data = json.loads(path.read_text())
    params = data["configurations"]["fixed_camera"]["kernel"]["layout"]["params"]
    k = next(e for e in params if e["name"] == "k")
    alpha = next(e for e in params if e["name"] == "alpha")
    k["offset"], alpha["offset"] = alpha["offset"], k["offset"]     # same sizes, swapped
    path.write_text(json.dumps(data))
    be = CBackend(load_manifest(tree), "fixed_camera")
    s = sc.load("S2")
    with pytest.raises(BackendError, match="layout"):
        be.closed_loop(s.A_bar, s.R_c, s.p_c, s.x_p, s.dh, s.p_d, 1e-4, 11.0, 0.05, 1.0)


# ---------------------------------------------------------------- the camera-rate loops' layouts
def test_sensing_defines_and_manifest_come_from_the_table():
    from vsgen.derive import sensing_layout
    from vsgen.runtime.backends.sampling import SensingLayout
    m = load_manifest()
    for cfg in CONFIGS:
        spec = m.config(cfg)
        n, nj = spec["sizes"]["N"], m.n_joints
        blocks = sensing_layout.resolve({"N": n, "NR": 2 * n, "NJ": nj})
        assert spec["sensing"]["layout"] == blocks
        header = (m.root / cfg / f"vsgen_{cfg}_sensing.h").read_text()
        defines = dict(re.findall(rf"#define vsgen_{cfg}_((?:SENS|AUX)_\w+) (\d+)\b", header))
        for tag, block in (("SENS", "sens"), ("AUX", "aux")):
            for e in blocks[block]:
                assert int(defines[f"{tag}_{e['name'].upper()}"]) == e["offset"], e
        lay = SensingLayout(spec)
        assert lay.aux["hist"] == int(defines["AUX_HIST"]) == layout.total(blocks["aux"])
        assert lay.aux["at_limit"] == lay.aux["u"] + nj
    for name in ("sensing", "law_sensing"):
        c = (m.root / "camera_in_hand" / f"vsgen_camera_in_hand_{name}.c").read_text()
        assert not re.search(r"aux\[\d|sensing\[\d", c), f"hand-written offset in {name}.c"


def test_the_sensing_layout_follows_the_number_of_joints():
    from vsgen.derive import sensing_layout
    six, seven = ({e["name"]: e["offset"] for e in sensing_layout.resolve(
        {"N": 4, "NR": 8, "NJ": nj})["aux"]} for nj in (6, 7))
    assert seven["at_limit"] - six["at_limit"] == 1 and seven["p_meas"] - six["p_meas"] == 2


@pytest.fixture(scope="module")
def sensing_permuted_tree(tmp_path_factory):
    from vsgen.derive import sensing_layout
    out = tmp_path_factory.mktemp("sensing_permuted") / "generated"
    mp = pytest.MonkeyPatch()
    mp.setattr(sensing_layout, "SENS", tuple(reversed(sensing_layout.SENS)))
    mp.setattr(sensing_layout, "AUX", tuple(reversed(sensing_layout.AUX)))
    try:
        emit.generate(out, 4)
    finally:
        mp.undo()
    return out


@pytest.mark.integration
@pytest.mark.parametrize("law", ["adaptive", "dls", "hybrid"])
def test_permuted_sensing_layout_c_agrees_with_python(sensing_permuted_tree, tmp_path,
                                                      monkeypatch, law):
    from vsgen.runtime.sim.simulation import Simulation
    monkeypatch.setenv("VSGEN_CACHE", str(tmp_path / "cache"))
    m = load_manifest(sensing_permuted_tree)
    lay = m.config("camera_in_hand")["sensing"]["layout"]
    assert lay["sens"][0]["name"] == "fov_continue" and lay["aux"][0]["name"] == "visible"
    s = sc.with_overrides(sc.load("S1_CAMERA"), {"integrator.T": 1.2,
                                                 "monitors.on_fov_exit": "continue"})
    c = Simulation(s, CBackend(m, "camera_in_hand"), law).run()
    py = Simulation(s, CasadiBackend(load_manifest(), "camera_in_hand"), law).run()
    moved = float(np.max(np.abs(py.trajectory["q"][-1] - py.trajectory["q"][0])))
    assert moved > 1e-3 and c.summary["status"] == py.summary["status"]
    np.testing.assert_array_equal(c.trajectory["p_meas"], py.trajectory["p_meas"])
    assert np.max(np.abs(c.trajectory["q"] - py.trajectory["q"])) <= 1e-9 * moved
