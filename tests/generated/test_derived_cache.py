"""N ≠ 4 from one command: `vsgen simulate` of a 5-point and a 6-point scenario derives the code
once into the user cache (a subprocess, with a progress line), reuses it on the next run, and
two concurrent first runs both succeed."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.integration
NOTE = "deriving it once"


def _toml(tmp: Path, n_points: int) -> Path:
    """S1 with extra points inside its square, slightly out of its plane, and a short horizon."""
    text = subprocess.run([sys.executable, "-m", "vsgen", "scenario", "S1"], check=True,
                          capture_output=True, text=True).stdout
    block = re.search(r"x_p = \[\n(.*?)\n\]", text, re.S)
    assert block is not None
    rows = np.array([[float(v) for v in line.strip().strip(",").strip("[]").split(",")]
                     for line in block.group(1).splitlines()])
    centre = rows.mean(axis=0)
    extra = [centre + 0.4 * (rows[k] - centre) + [0.0, 0.0, 0.01 * (k + 1)]
             for k in range(n_points - 4)]
    body = ",\n".join(f"    [{', '.join(repr(float(v)) for v in r)}]" for r in [*rows, *extra])
    text = text.replace(block.group(0), f"x_p = [\n{body},\n]")
    text = text.replace('name = "S1"', f'name = "S1_{n_points}points"').replace("T = 10.0", "T = 0.05")
    path = tmp / f"case{n_points}.toml"
    path.write_text(text)
    return path


def _simulate(case: Path, out: Path, cache: Path) -> subprocess.Popen[str]:
    env = {**os.environ, "VSGEN_CACHE": str(cache)}
    return subprocess.Popen([sys.executable, "-m", "vsgen", "simulate", str(case), "--out",
                             str(out), "--no-figures", "--quiet"], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _derived(cache: Path) -> list[Path]:
    return sorted(p for p in (cache / "derived").iterdir() if p.is_dir() and not p.name.startswith("."))


def test_five_points_one_command_then_the_cache_is_reused(tmp_path):
    case, cache = _toml(tmp_path, 5), tmp_path / "cache"
    first = _simulate(case, tmp_path / "run1", cache)
    out, err = first.communicate(timeout=900)
    assert first.returncode == 0, err
    assert NOTE in err and len([ln for ln in err.splitlines() if NOTE in ln]) == 1
    (entry,) = _derived(cache)
    assert entry.name.startswith("N5-n6-")
    stamp = (entry / "manifest.json").stat().st_mtime_ns
    second = _simulate(case, tmp_path / "run2", cache)
    out2, err2 = second.communicate(timeout=900)
    assert second.returncode == 0, err2
    assert NOTE not in err2                                   # no derivation the second time
    assert _derived(cache) == [entry] and (entry / "manifest.json").stat().st_mtime_ns == stamp
    assert (tmp_path / "run2" / "summary.json").is_file()


def test_six_points_two_concurrent_first_runs_both_succeed(tmp_path):
    case, cache = _toml(tmp_path, 6), tmp_path / "cache"
    runs = [_simulate(case, tmp_path / f"run{k}", cache) for k in range(2)]
    results = [r.communicate(timeout=900) for r in runs]
    for r, (_, err) in zip(runs, results, strict=False):
        assert r.returncode == 0, err
    assert sum(NOTE in err for _, err in results) == 1        # derived once, the other waited
    (entry,) = _derived(cache)
    assert entry.name.startswith("N6-n6-")
    assert not [p for p in (cache / "derived").iterdir() if p.name.startswith(".")]  # no leftovers


def test_generated_option_uses_the_named_tree_and_checks_its_size(tmp_path, derived_tree):
    case, cache = _toml(tmp_path, 5), tmp_path / "cache"
    tree = derived_tree(points=5)
    env = {**os.environ, "VSGEN_CACHE": str(cache)}
    ok = subprocess.run([sys.executable, "-m", "vsgen", "simulate", str(case), "--generated",
                         str(tree), "--out", str(tmp_path / "run"), "--no-figures", "--quiet"],
                        env=env, capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert NOTE not in ok.stderr and not (cache / "derived").exists()
    bad = subprocess.run([sys.executable, "-m", "vsgen", "simulate", "S1", "--generated", str(tree),
                          "--out", str(tmp_path / "run_s1"), "--no-figures", "--quiet"],
                         env=env, capture_output=True, text=True)
    assert bad.returncode != 0 and "5 points and 6 joints, the scenario needs 4 and 6" in bad.stderr


def test_derive_without_out_fills_the_cache(tmp_path):
    env = {**os.environ, "VSGEN_CACHE": str(tmp_path / "cache")}
    proc = subprocess.run([sys.executable, "-m", "vsgen", "derive", "--points", "5"], env=env,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    (entry,) = _derived(tmp_path / "cache")
    assert entry.name.startswith("N5-n6-") and (entry / "manifest.json").is_file()
    assert str(entry) in proc.stdout
