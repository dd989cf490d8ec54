"""Run folders: complete on success, marked ``.partial`` on failure, never clobbering user data."""
from __future__ import annotations

import json
import os
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from vsgen.runtime.io import output
from vsgen.runtime.io.output import PARTIAL_MARKER, TMP_PREFIX, OutputError, RunFolder, default_out_dir


def _strict_json(p: Path) -> object:
    def bad(c: str) -> None:
        raise AssertionError(f"{p} contains {c}, not valid JSON")
    return json.loads(p.read_text(), parse_constant=bad)


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _no_temp_files(root: Path) -> None:
    left = [p for p in root.rglob("*") if p.name.startswith(TMP_PREFIX)]
    assert not left, f"temporary files left behind: {left}"


def _siblings(out: Path) -> set[str]:
    return {p.name for p in out.parent.iterdir()}


def test_success_gives_complete_folder(tmp_path: Path) -> None:
    out = tmp_path / "runs" / "S1"
    with RunFolder(out) as rf:
        assert rf.partial_path == tmp_path / "runs" / "S1.partial"
        assert rf.partial_path.is_dir() and not out.exists()
        rf.write_json("meta.json", {"b": 1, "a": [1.5, 2]})
        rf.write_npz("traj", t=np.arange(5.0), q=np.ones((5, 6)))
        rf.write_text("log.txt", "hello\n")
        fig = rf.path("figs/x.png")
        assert fig.parent.is_dir() and fig.parent.parent == rf.partial_path
    assert rf.completed and rf.location == out == rf.final_path
    assert out.is_dir() and not rf.partial_path.exists()
    assert _siblings(out) == {"S1"}
    assert not (out / PARTIAL_MARKER).exists()
    text = (out / "meta.json").read_text()
    assert text.index('"a"') < text.index('"b"') and "\n  " in text
    assert _strict_json(out / "meta.json") == {"a": [1.5, 2], "b": 1}
    with np.load(out / "traj.npz") as z:
        assert z["q"].shape == (5, 6) and np.array_equal(z["t"], np.arange(5.0))
    assert (out / "log.txt").read_text() == "hello\n"
    _no_temp_files(out)


def test_json_non_finite_and_numpy_values(tmp_path: Path) -> None:
    obj = {"nan": float("nan"), "inf": np.inf, "minf": -np.inf, "arr": np.array([1.0, np.nan]),
           "i": np.int64(3), "b": np.bool_(True), 2: "int key", "path": tmp_path, "t": (1, 2)}
    with RunFolder(tmp_path / "o") as rf:
        p = rf.write_json("x.json", obj)
    data = _strict_json(tmp_path / "o" / p.name)
    assert data == {"nan": None, "inf": "inf", "minf": "-inf", "arr": [1.0, None], "i": 3,
                    "b": True, "2": "int key", "path": str(tmp_path), "t": [1, 2]}


def test_json_unserialisable_is_refused_without_leftovers(tmp_path: Path) -> None:
    with RunFolder(tmp_path / "o") as rf:
        with pytest.raises(OutputError, match="x.json"):
            rf.write_json("x.json", {"f": object()})
        assert not (rf.partial_path / "x.json").exists()
    _no_temp_files(tmp_path)


@pytest.mark.parametrize("exc_type", [RuntimeError, KeyboardInterrupt])
def test_interrupted_run_keeps_marked_partial(tmp_path: Path, exc_type: type[BaseException]) -> None:
    out = tmp_path / "S1"
    with pytest.raises(exc_type, match="boom at step 42"):
        with RunFolder(out) as rf:
            rf.write_json("config.json", {"dt": 0.01})
            rf.write_npz("traj.npz", t=np.linspace(0, 1, 100))
            raise exc_type("boom at step 42")
    assert not out.exists() and not rf.completed
    assert rf.location == rf.partial_path == tmp_path / "S1.partial"
    marker = (rf.partial_path / PARTIAL_MARKER).read_text()
    assert exc_type.__name__ in marker and "boom at step 42" in marker
    assert "reason:" in marker and "time:" in marker
    assert _strict_json(rf.partial_path / "config.json") == {"dt": 0.01}
    with np.load(rf.partial_path / "traj.npz") as z:
        assert z["t"].shape == (100,)
    _no_temp_files(tmp_path)
    assert _siblings(out) == {"S1.partial"}


