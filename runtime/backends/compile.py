"""Compiling the generated C into a shared library in a per-user cache keyed by content hash
(as acados does): rebuilt only when the sources, the compiler or the flags change."""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from vsgen.runtime.backends.base import BackendError

CFLAGS = ["-std=c99", "-O3", "-march=native", "-fPIC", "-shared", "-Wall", "-Wextra", "-Wpedantic",
          "-Wno-unused-parameter"]


def cache_dir() -> Path:
    root = os.environ.get("VSGEN_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "vsgen")
    return Path(root)


def compiler() -> str:
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise BackendError(f"no C compiler found (looked for '{cc}'; set CC): "
                           f"use backend='casadi' (`--backend casadi`), which needs none")
    return cc


def library(sources: list[Path], include: Path, name: str, flags: list[str] | None = None) -> Path:
    """The compiled library for ``sources``, from the cache or freshly built.

    The cache name joins a hash of the sources and flags with a hash of the compiler's version;
    without a compiler, a library already built from the same sources and flags is used."""
    flags = flags or CFLAGS
    h = hashlib.sha256()
    h.update(" ".join(flags).encode())
    for src in sorted(sources + list(include.glob("*.h"))):
        h.update(src.name.encode())
        h.update(src.read_bytes())
    src_key = h.hexdigest()[:16]
    try:
        cc = compiler()
    except BackendError:
        built = sorted(cache_dir().glob(f"{name}-{src_key}-*.so"), key=lambda p: p.stat().st_mtime)
        if built:
            return built[-1]
        raise
    try:
        version = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout
    except OSError as exc:
        raise BackendError(f"cannot run the C compiler '{cc}': {exc}; use backend='casadi'") from None
    cc_key = hashlib.sha256(version.encode()).hexdigest()[:8]
    target = cache_dir() / f"{name}-{src_key}-{cc_key}.so"
    if target.exists():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=target.parent)
    os.close(fd)
    cmd = [cc, *flags, f"-I{include}", *map(str, sources), "-o", tmp, "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        os.unlink(tmp)
        raise BackendError(f"compiling {name} failed ({' '.join(cmd)}):\n{proc.stderr[-4000:]}")
    os.replace(tmp, target)
    return target
