"""Campaign tasks that kill their own worker process, for the sweep fault tests.

Importable by spawned worker processes (the test folder is on the inherited sys.path); the
folder in ``VSGEN_FAULT_DIR`` records every attempt. Each task first computes the real run,
then dies before returning it: the worker is lost in the middle of a run."""
from __future__ import annotations

import os
import signal
import uuid
from pathlib import Path
from typing import Any

from vsgen.studies.sweep_run import run_one

ONCE = 1      # killed on its first attempt only: must be retried and then succeed
POISON = 3    # kills every worker that runs it: must end as an error row, with the reason


def faulty(row: dict[str, Any]) -> dict[str, Any]:
    i = int(row["index"])
    folder = Path(os.environ["VSGEN_FAULT_DIR"])
    (folder / f"attempt-{i}-{uuid.uuid4().hex}").touch()
    rec = run_one(row)
    first = folder / f"killed-{i}"
    if i == POISON or (i == ONCE and not first.exists()):
        first.touch()
        os.kill(os.getpid(), signal.SIGKILL)
    return rec


def hangs(row: dict[str, Any]) -> dict[str, Any]:
    """A run that does not end for two minutes (an interrupted campaign must not wait for it)."""
    import time
    time.sleep(120)
    return {"index": row["index"]}


def attempts(folder: Path, i: int) -> int:
    return len(list(folder.glob(f"attempt-{i}-*")))
