"""Where the runtime finds generated code for (N, n), without deriving: the package's tree for
its own sizes, a named folder that must match, a complete cache entry; and the lookup never
loads the symbolic side."""
from __future__ import annotations

import shutil
import subprocess
import sys

import pytest

from vsgen import derived
from vsgen.errors import BackendError
from vsgen.runtime.backends import load_backend, locate
from vsgen.runtime.backends.manifest import generated_dir


def test_package_tree_for_its_own_sizes(monkeypatch):
    monkeypatch.setattr(locate, "_derive", lambda *a: pytest.fail("derived the package's sizes"))
    m = locate.find_manifest(4, 6)
    assert m.root == generated_dir() and (m.n_points, m.n_joints) == (4, 6)
    assert locate.find_manifest().root == generated_dir()


def test_named_folder_must_match_the_scenario():
    with pytest.raises(BackendError, match="4 points and 6 joints, the scenario needs 5 and 6"):
        locate.find_manifest(5, 6, generated=generated_dir())
    with pytest.raises(BackendError, match="needs 4 and 7"):
        load_backend("camera_in_hand", "numpy", n_joints=7, generated=generated_dir())


def test_a_complete_cache_entry_is_used_as_is(tmp_path, monkeypatch):
    monkeypatch.setenv("VSGEN_CACHE", str(tmp_path))
    target = derived.derived_dir(4, 7)
    assert target.parent == tmp_path / "derived" and target.name.startswith("N4-n7-")
    # a stand-in entry (the package's tree under the (4, 7) name): found, not derived again
    shutil.copytree(generated_dir(), target, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(locate, "_derive", lambda *a: pytest.fail("derived a cached entry"))
    assert locate.ensure_derived(4, 7) == target


def test_cache_key_follows_sizes_and_sources(tmp_path, monkeypatch):
    monkeypatch.setenv("VSGEN_CACHE", str(tmp_path))
    a, b = derived.derived_dir(5, 6), derived.derived_dir(5, 7)
    assert a != b and a.name.split("-")[2] == b.name.split("-")[2]
    before = derived.derive_sources_hash()
    fake = tmp_path / "derive"
    shutil.copytree(derived._derive_folder(), fake, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(derived, "_derive_folder", lambda: fake)
    assert derived.derive_sources_hash() == before
    (fake / "model.py").write_text((fake / "model.py").read_text() + "\n# changed\n")
    assert derived.derive_sources_hash() != before


def test_lookup_loads_no_symbolic_engine():
    code = ("import sys; from vsgen.runtime.backends import locate, load_backend; "
            "from vsgen import derived; derived.derived_dir(5, 7); locate.find_manifest(4, 6); "
            "load_backend('camera_in_hand', 'numpy'); "
            "bad = [m for m in ('sympy', 'symengine', 'vsgen.derive') if m in sys.modules]; "
            "print(bad); sys.exit(1 if bad else 0)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
