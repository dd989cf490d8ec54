"""Compiling the generated C into a shared library in a per-user cache keyed by content hash
(as acados does): rebuilt only when the sources, the flags, the compiler or the CPU change.

Every cache entry ``<name>-<key>.so`` has a sidecar ``<name>-<key>.so.sha256`` holding the
library's sha256; an entry is verified against it before it is used, and a corrupt or
truncated one is removed and rebuilt with a one-line note on stderr. Builds write to a
temporary name and rename; a lock file per entry lets concurrent processes share the cache.
"""
from __future__ import annotations

import fcntl
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from vsgen.errors import BackendError

CFLAGS = ["-std=c99", "-O3", "-march=native", "-fPIC", "-shared", "-Wall", "-Wextra", "-Wpedantic",
          "-Wno-unused-parameter"]
LINK_ONLY = ("-shared",)            # flags of the link, not of the objects' compilation


@dataclass(frozen=True)
class Library:
    """A verified cache entry and what built it."""

    path: Path
    sha256: str
    compiler: str
    compiler_version: str
    flags: tuple[str, ...]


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


def cpu_signature() -> str:
    """What ``-march=native`` depends on: the CPU model and its feature flags."""
    fields: dict[str, str] = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            key = key.strip()
            if key in ("vendor_id", "model name", "flags", "Features", "CPU implementer",
                       "CPU part") and key not in fields:
                fields[key] = value.strip()
    except OSError:
        pass
    fields["machine"] = platform.machine()
    fields.setdefault("processor", platform.processor())
    return "\n".join(f"{k}={v}" for k, v in sorted(fields.items()))


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _sidecar(target: Path) -> Path:
    return target.with_name(target.name + ".sha256")


def _verified(target: Path) -> str | None:
    """The sha256 of ``target`` if it matches its sidecar; None if there is no entry; removes a
    corrupt entry (with a note) and returns None."""
    side = _sidecar(target)
    if not target.exists() and not side.exists():
        return None
    try:
        want = side.read_text().strip()
        got = file_sha256(target)
    except OSError:
        want, got = "", "unreadable"
    if want == got:
        return got
    print(f"vsgen: compile cache entry {target} is corrupt (sha256 does not match its sidecar); "
          f"removed, rebuilding", file=sys.stderr)
    for path in (target, side):
        path.unlink(missing_ok=True)
    return None


@contextmanager
def _locked(target: Path) -> Iterator[None]:
    target.parent.mkdir(parents=True, exist_ok=True)
    with open(target.with_name(target.name + ".lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _write_atomic(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


def _source_key(sources: list[Path], include: Path, flags: list[str]) -> str:
    h = hashlib.sha256()
    h.update(" ".join(flags).encode())
    for src in sorted(sources + list(include.glob("*.h"))):
        h.update(src.name.encode())
        h.update(src.read_bytes())
    return h.hexdigest()[:16]


def usable_cores() -> int:
    """The cores this process may run on (its affinity mask where the system has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return os.cpu_count() or 1


def _run(cmd: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, capture_output=True, text=True)


def _compile(cc: str, flags: list[str], include: Path, sources: list[Path], target: Path) -> None:
    """Every source to an object, in parallel (a job per usable core, the largest first), then
    one link; objects and the library are written beside ``target`` and removed or renamed."""
    build = Path(tempfile.mkdtemp(prefix=target.name + ".", suffix=".build", dir=target.parent))
    try:
        objs = [build / f"{i}_{src.stem}.o" for i, src in enumerate(sources)]
        cmds = [[cc, *[f for f in flags if f not in LINK_ONLY], f"-I{include}", "-c", str(src),
                 "-o", str(obj)] for src, obj in zip(sources, objs, strict=True)]
        order = sorted(range(len(cmds)), key=lambda i: -sources[i].stat().st_size)
        with ThreadPoolExecutor(max_workers=min(usable_cores(), len(cmds))) as pool:
            done = dict(zip(order, pool.map(_run, [cmds[i] for i in order]), strict=True))
        for i, src in enumerate(sources):
            if done[i].returncode != 0:
                raise BackendError(f"compiling {src.name} for {target.name} failed "
                                   f"({' '.join(cmds[i])}):\n{done[i].stderr[-4000:]}")
        tmp = build / target.name
        link = [cc, *flags, *map(str, objs), "-o", str(tmp), "-lm"]
        proc = _run(link)
        if proc.returncode != 0:
            raise BackendError(f"linking {target.name} failed ({' '.join(link)}):\n"
                               f"{proc.stderr[-4000:]}")
        _write_atomic(_sidecar(target), (file_sha256(tmp) + "\n").encode())
        os.replace(tmp, target)
    finally:
        shutil.rmtree(build, ignore_errors=True)


def build(sources: list[Path], include: Path, name: str, flags: list[str] | None = None) -> Library:
    """The compiled, verified library for ``sources``, from the cache or freshly built.

    The key joins the sources and flags with the compiler's version and the CPU signature;
    without a compiler, a verified library already built from the same sources and flags is
    used."""
    flags = list(flags or CFLAGS)
    src_key = _source_key(sources, include, flags)
    try:
        cc = compiler()
    except BackendError:
        for built in sorted(cache_dir().glob(f"{name}-{src_key}-*.so"), key=lambda p: p.stat().st_mtime):
            digest = _verified(built)
            if digest:
                return Library(built, digest, "", "unknown (no compiler found)", tuple(flags))
        raise
    try:
        version = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout
    except OSError as exc:
        raise BackendError(f"cannot run the C compiler '{cc}': {exc}; use backend='casadi'") from None
    env_key = hashlib.sha256((version + "\0" + cpu_signature()).encode()).hexdigest()[:12]
    target = cache_dir() / f"{name}-{src_key}-{env_key}.so"
    with _locked(target):
        digest = _verified(target)
        if digest is None:
            _compile(cc, flags, include, sources, target)
            digest = _verified(target)
            if digest is None:
                raise BackendError(f"{target}: the library just built does not match its sha256")
    return Library(target, digest, cc, version.splitlines()[0] if version else "", tuple(flags))


def library(sources: list[Path], include: Path, name: str, flags: list[str] | None = None) -> Path:
    """The path of :func:`build`'s library."""
    return build(sources, include, name, flags).path
