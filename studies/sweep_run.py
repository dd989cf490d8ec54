"""One run of a campaign, the journal of finished runs and the result tables (numpy only).

:func:`run_one` is the task a Dask worker executes: a pure function of its row (run index, seed,
sampled values, the base scenario's input form and the backend name). It never raises for a
failing run: the result row then has status ``error`` and the message.

The journal (``results.jsonl``) holds one JSON line per finished run, appended and flushed as
each run completes; a torn last line (a crash while writing) is cut off on the next open.
"""
from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import threading
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from vsgen.runtime import scenario as sc
from vsgen.runtime.io.output import atomic_target, to_jsonable
from vsgen.runtime.sim import simulation as _sim

__all__ = ["run_one", "RESULT_COLUMNS", "Journal", "table_columns", "write_tables",
           "have_parquet", "SUCCESS"]

SUCCESS = ("converged", "ok")
RESULT_COLUMNS = ("status", "t_1px", "t_05px", "rms_final", "pred_rms_final", "max_abs_u",
                  "n_events", "events", "wall_s", "error")
_local = threading.local()
SUMMARY_ONLY = 1 << 40     # log_every of a run whose trajectory is not kept


_malloc_tuned = False


def _tune_malloc() -> None:
    """Keep glibc from mmap-ing every state-sized array (once per process).

    Dask's nanny starts workers with MALLOC_TRIM_THRESHOLD_=65536, which switches off glibc's
    dynamic mmap threshold: every array above 128 KiB (the closed-loop state [q, Θ̂, Γ, Γ⁻¹] is
    231 KiB and is copied each RK4 stage) is then mmap-ed and page-faulted afresh, and a run
    takes ~1.6x longer (measured: 1.8 s -> 3.0 s for S1 at 10 s). Raising the mmap and trim
    thresholds explicitly serves them from the heap again, on any worker (local or remote).
    """
    global _malloc_tuned
    if _malloc_tuned:
        return
    _malloc_tuned = True
    with contextlib.suppress(Exception):
        import ctypes
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 32 * 1024 * 1024)     # M_MMAP_THRESHOLD
        libc.mallopt(-1, 256 * 1024 * 1024)    # M_TRIM_THRESHOLD


def _backend(configuration: str, name: str) -> Any:
    """A backend per thread and (configuration, name): loaded once per worker thread."""
    cache = getattr(_local, "backends", None)
    if cache is None:
        cache = _local.backends = {}
    key = (configuration, name)
    if key not in cache:
        from vsgen.runtime.backends import load_backend
        cache[key] = load_backend(configuration, backend=name)
    return cache[key]


def _events_text(events: Iterable[Mapping[str, Any]]) -> str:
    parts = []
    for ev in events:
        t = ev.get("time")
        at = f"@{float(t):.3g}" if isinstance(t, (int, float)) else ""
        pt = f"[{ev['point']}]" if ev.get("point") is not None else ""
        parts.append(f"{ev.get('kind', '?')}{pt}{at}")
    return "; ".join(parts)


def _num(x: Any) -> float | None:
    if x is None or isinstance(x, bool):
        return None
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def run_one(row: Mapping[str, Any]) -> dict[str, Any]:
    """Run one campaign row; returns the result row (never raises for a failing run).

    ``row``: ``index``, ``seed``, ``values`` (dotted field -> value), ``scenario`` (INPUT form of
    the base) and ``backend``.
    """
    out: dict[str, Any] = {"index": int(row["index"]), "seed": int(row["seed"]),
                           "values": dict(row["values"])}
    _tune_malloc()
    t0 = time.perf_counter()
    try:
        s = sc.with_overrides(row["scenario"], row["values"])
        be = _backend(s.configuration, str(row.get("backend", "c")))
        # only the summary is kept: log the first and last samples (the summary's figures see
        # every sample whatever is logged), not a 12 MB trajectory per run
        res = _sim.simulate(s, backend=be, progress=False, interruptible=False,
                            log_every=SUMMARY_ONLY)
        summ = res.summary
        events = list(summ.get("events") or [])
        out.update(status=str(summ["status"]), t_1px=_num(summ.get("t_1px")),
                   t_05px=_num(summ.get("t_05px")), rms_final=_num(summ.get("rms_final")),
                   pred_rms_final=_num(summ.get("pred_rms_final")),
                   max_abs_u=_num(summ.get("max_abs_u")), n_events=len(events),
                   events=_events_text(events), error="")
    except Exception as e:  # a failing run is a result, the campaign goes on
        out.update(status="error", t_1px=None, t_05px=None, rms_final=None, pred_rms_final=None,
                   max_abs_u=None, n_events=0, events="",
                   error=f"{type(e).__name__}: {e}".replace("\n", " ")[:2000])
    out["wall_s"] = time.perf_counter() - t0
    return out


