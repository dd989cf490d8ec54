"""`vsgen derive`: the bounded --check summary, and no writing into an installed package."""
from __future__ import annotations

import shutil

import pytest

from vsgen.derive import emit
from vsgen.runtime.backends.manifest import generated_dir


def _tree(root, files):
    for rel, data in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(data)
    return root


def test_compare_names_changed_missing_extra_with_positions(tmp_path):
    fresh = _tree(tmp_path / "fresh", {"a.casadi": b"x" * 100000, "b.c": b"1\n2\n3\n4\n",
                                       "gone.h": b"h"})
    old = _tree(tmp_path / "old", {"a.casadi": b"x" * 500 + b"y" + b"x" * 99499,
                                   "b.c": b"1\n2\nthree\n4\n", "extra.txt": b"e"})
    lines = emit.compare(old, fresh)
    text = "\n".join(lines)
    assert "changed: a.casadi (100000 bytes, fresh 100000 bytes; first difference at byte 500)" in text
    assert "changed: b.c" in text and "line 3" in text
    assert "missing: gone.h" in text and "extra: extra.txt" in text
    assert len(text) < 1000                            # never the file itself


def test_compare_is_bounded(tmp_path):
    fresh = _tree(tmp_path / "fresh", {f"f{i:03d}.c": b"a\n" for i in range(200)})
    old = _tree(tmp_path / "old", {f"f{i:03d}.c": b"b\n" for i in range(200)})
    lines = emit.compare(old, fresh)
    assert len(lines) <= emit.MAX_CHECK_LINES - 1 and lines[-1].startswith("... and ")


def test_installed_package_refuses_to_write_without_out(monkeypatch, capsys):
    monkeypatch.setattr(emit, "source_checkout", lambda: False)
    monkeypatch.setattr(emit, "generate", lambda *a, **k: pytest.fail("derive wrote anyway"))
    assert emit.main([]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and len(err.strip().splitlines()) == 1


def test_source_checkout_is_detected_here():
    assert emit.source_checkout()        # the tests run from the checkout


@pytest.mark.integration
def test_check_after_one_byte_change_in_a_casadi_file(tmp_path, capsys, monkeypatch, derived_tree):
    # --check's fresh derivation is the session's tree (derived once for every test reading it)
    monkeypatch.setattr(emit, "generate", lambda out, *a, **k: shutil.copytree(derived_tree(), out))
    tree = tmp_path / "generated"
    shutil.copytree(generated_dir(), tree, ignore=shutil.ignore_patterns("__pycache__"))
    target = tree / "camera_in_hand" / "core.casadi"
    data = bytearray(target.read_bytes())
    offset = len(data) // 2
    data[offset] = ord("0") if data[offset] != ord("0") else ord("1")
    target.write_bytes(bytes(data))
    assert emit.main(["--check", "--out", str(tree)]) == 1
    out = capsys.readouterr()
    lines = (out.out + out.err).strip().splitlines()
    assert len(lines) <= 50
    assert any("changed: camera_in_hand/core.casadi" in line and f"byte {offset}" in line
               for line in lines), lines