def test_crash_while_writing_a_file_leaves_no_torn_file(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    def torn(fh, **arrays):
        fh.write(b"PK\x03\x04 half a zip")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        with RunFolder(tmp_path / "o") as rf:
            rf.write_text("ok.txt", "complete")
            monkeypatch.setattr(output.np, "savez", torn)
            rf.write_npz("traj.npz", t=np.zeros(3))
    part = tmp_path / "o.partial"
    assert sorted(p.name for p in part.iterdir()) == [PARTIAL_MARKER, "ok.txt"]
    assert (part / "ok.txt").read_text() == "complete"


def test_replacing_a_file_is_atomic(tmp_path: Path) -> None:
    with RunFolder(tmp_path / "o") as rf:
        rf.write_text("a.txt", "first")
        inode = os.stat(rf.partial_path / "a.txt").st_ino
        rf.write_text("a.txt", "second")
        assert (rf.partial_path / "a.txt").read_text() == "second"
        assert os.stat(rf.partial_path / "a.txt").st_ino != inode


def test_mark_partial_keeps_partial_without_raising(tmp_path: Path) -> None:
    with RunFolder(tmp_path / "o") as rf:
        rf.write_text("a.txt", "x")
        rf.mark_partial("simulation stopped early at t=3.2")
    assert not (tmp_path / "o").exists() and not rf.completed
    marker = (tmp_path / "o.partial" / PARTIAL_MARKER).read_text()
    assert "simulation stopped early at t=3.2" in marker


def _user_folder(path: Path) -> dict[str, bytes]:
    (path / "sub").mkdir(parents=True)
    (path / "notes.txt").write_text("precious")
    (path / "sub" / "data.bin").write_bytes(b"\x00\x01")
    return _tree(path)


def test_existing_nonempty_folder_is_refused_and_untouched(tmp_path: Path) -> None:
    out = tmp_path / "S1"
    before = _user_folder(out)
    with pytest.raises(OutputError, match="not empty") as info:
        RunFolder(out)
    assert isinstance(info.value, ValueError) and str(out) in str(info.value)
    assert _tree(out) == before
    assert _siblings(out) == {"S1"}


def test_existing_file_is_refused_even_with_force(tmp_path: Path) -> None:
    out = tmp_path / "S1"
    out.write_text("not a folder")
    for force in (False, True):
        with pytest.raises(OutputError, match="not a folder"):
            RunFolder(out, force=force)
    assert out.read_text() == "not a folder"


def test_existing_empty_folder_is_used(tmp_path: Path) -> None:
    out = tmp_path / "S1"
    out.mkdir()
    with RunFolder(out) as rf:
        rf.write_text("a.txt", "x")
    assert (out / "a.txt").read_text() == "x"


def test_force_replaces_only_on_success(tmp_path: Path) -> None:
    out = tmp_path / "S1"
    before = _user_folder(out)
    with pytest.raises(RuntimeError):
        with RunFolder(out, force=True) as rf:
            rf.write_text("new.txt", "new")
            raise RuntimeError("diverged")
    assert _tree(out) == before
    assert (tmp_path / "S1.partial" / PARTIAL_MARKER).is_file()

    with RunFolder(out, force=True) as rf:
        rf.write_text("new.txt", "new")
    assert _tree(out) == {"new.txt": b"new"}
    assert _siblings(out) == {"S1"}


def test_stale_partial_refused_unless_force(tmp_path: Path) -> None:
    out = tmp_path / "S1"
    with pytest.raises(KeyboardInterrupt):
        with RunFolder(out) as rf:
            rf.write_text("old.txt", "old")
            raise KeyboardInterrupt
    with pytest.raises(OutputError, match="earlier run"):
        RunFolder(out)
    assert (tmp_path / "S1.partial" / "old.txt").read_text() == "old"
    with RunFolder(out, force=True) as rf:
        assert sorted(p.name for p in rf.partial_path.iterdir()) == [PARTIAL_MARKER]
        rf.write_text("new.txt", "new")
    assert _tree(out) == {"new.txt": b"new"}
    assert _siblings(out) == {"S1"}


def test_folder_appearing_during_run_is_not_clobbered(tmp_path: Path) -> None:
    out = tmp_path / "S1"
    with pytest.raises(OutputError, match="appeared"):
        with RunFolder(out) as rf:
            rf.write_text("a.txt", "x")
            before = _user_folder(out)
    assert _tree(out) == before
    assert (rf.partial_path / "a.txt").read_text() == "x"
    assert (rf.partial_path / PARTIAL_MARKER).is_file()


def test_bad_names_and_closed_folder(tmp_path: Path) -> None:
    rf = RunFolder(tmp_path / "o")
    with pytest.raises(OutputError, match="not open"):
        rf.write_text("a.txt", "x")
    with rf:
        for bad in ("../escape.txt", "/abs.txt", "a/../b.txt", PARTIAL_MARKER, TMP_PREFIX + "x"):
            with pytest.raises(OutputError):
                rf.write_text(bad, "x")
    assert not (tmp_path / "escape.txt").exists()
    with pytest.raises(OutputError, match="not open"):
        rf.path("late.png")
    with pytest.raises(OutputError):
        rf.__enter__()


def test_default_out_dir_is_always_new(tmp_path: Path) -> None:
    now = datetime(2026, 12, 14, 15, 30, 12)
    root = tmp_path / "runs"
    first = default_out_dir("S1", root=root, now=now)
    assert first == root / "S1-20261214-153012" and not first.exists()
    first.mkdir(parents=True)
    second = default_out_dir("S1", root=root, now=now)
    assert second == root / "S1-20261214-153012-2"
    Path(str(second) + ".partial").mkdir()
    assert default_out_dir("S1", root=root, now=now) == root / "S1-20261214-153012-3"
    weird = default_out_dir("../my scenario/x", root=root, now=now)
    assert weird.parent == root and "/" not in weird.name and ".." not in weird.name
    assert default_out_dir("S1", root=root).parent == root