# ---------------------------------------------------------------- journal
class Journal:
    """Append-only JSON-lines record of finished runs (one line a run, flushed and fsynced)."""

    def __init__(self, path: os.PathLike[str] | str) -> None:
        self.path = Path(path)
        self._fh: io.BufferedWriter | None = None
        self.torn = False
        self.bad_lines = 0

    def read(self) -> dict[int, dict[str, Any]]:
        """Finished rows by run index (first record wins); cuts off a torn last line."""
        rows: dict[int, dict[str, Any]] = {}
        if not self.path.exists():
            return rows
        data = self.path.read_bytes()
        end = data.rfind(b"\n") + 1
        if end < len(data):  # torn last line: drop it so the next append starts clean
            self.torn = True
            with open(self.path, "r+b") as fh:
                fh.truncate(end)
                fh.flush()
                os.fsync(fh.fileno())
        for line in data[:end].splitlines():
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
                i = int(rec["index"])
            except (ValueError, KeyError, TypeError):
                self.bad_lines += 1
                continue
            rows.setdefault(i, rec)
        return rows

    def append(self, rec: Mapping[str, Any]) -> None:
        if self._fh is None:
            self._fh = open(self.path, "ab")
        line = json.dumps(to_jsonable(rec), sort_keys=True, allow_nan=False) + "\n"
        self._fh.write(line.encode("utf-8"))
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        if self._fh is not None:
            with contextlib.suppress(OSError):
                self._fh.close()
            self._fh = None


# ---------------------------------------------------------------- tables
def table_columns(fields: Iterable[str]) -> list[str]:
    """Column order of the results table: run, seed, sampled fields, then the results."""
    return ["run", "seed", *fields, *RESULT_COLUMNS]


def _flat(rec: Mapping[str, Any], fields: list[str]) -> dict[str, Any]:
    vals = rec.get("values", {})
    row = {"run": rec["index"], "seed": rec["seed"]}
    for f in fields:
        v = vals.get(f)
        row[f] = json.dumps(v) if isinstance(v, (list, dict)) else v
    for c in RESULT_COLUMNS:
        row[c] = rec.get(c)
    return row


def have_parquet() -> bool:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return False
    return True


def write_tables(records: list[Mapping[str, Any]], fields: list[str], folder: Path) -> list[Path]:
    """``results.csv`` (always) and ``results.parquet`` (if pyarrow imports), atomically."""
    cols = table_columns(fields)
    rows = [_flat(r, fields) for r in sorted(records, key=lambda r: r["index"])]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None else (repr(v) if isinstance(v, float) else v))
                    for k, v in r.items()})
    written = []
    with atomic_target(folder / "results.csv") as fh:
        fh.write(buf.getvalue().encode("utf-8"))
    written.append(folder / "results.csv")
    if have_parquet():
        import pyarrow as pa
        import pyarrow.parquet as pq
        table = pa.Table.from_pylist(rows) if rows else pa.table({c: [] for c in cols})
        with atomic_target(folder / "results.parquet") as fh:
            pq.write_table(table, fh)
        written.append(folder / "results.parquet")
    return written


def read_csv(path: os.PathLike[str] | str) -> list[dict[str, str]]:
    """The rows of a results.csv as dicts of strings (for tests and the report)."""
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))
