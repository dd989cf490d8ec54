"""Crash-safe run folders: everything goes to ``<out>.partial/`` and is renamed to ``<out>`` on success.

The ``.partial`` folder is created exclusively (``os.mkdir``) and gets its ``PARTIAL`` marker at
once, so even a ``kill -9`` leaves a marked folder; the marker goes when the finished folder has
been renamed into place. Each file is written atomically (temporary file in the same folder,
then ``os.replace``), so a crash or Ctrl-C leaves only complete files. A run that fails keeps
``<out>.partial/`` with the marker saying why; an existing non-empty ``<out>`` is refused unless
``force``, and even then it is replaced only once the new run has completed. With
``unique=True`` a name already taken (by a folder or by a run starting at the same moment)
moves on to ``<out>-2``, ``<out>-3``, ... Operating-system errors (permission, not a
directory, no space, read-only) become :class:`OutputError` naming the path and the cause.
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import re
import shutil
import traceback
import uuid
from collections.abc import Iterator, Mapping
from datetime import datetime
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO

import numpy as np

from vsgen.errors import OutputError

__all__ = ["OutputError", "RunFolder", "default_out_dir", "atomic_target", "to_jsonable",
           "os_errors", "PARTIAL_MARKER", "TMP_PREFIX"]

PARTIAL_MARKER = "PARTIAL"
TMP_PREFIX = ".tmp-"




@contextlib.contextmanager
def os_errors(path: os.PathLike[str] | str) -> Iterator[None]:
    """Turn an OSError into OutputError(path of the error, its cause in words)."""
    try:
        yield
    except OutputError:
        raise
    except OSError as e:
        where = e.filename if e.filename else path
        cause = os.strerror(e.errno) if e.errno else str(e)
        raise OutputError(where, cause[:1].lower() + cause[1:]) from e


def _taken(p: Path) -> bool:
    return p.exists() or p.is_symlink() or _partial_of(p).exists()


def _partial_of(out: Path) -> Path:
    return out.with_name(out.name + ".partial")


def default_out_dir(scenario_name: str, root: os.PathLike[str] | str = "runs",
                    now: datetime | None = None) -> Path:
    """A fresh ``<root>/<scenario>-YYYYmmdd-HHMMSS[-k]`` path that does not exist yet (not created)."""
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", scenario_name).strip("._") or "run"
    stamp = (now or datetime.now()).strftime("%Y%m%d-%H%M%S")
    base = Path(root) / f"{safe}-{stamp}"
    cand, k = base, 1
    while _taken(cand):
        k += 1
        cand = base.with_name(f"{base.name}-{k}")
    return cand


def _json_key(k: Any) -> str:
    if isinstance(k, str):
        return k
    if isinstance(k, (np.generic, int, float, bool)) or k is None:
        v = to_jsonable(k)
        return json.dumps(v) if not isinstance(v, str) else v
    return str(k)


def to_jsonable(obj: Any) -> Any:
    """Plain JSON data: numpy to lists/scalars, NaN to ``null``, ±inf to ``"inf"``/``"-inf"``."""
    if obj is None or isinstance(obj, (str, bool)):
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        if math.isnan(x):
            return None
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return x
    if isinstance(obj, (complex, np.complexfloating)):
        return {"re": to_jsonable(obj.real), "im": to_jsonable(obj.imag)}
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, Mapping):
        return {_json_key(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, (set, frozenset)):
        return sorted((to_jsonable(v) for v in obj), key=repr)
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return to_jsonable(dataclasses.asdict(obj))
    raise TypeError(f"cannot store a {type(obj).__name__} as JSON")


@contextlib.contextmanager
def atomic_target(path: os.PathLike[str] | str) -> Iterator[BinaryIO]:
    """Open a temporary file beside ``path``; on success fsync and ``os.replace`` it onto ``path``.

    The temporary name is chosen before the file is made, so that a Ctrl-C arriving just after
    it is created (as ``tempfile.mkstemp`` would return) still removes it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # a random name (122 bits: never another writer's), O_EXCL, the umask applied (an ordinary
    # file, as the result should be)
    tmp = path.parent / f"{TMP_PREFIX}{path.name}.{uuid.uuid4().hex}"
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
                     | getattr(os, "O_CLOEXEC", 0), 0o666)
        with os.fdopen(fd, "wb") as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _is_nonempty_dir(p: Path) -> bool:
    with os.scandir(p) as it:
        return any(True for _ in it)


