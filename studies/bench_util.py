"""What the benchmark measures with: spread statistics, interleaved sampling, GC-free timing,
and the machine description that goes with every figure."""
from __future__ import annotations

import contextlib
import gc
import importlib
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

O2_FLAGS = ["-std=c99", "-O2", "-fPIC", "-shared"]
UNITS = {"_s": "s", "_us": "us", "_per_min": "1/min"}



def _log(msg: str) -> None:
    print(f"vsgen bench: {msg}", file=sys.stderr, flush=True)


def _unit(key: str) -> str:
    for suffix, unit in UNITS.items():
        if key.endswith(suffix):
            return unit
    return ""


def spread(samples: list[float]) -> dict[str, float]:
    """Median, min, p25, p75 and n of ``samples``."""
    a = np.asarray(samples, dtype=float)
    p25, med, p75 = np.percentile(a, [25, 50, 75])
    return {"median": float(med), "min": float(a.min()), "p25": float(p25), "p75": float(p75),
            "n": int(a.size)}


@contextlib.contextmanager
def _env(name: str, value: str) -> Iterator[None]:
    old = os.environ.get(name)
    os.environ[name] = value
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = old


@contextlib.contextmanager
def _no_gc() -> Iterator[None]:
    was = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


class PySampler:
    """One batch of calls of ``fn()`` per sample, in µs per call. The batch size is fixed at
    construction so that a batch lasts about ``batch_s``."""

    def __init__(self, fn: Callable[[], Any], batch_s: float):
        for _ in range(3):
            fn()
        n, t = 0, time.perf_counter()
        while time.perf_counter() - t < min(batch_s, 0.05) or n < 3:
            fn()
            n += 1
        per = (time.perf_counter() - t) / n
        self.fn, self.n_inner = fn, max(1, int(batch_s / per))

    def __call__(self) -> float:
        fn, rng = self.fn, range(self.n_inner)
        with _no_gc():
            t0 = time.perf_counter()
            for _ in rng:
                fn()
            return (time.perf_counter() - t0) / self.n_inner * 1e6


def interleaved(samplers: dict[str, Callable[[], float]], rounds: int,
                alternate: bool = False) -> dict[str, list[float]]:
    """``rounds`` samples of every sampler, taken round-robin (one of each per round), so that
    a slow phase of a shared machine hits every route alike and ratios stay fair; with
    ``alternate`` every other round runs in the reverse order (no route always goes first)."""
    out: dict[str, list[float]] = {k: [] for k in samplers}
    for r in range(rounds):
        items = list(samplers.items())
        for key, sampler in (items[::-1] if alternate and r % 2 else items):
            out[key].append(sampler())
    return out


# ---------------------------------------------------------------- machine
def machine(cc: str | None) -> dict[str, Any]:
    cpu = None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cpu = cpu or platform.processor() or platform.machine()
    info: dict[str, Any] = {
        "platform": platform.platform(), "machine": platform.machine(), "cpu": cpu,
        "cores": os.cpu_count(),
        "cores_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "python": platform.python_version(), "python_implementation": platform.python_implementation(),
    }
    for mod in ("numpy", "casadi"):
        try:
            info[mod] = importlib.import_module(mod).__version__
        except Exception as exc:
            info[mod] = f"unavailable ({exc})"
    if cc:
        try:
            v = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout
            info["compiler"] = f"{cc}: {v.splitlines()[0] if v else '?'}"
        except OSError as exc:
            info["compiler"] = f"{cc}: {exc}"
    else:
        info["compiler"] = "none found"
    from vsgen.runtime.backends.compile import CFLAGS
    info["flags_default"] = " ".join(CFLAGS)
    info["flags_O2"] = " ".join(O2_FLAGS)
    with contextlib.suppress(OSError, AttributeError):
        info["loadavg_start"] = [round(x, 2) for x in os.getloadavg()]
    return info


# ---------------------------------------------------------------- the C timing program
# ---------------------------------------------------------------- the bench
