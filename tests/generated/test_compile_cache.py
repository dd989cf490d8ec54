"""The compile cache: verified entries (sha256 sidecar), corrupt ones rebuilt with a note,
concurrent builds of one library, a key that follows the CPU and the compiler. A tiny C
source keeps these fast."""
from __future__ import annotations

import ctypes as ct
import multiprocessing as mp
import os
import subprocess
import sys
from pathlib import Path

import pytest

from vsgen.runtime.backends import compile as compile_mod

SOURCE = "double vsgen_cache_probe(double x) { return 2.0 * x + 1.0; }\n"


def _source(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    src = folder / "probe.c"
    src.write_text(SOURCE)
    return src


def _load(path: Path) -> float:
    lib = ct.CDLL(str(path))
    lib.vsgen_cache_probe.restype = ct.c_double
    return lib.vsgen_cache_probe(ct.c_double(3.0))


def test_entry_has_a_verified_sidecar(tmp_path, monkeypatch):
    monkeypatch.setenv("VSGEN_CACHE", str(tmp_path / "cache"))
    src = _source(tmp_path / "src")
    lib = compile_mod.build([src], src.parent, "probe")
    assert lib.path.with_name(lib.path.name + ".sha256").read_text().strip() == lib.sha256
    assert compile_mod.file_sha256(lib.path) == lib.sha256
    assert _load(lib.path) == 7.0
    assert compile_mod.build([src], src.parent, "probe").path == lib.path     # reused


def test_truncated_entry_is_detected_removed_and_rebuilt(tmp_path, monkeypatch, capfd):
    monkeypatch.setenv("VSGEN_CACHE", str(tmp_path / "cache"))
    src = _source(tmp_path / "src")
    first = compile_mod.build([src], src.parent, "probe")
    size = first.path.stat().st_size
    with open(first.path, "r+b") as f:
        f.truncate(size // 3)
    capfd.readouterr()
    again = compile_mod.build([src], src.parent, "probe")
    err = capfd.readouterr().err
    assert "corrupt" in err and str(first.path) in err and len(err.strip().splitlines()) == 1
    assert again.path == first.path and again.path.stat().st_size == size
    assert _load(again.path) == 7.0


def test_missing_sidecar_counts_as_corrupt(tmp_path, monkeypatch, capfd):
    monkeypatch.setenv("VSGEN_CACHE", str(tmp_path / "cache"))
    src = _source(tmp_path / "src")
    first = compile_mod.build([src], src.parent, "probe")
    first.path.with_name(first.path.name + ".sha256").unlink()
    capfd.readouterr()
    compile_mod.build([src], src.parent, "probe")
    assert "corrupt" in capfd.readouterr().err


def _build_and_load(args: tuple[str, str]) -> float:
    cache, src = args
    os.environ["VSGEN_CACHE"] = cache
    lib = compile_mod.build([Path(src)], Path(src).parent, "probe")
    return _load(lib.path)


@pytest.mark.integration   # four processes compiling at once
def test_concurrent_builds_of_one_library_all_succeed(tmp_path):
    src = _source(tmp_path / "src")
    cache = str(tmp_path / "cache")
    with mp.get_context("spawn").Pool(4) as pool:
        results = pool.map(_build_and_load, [(cache, str(src))] * 4)
    assert results == [7.0] * 4
    libs = list(Path(cache).glob("*.so"))
    assert len(libs) == 1 and not list(Path(cache).glob("*.tmp"))


def test_key_follows_cpu_and_compiler(tmp_path, monkeypatch):
    monkeypatch.setenv("VSGEN_CACHE", str(tmp_path / "cache"))
    src = _source(tmp_path / "src")
    here = compile_mod.build([src], src.parent, "probe").path
    monkeypatch.setattr(compile_mod, "cpu_signature", lambda: "model name=another CPU\nflags=sse2")
    other_cpu = compile_mod.build([src], src.parent, "probe").path
    assert other_cpu != here
    monkeypatch.undo()
    monkeypatch.setenv("VSGEN_CACHE", str(tmp_path / "cache"))
    real_run = compile_mod.subprocess.run

    def other_version(cmd, *a, **k):
        out = real_run(cmd, *a, **k)
        if cmd[-1] == "--version":
            out.stdout = "cc (another build) 99.0\n"
        return out
    monkeypatch.setattr(compile_mod.subprocess, "run", other_version)
    assert compile_mod.build([src], src.parent, "probe").path not in (here, other_cpu)


def test_cpu_signature_names_the_model_and_flags():
    sig = compile_mod.cpu_signature()
    assert "machine=" in sig
    if Path("/proc/cpuinfo").exists() and "flags" in Path("/proc/cpuinfo").read_text():
        assert "flags=" in sig and "model name=" in sig


LOAD_AND_STEP = """
import numpy as np
from vsgen.runtime import scenario as sc
from vsgen.runtime.backends import load_backend
be = load_backend("fixed_camera", "c")
s = sc.load("S2")
loop = be.closed_loop(s.A_bar, s.R_c, s.p_c, s.x_p, s.dh, s.p_d, 1e-4, 11.0, 0.05, 1.0)
st = loop.initial_state(s.q0, be.theta(s.A_bar, s.R_c, s.p_c, s.x_p), 1e-6 * np.eye(be.n_params))
loop.step(st, 1e-3)
print(be.library_path)
"""


@pytest.mark.integration
def test_truncated_kernel_library_rebuilds_for_the_backend(tmp_path):
    """Each load in its own process, as in real use (a process that already mapped the library
    is not what the cache protects against)."""
    env = {**os.environ, "VSGEN_CACHE": str(tmp_path / "cache")}
    first = subprocess.run([sys.executable, "-c", LOAD_AND_STEP], env=env, capture_output=True,
                           text=True, check=True)
    path = Path(first.stdout.strip().splitlines()[-1])
    with open(path, "r+b") as f:
        f.truncate(4096)
    again = subprocess.run([sys.executable, "-c", LOAD_AND_STEP], env=env, capture_output=True,
                           text=True)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "corrupt" in again.stderr and str(path) in again.stderr
    assert compile_mod.file_sha256(path) == path.with_name(path.name + ".sha256").read_text().strip()


def test_sources_compile_separately_and_link_into_one_library(tmp_path, monkeypatch):
    """Several sources: one object each (in parallel), one link; the library calls across them."""
    monkeypatch.setenv("VSGEN_CACHE", str(tmp_path / "cache"))
    src = _source(tmp_path / "src")
    caller = src.with_name("caller.c")
    caller.write_text("double vsgen_cache_probe(double x);\n"
                      "double vsgen_cache_twice(double x) { return vsgen_cache_probe(x) * 2.0; }\n")
    lib = compile_mod.build([src, caller], src.parent, "probe2")
    handle = ct.CDLL(str(lib.path))
    handle.vsgen_cache_twice.restype = ct.c_double
    assert handle.vsgen_cache_twice(ct.c_double(3.0)) == 14.0
    assert sorted(p.name for p in lib.path.parent.iterdir()
                  if not p.name.endswith((".lock", ".sha256"))) == [lib.path.name]


def test_a_failing_source_is_named_and_leaves_no_library_or_objects(tmp_path, monkeypatch):
    monkeypatch.setenv("VSGEN_CACHE", str(tmp_path / "cache"))
    src = _source(tmp_path / "src")
    broken = src.with_name("broken.c")
    broken.write_text("double vsgen_cache_broken(double x) { return x +; }\n")
    with pytest.raises(compile_mod.BackendError) as err:
        compile_mod.build([src, broken], src.parent, "probe3")
    msg = str(err.value)
    assert "compiling broken.c" in msg and "error" in msg, msg
    left = [p.name for p in (tmp_path / "cache").iterdir() if not p.name.endswith(".lock")]
    assert left == [], f"the failed build left {left}"
