"""The ``vsgen`` command. Subcommands dispatch lazily, so that the simulator never imports
the symbolic engine: only ``derive`` and ``verify`` load ``vsgen.derive``. Exit codes: 0 done,
1 a failure (backend, derivation, verification), 2 bad input or usage, 130 interrupted (Ctrl-C),
143 terminated (SIGTERM)."""
from __future__ import annotations

import os
import sys

from vsgen.errors import EXIT_CTRL_C, EXIT_SIGTERM, Terminated, VsgenError

COMMANDS = {
    "derive": ("vsgen.derive.cli", "derive_main", "derive and write generated/ (--check: compare)"),
    "verify": ("vsgen.derive.cli", "verify_main", "prove and check every identity of the paper"),
    "simulate": ("vsgen.runtime.io.simulate_cli", "simulate_main", "run a scenario in closed loop"),
    "scenario": ("vsgen.runtime.io.simulate_cli", "scenario_main", "print a built-in scenario as TOML"),
    "plot": ("vsgen.runtime.io.plot_cli", "plot_main", "redraw every figure of a run folder"),
    "export-c": ("vsgen.runtime.io.export_c", "export_c_main",
                 "write the generated C as a CMake project with an example loop"),
    "bench": ("vsgen.studies.bench", "bench_main", "measure every performance figure"),
    "sweep": ("vsgen.studies.sweep", "sweep_main", "Monte Carlo campaign over a scenario"),
    "compare": ("vsgen.studies.compare", "compare_main", "paired comparison of control laws"),
    "report": ("vsgen.studies.report", "report_main", "reproduction report of the paper's claims"),
}


def usage() -> str:
    lines = ["usage: vsgen [--version] <command> [options]", "", "commands:"]
    lines += [f"  {name:<10} {help_}" for name, (_, _, help_) in COMMANDS.items()]
    lines += ["", "vsgen <command> --help for the options of a command"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    # small dense algebra (120x120) is 100x slower with threaded BLAS on a busy 2-core machine;
    # a user's explicit setting wins
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0
    if argv[0] in ("-V", "--version"):
        from vsgen import __version__
        print(f"vsgen {__version__}")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"vsgen: unknown command '{name}'\n\n{usage()}", file=sys.stderr)
        return 2
    import importlib
    module, func, _ = COMMANDS[name]
    try:
        return int(getattr(importlib.import_module(module), func)(rest) or 0)
    except VsgenError as e:  # a command that did not report it itself: one line, its exit code
        print(f"vsgen {name}: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print("vsgen: interrupted", file=sys.stderr)
        return EXIT_CTRL_C
    except Terminated:       # a command that did not report it itself (e.g. report's sweep)
        print("vsgen: terminated (SIGTERM)", file=sys.stderr)
        return EXIT_SIGTERM


if __name__ == "__main__":
    sys.exit(main())
