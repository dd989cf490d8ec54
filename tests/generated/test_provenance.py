"""Provenance: derive records the sha256 of every generated file; loading a configuration
checks them (a modified file stops with ProvenanceError naming it, unless allow_modified);
every backend reports which code ran."""
from __future__ import annotations

import hashlib
import json
import shutil

import pytest

from vsgen.errors import BackendError, ProvenanceError
from vsgen.runtime.backends import load_backend
from vsgen.runtime.backends.manifest import generated_dir, load_manifest

KEYS = {"vsgen_version", "manifest_sha256", "library_sha256", "compiler", "flags", "python",
        "numpy", "casadi", "platform", "modified_files"}


def test_manifest_lists_every_generated_file_but_itself():
    root = generated_dir()
    sums = load_manifest().data["files"]
    on_disk = {p.relative_to(root).as_posix() for p in root.rglob("*")
               if p.is_file() and "__pycache__" not in p.parts}
    assert set(sums) == on_disk - {"manifest.json"}
    for rel, digest in sums.items():
        assert hashlib.sha256((root / rel).read_bytes()).hexdigest() == digest, rel


@pytest.fixture
def tampered(tmp_path):
    tree = tmp_path / "generated"
    shutil.copytree(generated_dir(), tree, ignore=shutil.ignore_patterns("__pycache__"))
    target = tree / "fixed_camera" / "vsgen_fixed_camera_kernel.c"
    target.write_text(target.read_text() + "/* edited by hand */\n")
    return load_manifest(tree)


def test_modified_file_stops_the_load_naming_it(tampered):
    with pytest.raises(ProvenanceError, match="fixed_camera/vsgen_fixed_camera_kernel.c") as ei:
        load_backend("fixed_camera", "casadi", manifest=tampered)
    assert isinstance(ei.value, BackendError) and ei.value.exit_code == 2
    assert "--allow-modified" in str(ei.value)
    # the other configuration's files are untouched: it loads
    assert load_backend("camera_in_hand", "numpy", manifest=tampered).modified_files == []


def test_allow_modified_runs_and_records_it(tampered):
    be = load_backend("fixed_camera", "numpy", manifest=tampered, allow_modified=True)
    prov = be.provenance()
    assert set(prov) >= KEYS
    assert prov["modified_files"] == ["fixed_camera/vsgen_fixed_camera_kernel.c"]
    assert prov["library_sha256"] is None and prov["compiler"] is None
    assert prov["manifest_sha256"] == hashlib.sha256(
        (tampered.root / "manifest.json").read_bytes()).hexdigest()
    json.dumps(prov)


def test_manifest_without_sums_is_refused(tmp_path):
    tree = tmp_path / "generated"
    shutil.copytree(generated_dir(), tree, ignore=shutil.ignore_patterns("__pycache__"))
    data = json.loads((tree / "manifest.json").read_text())
    del data["files"]
    (tree / "manifest.json").write_text(json.dumps(data))
    with pytest.raises(ProvenanceError, match="no file sums"):
        load_backend("camera_in_hand", "casadi", manifest=load_manifest(tree))


def test_simulate_has_allow_modified():
    from vsgen.runtime.io.simulate_cli import _parser
    assert _parser().parse_args(["S1", "--allow-modified"]).allow_modified is True


@pytest.mark.integration
def test_c_provenance_names_the_library(tmp_path, monkeypatch):
    monkeypatch.setenv("VSGEN_CACHE", str(tmp_path / "cache"))
    be = load_backend("fixed_camera", "c")
    prov = be.provenance()
    assert set(prov) >= KEYS and prov["modified_files"] == []
    assert prov["library_sha256"] == hashlib.sha256(be.library_path.read_bytes()).hexdigest()
    assert "-march=native" in prov["flags"] and prov["compiler"]
