"""Will the log of a run fit? Memory available now and free disk at the output folder, against
:class:`~vsgen.runtime.sim.trajlog.LogSize`; refused up front with the size and the remedy."""
from __future__ import annotations

import os
import shutil
from pathlib import Path

from vsgen.errors import UsageError
from vsgen.runtime.sim.trajlog import LogSize, log_size

__all__ = ["available_memory", "free_disk", "check_fits", "human_bytes", "MEMORY_SHARE"]

MEMORY_SHARE = 0.8   # the share of the available memory a run may plan to use


def human_bytes(n: float) -> str:
    """``7.3 TiB``, ``512 KiB``, ``12 B``."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError("unreachable")


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (MemAvailable), or None if unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def free_disk(path: os.PathLike[str] | str) -> int | None:
    """Free bytes on the file system that holds ``path`` (its nearest existing ancestor)."""
    p = Path(os.path.abspath(os.fspath(path)))
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        return int(shutil.disk_usage(p).free)
    except OSError:
        return None


def _fitting_every(size: LogSize, n_steps: int, every: int, budget: float,
                   n_points: int, n_params: int, key: str) -> int:
    """The smallest decimation factor whose log fits ``budget`` bytes."""
    k = every
    while k < n_steps and getattr(log_size(n_steps, k, n_points, n_params), key) > budget:
        k *= 2
    return k


def check_fits(size: LogSize, n_steps: int, every: int, n_points: int, n_params: int,
               out_dir: os.PathLike[str] | str | None) -> None:
    """UsageError naming the size and the remedy if the log does not fit memory or disk."""
    checks = [("memory", available_memory(), MEMORY_SHARE, "of memory")]
    if out_dir is not None:
        checks.append(("disk", free_disk(out_dir), 1.0, f"of disk at {out_dir}"))
    for key, avail, share, where in checks:
        need = getattr(size, key)
        if avail is None or need <= share * avail:
            continue
        k = _fitting_every(size, n_steps, every, share * avail, n_points, n_params, key)
        raise UsageError(
            f"the log of this run needs {human_bytes(need)} {where} ({size.rows:,} samples x "
            f"{size.bytes_per_row} B) but {human_bytes(avail)} is available; log fewer "
            f"samples with --log-every {k} (or more), or shorten --T")
