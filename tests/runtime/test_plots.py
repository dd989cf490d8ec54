"""Figures of a run: every PNG written and readable, optional data skipped, image v axis down."""
from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import matplotlib.pyplot as plt
import numpy as np
import pytest

from vsgen.runtime.io import plots
from vsgen.runtime.io.plots import (
    MAX_POINTS,
    compare_figure,
    image_plane_axes,
    rms_pixel_error,
    write_figures,
)

N = 4
W, H = 640.0, 480.0
P_D = np.array([220.0, 140.0, 420.0, 140.0, 420.0, 340.0, 220.0, 340.0])
P_0 = np.array([80.0, 60.0, 300.0, 90.0, 260.0, 300.0, 40.0, 250.0])
ALL = {"image_plane.png", "errors.png", "feature_errors.png", "depths.png", "joint_rates.png",
       "lyapunov.png"}


def synthetic(T: int = 600, t_end: float = 6.0) -> dict[str, np.ndarray]:
    t = np.linspace(0.0, t_end, T)
    decay = np.exp(-1.2 * t)[:, None]
    p = P_D + (P_0 - P_D) * decay
    p_hat = p + 25.0 * np.exp(-0.8 * t)[:, None] * np.cos(np.arange(2 * N))[None, :]
    z = 1.0 + 0.5 * decay * np.linspace(0.8, 1.2, N)[None, :]
    z_hat = z + 0.4 * np.exp(-0.7 * t)[:, None]
    e = p - P_D
    u = -0.3 * decay * np.linspace(-1, 1, 6)[None, :]
    V = 0.5 * np.sum(e**2, axis=1) + 10.0 * np.exp(-1.4 * t)
    q = np.cumsum(u, axis=0) * (t[1] - t[0])
    return {"t": t, "q": q, "u": u, "p": p, "e": e, "p_hat": p_hat, "z": z, "z_hat": z_hat, "V": V}


INFO = {"p_d": P_D, "width": W, "height": H, "title": "S1 adaptive",
        "events": [{"time": 1.5, "kind": "occlusion"}, {"time": 3.0, "kind": "gain change"},
                   {"time": 3.5, "kind": "occlusion"}]}


def _check_png(p: Path) -> None:
    assert p.is_file() and p.stat().st_size > 5000, p
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = mpimg.imread(p)
    h, w = img.shape[:2]
    assert 300 <= w <= 2500 and 250 <= h <= 2000, (p.name, img.shape)
    assert img[..., :3].std() > 0.01, f"{p.name} looks blank"


@pytest.mark.integration
def test_all_figures_written_and_readable(tmp_path: Path) -> None:
    paths = write_figures(synthetic(), INFO, tmp_path / "figs")
    assert {p.name for p in paths} == ALL
    assert all(p.parent == tmp_path / "figs" for p in paths)
    for p in paths:
        _check_png(p)
    assert sorted(q.name for q in (tmp_path / "figs").iterdir()) == sorted(ALL)
    assert plt.get_fignums() == []


@pytest.mark.integration
def test_missing_optional_keys_are_skipped(tmp_path: Path) -> None:
    traj = {k: v for k, v in synthetic().items() if k not in ("p_hat", "z_hat", "V")}
    info = {k: v for k, v in INFO.items() if k != "events"}
    paths = write_figures(traj, info, tmp_path)
    assert {p.name for p in paths} == ALL - {"lyapunov.png"}
    for p in paths:
        _check_png(p)
    ax = image_plane_axes(traj, info)
    try:
        assert not any(ln.get_linestyle() == "--" for ln in ax.lines)
    finally:
        plt.close(ax.figure)


def test_minimal_trajectory_without_pixels(tmp_path: Path) -> None:
    tr = synthetic()
    paths = write_figures({"t": tr["t"], "e": tr["e"], "u": tr["u"]}, {"title": "x"}, tmp_path)
    assert {p.name for p in paths} == {"errors.png", "feature_errors.png", "joint_rates.png"}


