"""The one error taxonomy of vsgen. Every error the package raises on purpose derives from
:class:`VsgenError`; the command line maps each class to an exit code (:data:`EXIT_CODES`)."""
from __future__ import annotations

import os
from pathlib import Path


class VsgenError(Exception):
    """Root of every error vsgen raises on purpose."""

    exit_code = 1


class UsageError(VsgenError):
    """A command line that cannot be run (unknown option, missing argument, bad combination)."""

    exit_code = 2


class FieldError(UsageError, ValueError):
    """An input field with a bad value; ``field`` is its dotted name (scenario, sweep, option)."""

    kind = "field"

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        self.detail = message
        super().__init__(f"{self.kind} '{field}': {message}")


class BackendError(VsgenError, RuntimeError):
    """Generated code could not be loaded, compiled or called, or reported a failure."""

    exit_code = 1


class ProvenanceError(BackendError):
    """A generated file differs from the sha256 that `vsgen derive` recorded in the manifest
    (edited by hand or damaged); names the file. ``--allow-modified`` runs it anyway."""

    exit_code = 2


class DerivationError(VsgenError, ValueError):
    """The geometry cannot be turned into the paper's linear parameterization."""

    exit_code = 1


class VerificationError(VsgenError, RuntimeError):
    """An identity that must hold did not."""

    exit_code = 1


class OutputError(VsgenError, ValueError):
    """A file or folder cannot be created or written; names the path and the problem."""

    exit_code = 2

    def __init__(self, path: os.PathLike[str] | str, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


EXIT_CODES: dict[type[VsgenError], int] = {
    cls: cls.exit_code for cls in (VsgenError, UsageError, FieldError, BackendError, ProvenanceError,
                                   DerivationError, VerificationError, OutputError)}

# not errors: the exit codes of a command stopped by a signal (128 + the signal's number)
EXIT_CTRL_C, EXIT_SIGTERM = 130, 143


class Terminated(BaseException):
    """SIGTERM, raised in the main thread by the campaigns' handler (vsgen.studies.interrupts).

    A BaseException, like KeyboardInterrupt: code that records an ``Exception`` raised while
    waiting for a run as that run's failure must never take a signal for one."""