class RunFolder:
    """Context manager writing a run into ``<out>.partial/``, renamed to ``<out>`` on success.

    ``force=True`` allows replacing an existing non-empty ``out`` (or a stale ``.partial``); the old
    contents are moved aside and deleted only after the new run has been put in place.
    """

    def __init__(self, out: os.PathLike[str] | str, force: bool = False,
                 unique: bool = False) -> None:
        out = Path(os.path.abspath(os.fspath(out)))
        if out.name in ("", ".", ".."):
            raise OutputError(out, "not a usable folder name")
        self.final_path: Path = out
        self.partial_path: Path = _partial_of(out)
        self.force = force
        self.unique = unique and not force
        self._base = out
        self.completed = False
        self.partial_reason: str | None = None
        self._active = False
        self._stale: Path | None = None
        self._check()

    def _check(self) -> None:
        with os_errors(self.final_path):
            self._check_paths()

    def _check_paths(self) -> None:
        out, part = self.final_path, self.partial_path
        anc = out.parent
        while not (anc.exists() or anc.is_symlink()) and anc != anc.parent:
            anc = anc.parent
        if not anc.is_dir():
            raise OutputError(anc, "is not a folder (a file is in the way of the output path)")
        if self.unique and _taken(out):
            return  # __enter__ moves on to a free name
        if out.is_symlink() or (out.exists() and not out.is_dir()):
            raise OutputError(out, "exists and is not a folder; refusing to replace it")
        if out.is_dir() and _is_nonempty_dir(out) and not self.force:
            raise OutputError(out, "exists and is not empty; choose a new folder or pass force")
        if part.exists() or part.is_symlink():
            if not self.force:
                raise OutputError(part, "left over from an earlier run (or one is running); "
                                        "inspect and remove it, or pass force")
            if part.is_symlink() or not part.is_dir():
                raise OutputError(part, "exists and is not a folder; refusing to replace it")

    @property
    def location(self) -> Path:
        """Where the files are now: ``final_path`` after success, else ``partial_path``."""
        return self.final_path if self.completed else self.partial_path

    def __enter__(self) -> RunFolder:
        if self._active or self.completed:
            raise OutputError(self.final_path, "a RunFolder can be entered only once")
        self._check()
        with os_errors(self.final_path.parent):
            self.final_path.parent.mkdir(parents=True, exist_ok=True)
            if self.partial_path.exists() and not self.unique:
                self._stale = self._aside(self.partial_path, "stale")
            self._claim()
        self._active = True
        try:
            self._write_marker("the run is in progress (or was killed before it finished)")
        except BaseException:
            with contextlib.suppress(OSError):
                self.partial_path.rmdir()
            self._active = False
            raise
        return self

    def _claim(self) -> None:
        """Create ``.partial`` exclusively; with ``unique``, the next free ``-k`` name."""
        k = 1
        while True:
            try:
                os.mkdir(self.partial_path)
            except FileExistsError:
                if not self.unique:
                    raise OutputError(self.partial_path, "created by another run at the same "
                                                         "time") from None
            else:
                if not (self.unique and (self.final_path.exists()
                                         or self.final_path.is_symlink())):
                    return
                os.rmdir(self.partial_path)   # the name was finished by another run meanwhile
            k += 1
            self.final_path = self._base.with_name(f"{self._base.name}-{k}")
            self.partial_path = _partial_of(self.final_path)

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> bool:
        self._active = False
        if exc_type is not None:
            with contextlib.suppress(Exception):
                self._write_marker(self.partial_reason or "run aborted by an exception", exc, tb)
            return False
        if self.partial_reason is not None:
            return False
        with os_errors(self.final_path):
            self._finalize()
        return False

    def _aside(self, p: Path, tag: str) -> Path:
        dest = p.with_name(f".{p.name}.{tag}-{uuid.uuid4().hex[:8]}")
        os.rename(p, dest)
        return dest

    def _finalize(self) -> None:
        out = self.final_path
        old: Path | None = None
        try:
            if out.is_dir():
                if _is_nonempty_dir(out) and not self.force:
                    raise OutputError(out, "appeared and is not empty while the run was going; "
                                           f"results kept in {self.partial_path}")
                old = self._aside(out, "old")
            elif out.exists() or out.is_symlink():
                raise OutputError(out, "appeared as a non-folder while the run was going; "
                                       f"results kept in {self.partial_path}")
            try:
                os.rename(self.partial_path, out)
            except OSError:
                if old is not None:
                    os.rename(old, out)
                raise
        except BaseException as e:
            with contextlib.suppress(Exception):
                self._write_marker("could not move the finished run into place", e, e.__traceback__)
            raise
        self.completed = True
        # after the rename: a crash just before this line leaves a marked (complete) folder
        with contextlib.suppress(FileNotFoundError):
            os.unlink(out / PARTIAL_MARKER)
        for p in (old, self._stale):
            if p is not None:
                shutil.rmtree(p, ignore_errors=True)

    def _write_marker(self, reason: str, exc: BaseException | None = None,
                      tb: TracebackType | None = None) -> None:
        if not self.partial_path.is_dir():
            return
        lines = [f"reason: {reason}", f"time: {datetime.now().astimezone().isoformat()}"]
        if exc is not None:
            lines += [f"exception: {type(exc).__name__}: {exc}", "", "traceback:",
                      "".join(traceback.format_exception(type(exc), exc, tb)).rstrip()]
        self._write_bytes(PARTIAL_MARKER, ("\n".join(lines) + "\n").encode())

    def mark_partial(self, reason: str) -> None:
        """Declare the run incomplete: write the marker now and keep ``.partial`` at exit (no raise)."""
        self._require_active()
        self.partial_reason = reason
        self._write_marker(reason)

    def _require_active(self) -> None:
        if not self._active:
            raise OutputError(self.partial_path, "RunFolder is not open; use it in a with block")

    def path(self, name: str) -> Path:
        """Path for ``name`` inside the run (parents created), e.g. for a figure the caller saves."""
        self._require_active()
        rel = Path(name)
        if rel.is_absolute() or not rel.parts or any(s in ("..", ".") for s in rel.parts):
            raise OutputError(self.partial_path / name, "file names must be plain relative paths")
        if rel.name == PARTIAL_MARKER or rel.name.startswith(TMP_PREFIX):
            raise OutputError(self.partial_path / name, "reserved file name")
        p = self.partial_path / rel
        with os_errors(p.parent):
            p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def _write_bytes(self, name: str, data: bytes) -> Path:
        p = self.partial_path / name
        with os_errors(p), atomic_target(p) as fh:
            fh.write(data)
        return p

    def write_text(self, name: str, text: str) -> Path:
        """Write UTF-8 text atomically."""
        p = self.path(name)
        with os_errors(p), atomic_target(p) as fh:
            fh.write(text.encode("utf-8"))
        return p

    def write_json(self, name: str, obj: Any) -> Path:
        """Write ``obj`` as sorted, indented, strictly valid JSON (see :func:`to_jsonable`)."""
        p = self.path(name)
        try:
            text = json.dumps(to_jsonable(obj), sort_keys=True, indent=2, allow_nan=False)
        except (TypeError, ValueError) as e:
            raise OutputError(p, f"cannot be written as JSON: {e}") from e
        with os_errors(p), atomic_target(p) as fh:
            fh.write((text + "\n").encode("utf-8"))
        return p

    def write_npz(self, name: str, **arrays: Any) -> Path:
        """Write arrays to an uncompressed ``.npz`` (suffix added if missing: zlib took 25 times
        as long as the writing to save 30 % of the size); object arrays refused."""
        if not name.endswith(".npz"):
            name += ".npz"
        p = self.path(name)
        data = {k: np.asarray(v) for k, v in arrays.items()}
        bad = [k for k, v in data.items() if v.dtype == object]
        if bad:
            raise OutputError(p, f"arrays {bad} have dtype object and would need pickle to load")
        with os_errors(p), atomic_target(p) as fh:
            np.savez(fh, **data)
        return p