def test_image_plane_axes_v_down_equal_aspect() -> None:
    ax = image_plane_axes(synthetic(), INFO)
    try:
        assert ax.yaxis_inverted() and not ax.xaxis_inverted()
        y0, y1 = ax.get_ylim()
        assert y0 >= H and y1 <= 0.0
        x0, x1 = ax.get_xlim()
        assert x0 <= 0.0 and x1 >= W
        assert ax.get_aspect() == 1.0
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert [f"point {i}" for i in range(1, N + 1)] == labels[:N]
        solid = [ln for ln in ax.lines if ln.get_linestyle() == "-"]
        dashed = [ln for ln in ax.lines if ln.get_linestyle() == "--"]
        assert len(solid) == N and len(dashed) == N
        u, v = solid[0].get_data()
        assert np.allclose([u[0], v[0]], P_0[:2]) and np.allclose([u[-1], v[-1]], P_D[:2], atol=1.0)
    finally:
        plt.close(ax.figure)


def test_image_plane_keeps_focus_when_diverging() -> None:
    tr = synthetic()
    tr["p"] = tr["p"].copy()
    tr["p"][-50:] = 1e7
    tr["p"][-10:] = np.nan
    ax = image_plane_axes(tr, INFO)
    try:
        x0, x1 = ax.get_xlim()
        assert x1 - x0 < 3 * W and ax.yaxis_inverted()
    finally:
        plt.close(ax.figure)


@pytest.mark.integration
def test_long_run_is_decimated_and_fast(tmp_path: Path) -> None:
    tr = synthetic(T=12_000, t_end=60.0)
    ax = image_plane_axes(tr, INFO)
    try:
        assert max(len(ln.get_xdata()) for ln in ax.lines) <= MAX_POINTS
    finally:
        plt.close(ax.figure)
    paths = write_figures(tr, INFO, tmp_path)
    assert {p.name for p in paths} == ALL


def test_decimate_keeps_ends() -> None:
    idx = plots.decimate_indices(10_001, 4000)
    assert idx[0] == 0 and idx[-1] == 10_000 and len(idx) <= 4000 and np.all(np.diff(idx) > 0)
    assert np.array_equal(plots.decimate_indices(7), np.arange(7))


def test_rms_pixel_error() -> None:
    e = np.array([[3.0, 4.0, 0.0, 0.0], [1.0, 1.0, 1.0, 1.0]])
    assert np.allclose(rms_pixel_error(e), [np.sqrt(25 / 2), np.sqrt(2.0)])


