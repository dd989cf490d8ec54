"""Finding the generated code for (N points, n joints): the package's generated/, a folder the
caller names, or the user cache, where a missing entry is derived once by running
``python -m vsgen derive`` as a subprocess (the runtime never imports the derivation).

A cache entry is written by the derivation into a temporary folder beside it and renamed into
place when complete; a lock file per entry makes concurrent first runs derive it once, the
others wait and use it.
"""
from __future__ import annotations

import fcntl
import os
import shutil
import subprocess
import sys
from pathlib import Path

from vsgen.derived import derived_dir
from vsgen.errors import BackendError

from .manifest import Manifest, generated_dir, load_manifest

__all__ = ["find_manifest", "ensure_derived"]


def _sizes(m: Manifest) -> tuple[int, int]:
    return m.n_points, m.n_joints


def find_manifest(n_points: int | None = None, n_joints: int | None = None,
                  generated: str | os.PathLike[str] | None = None) -> Manifest:
    """The manifest of the tree for ``n_points`` points and ``n_joints`` joints (None: any).

    With ``generated`` that folder is used and must match; otherwise the package's generated/
    if it matches, else the user cache, derived there first if needed."""
    if generated is not None:
        m = load_manifest(Path(generated))
        want = (n_points or m.n_points, n_joints or m.n_joints)
        if _sizes(m) != want:
            raise BackendError(f"{generated} holds code for {m.n_points} points and {m.n_joints} "
                               f"joints, the scenario needs {want[0]} and {want[1]}: derive it "
                               f"with `vsgen derive --out DIR --points {want[0]} --joints {want[1]}`")
        return m
    package = load_manifest(generated_dir())
    want = (n_points or package.n_points, n_joints or package.n_joints)
    if _sizes(package) == want:
        return package
    return load_manifest(ensure_derived(*want))


def ensure_derived(n_points: int, n_joints: int) -> Path:
    """The cache folder of the tree for (N, n), derived by a subprocess if missing."""
    target = derived_dir(n_points, n_joints)
    if (target / "manifest.json").is_file():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    with open(target.with_name(target.name + ".lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)           # one derivation; the others wait for it
        try:
            if not (target / "manifest.json").is_file():
                _derive(target, n_points, n_joints)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return target


def _derive(target: Path, n_points: int, n_joints: int) -> None:
    if target.exists():                            # a partial folder of a killed run
        shutil.rmtree(target, ignore_errors=True)
    print(f"vsgen: no generated code for {n_points} points and {n_joints} joints yet; deriving "
          f"it once into {target} ...", file=sys.stderr, flush=True)
    cmd = [sys.executable, "-m", "vsgen", "derive", "--points", str(n_points),
           "--joints", str(n_joints)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0 or not (target / "manifest.json").is_file():
        raise BackendError(f"deriving the code for {n_points} points and {n_joints} joints failed "
                           f"({' '.join(cmd)}, exit {proc.returncode}):\n"
                           f"{(proc.stderr or proc.stdout)[-2000:]}")