@pytest.mark.integration
def test_errors_axis_is_log_with_thresholds(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    seen = {}
    real_save = plots.save

    def spy(fig, path):
        seen[path.name] = fig.axes[0]
        return real_save(fig, path)

    monkeypatch.setattr(plots, "save", spy)
    write_figures(synthetic(), INFO, tmp_path)
    ax = seen["errors.png"]
    assert ax.get_yscale() == "log"
    ys = sorted(ln.get_ydata()[0] for ln in ax.lines if len(ln.get_ydata()) == 2)
    assert ys == [0.5, 1.0]
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "occlusion" in texts and "gain change" in texts and texts.count("occlusion") == 1
    assert seen["lyapunov.png"].get_yscale() == "log"
    assert len(seen["joint_rates.png"].lines) == 6 + 1


def test_bad_shapes_raise(tmp_path: Path) -> None:
    tr = synthetic()
    tr["z"] = tr["z"][:, :3]
    with pytest.raises(ValueError, match="'z'"):
        write_figures(tr, INFO, tmp_path)
    with pytest.raises(ValueError, match="'t'"):
        write_figures({"p": synthetic()["p"]}, INFO, tmp_path)
    assert plt.get_fignums() == []


def test_compare_figure(tmp_path: Path) -> None:
    a = synthetic()
    b = dict(a, e=a["e"] * np.exp(0.5 * a["t"])[:, None] * 0.2)
    out = compare_figure({"adaptive": a, "IBVS true depth": b}, tmp_path / "cmp" / "c.png", "S1")
    assert out == tmp_path / "cmp" / "c.png"
    _check_png(out)
    with pytest.raises(ValueError, match="'bad'"):
        compare_figure({"bad": {"t": a["t"]}}, tmp_path / "x.png", "S1")
    assert not (tmp_path / "x.png").exists() and plt.get_fignums() == []


# ---------------------------------------------------------------- new figures
def _figs(traj, info=INFO, scenario=None):
    return plots.build_figures(traj, info, scenario)


def test_feature_errors_show_every_coordinate() -> None:
    tr = synthetic()
    fig = _figs(tr)["feature_errors"]
    top, bottom = fig.axes
    for ax, col in ((top, 0), (bottom, 1)):
        curves = [ln for ln in ax.lines if ln.get_label().startswith("point")]
        assert len(curves) == N
        for i, ln in enumerate(curves):
            assert np.allclose(ln.get_ydata(), tr["e"][:, 2 * i + col])
    assert "[px]" in top.get_ylabel() and bottom.get_xlabel() == "t [s]"


def test_lyapunov_terms_are_drawn_apart() -> None:
    tr = synthetic()
    pixel = 0.5 * np.sum(tr["z"] * (tr["e"][:, 0::2] ** 2 + tr["e"][:, 1::2] ** 2), axis=1)
    estimate = 40.0 + 7.0 * np.exp(-2.0 * tr["t"])
    tr["V"] = pixel + estimate
    top, bottom = _figs(tr)["lyapunov"].axes
    assert np.allclose(top.lines[0].get_ydata(), pixel)
    assert np.allclose(bottom.lines[0].get_ydata(), estimate)     # V − ½eᵀZe
    assert top.get_yscale() == "log"
    assert "e^TZe" in top.lines[0].get_label() and "Gamma" in bottom.lines[0].get_label()


def test_no_lyapunov_figure_when_v_is_nan() -> None:
    tr = dict(synthetic(), V=np.full(600, np.nan))          # IBVS logs NaN
    assert "lyapunov" not in _figs(tr)


def test_image_plane_legend_names_the_quadrilaterals() -> None:
    ax = image_plane_axes(synthetic(), INFO)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "start quadrilateral" in labels and any(x.startswith("goal quadrilateral") for x in labels)


def test_importing_the_plots_picks_no_backend() -> None:
    import subprocess
    import sys
    code = ("import matplotlib; b = matplotlib.rcParams._get_backend_or_none(); "
            "import vsgen.runtime.io.plots, vsgen.api, sys; "
            "assert matplotlib.rcParams._get_backend_or_none() == b, b; "
            "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


# ---------------------------------------------------------------- run folders
NEW = {"feature_errors.png", "camera_velocity.png", "camera_path_3d.png", "conditioning.png"}


@pytest.mark.integration
@pytest.mark.parametrize("args, lyapunov", [(["S1"], True), (["S2"], True),
                                             (["S1", "--controller", "ibvs_true"], False)])
def test_simulate_writes_and_plot_redraws_every_figure(tmp_path: Path, args, lyapunov) -> None:
    import subprocess
    import sys
    run = tmp_path / "run"
    cli = [sys.executable, "-m", "vsgen"]
    done = subprocess.run([*cli, "simulate", *args, "--T", "1.0", "--out", str(run), "--quiet"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    pngs = {p.name for p in run.glob("*.png")}
    assert NEW <= pngs and ("lyapunov.png" in pngs) == lyapunov
    redrawn = tmp_path / "again"
    done = subprocess.run([*cli, "plot", str(run), "--out", str(redrawn)], capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert {p.name for p in redrawn.glob("*.png")} == pngs
    for p in redrawn.glob("*.png"):
        _check_png(p)


def test_plot_of_a_bad_folder_is_one_line_exit_2(tmp_path: Path, capsys) -> None:
    from vsgen.runtime.io.plot_cli import plot_main
    assert plot_main([str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing" in err and "Traceback" not in err
    (tmp_path / "f").mkdir()
    assert plot_main([str(tmp_path / "f")]) == 2
    assert "trajectory.npz" in capsys.readouterr().err
    assert plot_main([]) == 2
