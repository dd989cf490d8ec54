"""`vsgen export-c`: the generated C of one configuration as a CMake project for C/C++ loops.

Writes into DIR the generated sources and headers, a ``CMakeLists.txt`` (static library
``vsgen_<configuration>``, example executable ``vsgen_example``), the example loop
``vsgen_example.c`` and ``vsgen_start.h``: the start state of the configuration's reference
scenario (S1 for camera_in_hand, S2 for fixed_camera) as constants. The example runs one
sample and prints ``{"u": [...]}``, the applied q̇ at t = 0 of ``vsgen simulate`` of that
scenario. Exit codes: 0 written, 1 a backend failure, 2 bad input (DIR a file, an unknown
configuration, a folder that is not a generated tree).
"""
from __future__ import annotations

import os
import shutil
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from string import Template
from typing import Any

import numpy as np

from vsgen.errors import BackendError, FieldError, OutputError, UsageError
from vsgen.runtime.io.cli_args import Parser

TEMPLATES = Path(__file__).parent / "export_templates"
REFERENCE_SCENARIO = {"camera_in_hand": "S1", "fixed_camera": "S2"}
PREAMBLE = "written by vsgen export-c"


class _CTemplate(Template):
    """``@{NAME}`` placeholders: C and CMake keep their own ``$`` and ``${...}``."""

    delimiter = "@"


def _c_list(values: Any) -> str:
    """Exact C double literals (shortest round-trip repr), comma separated."""
    flat = np.asarray(values, dtype=float).ravel(order="F")
    if not np.all(np.isfinite(flat)):
        raise BackendError("the start state has a non-finite value; cannot embed it in C")
    return ", ".join(repr(float(v)) for v in flat)


def _u_max(value: Any) -> float:
    """The kernel's u_max: a positive limit, or 0 for none."""
    if value is None or isinstance(value, str):
        return 0.0
    v = float(value)
    return v if np.isfinite(v) and v > 0 else 0.0


def start_constants(configuration: str, generated: Path | None) -> dict[str, str]:
    """The start state of the configuration's reference scenario, as template values."""
    from vsgen.runtime import scenario as sc  # heavy imports only when run
    from vsgen.runtime.backends import load_backend
    from vsgen.runtime.backends.manifest import load_manifest
    from vsgen.runtime.sim.simulation import Simulation

    manifest = load_manifest(generated)
    name = REFERENCE_SCENARIO[configuration]
    scen = sc.load(name)
    be = load_backend(configuration, "casadi", manifest=manifest)
    sim = Simulation(scen, be)
    ctl = scen.controller
    if sim.alpha is None or sim.gamma0_diag is None:
        raise BackendError(f"scenario {name}: the example loop needs the adaptive law")
    from vsgen.runtime.backends.base import chain_inputs
    pre, post, offset = chain_inputs(scen.dh, be.n_joints)
    return {
        "SCENARIO": name, "Q0": _c_list(scen.q0), "PRE": _c_list(pre), "POST": _c_list(post),
        "OFFSET": _c_list(offset), "NJ": str(be.n_joints),
        "A_BAR": _c_list(scen.A_bar), "R_C": _c_list(scen.R_c), "P_C": _c_list(scen.p_c),
        "X_P": _c_list(scen.x_p), "P_D": _c_list(scen.p_d),
        "THETA_HAT0": _c_list(sim.theta_hat0), "GAMMA0_DIAG": _c_list(sim.gamma0_diag),
        "K": repr(float(ctl.k)), "ALPHA": repr(float(sim.alpha)),
        "EPSILON": repr(float(ctl.epsilon)), "U_MAX": repr(_u_max(ctl.u_max)),
        "DT": repr(float(sim.dt)), "N": str(be.n_points), "P": str(be.n_params),
    }


def _write(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def _render(name: str, values: dict[str, str]) -> str:
    return _CTemplate((TEMPLATES / name).read_text()).substitute(values)


def export(out: Path, configuration: str, generated: Path | None = None) -> list[Path]:
    """Write the CMake project into ``out``; returns the files written."""
    from vsgen.runtime.backends.manifest import load_manifest

    if configuration not in REFERENCE_SCENARIO:
        raise FieldError("--configuration", f"must be one of "
                         f"{', '.join(sorted(REFERENCE_SCENARIO))}, got {configuration!r}")
    if out.exists() and not out.is_dir():
        raise OutputError(out, "exists and is not a directory")
    manifest = load_manifest(generated)
    if configuration not in manifest.configurations:
        raise FieldError("--configuration", f"{configuration!r} is not in {manifest.root}")
    manifest.check_provenance(configuration)
    spec = manifest.config(configuration)
    values = {"PREAMBLE": PREAMBLE, "CONFIG": configuration, "PREFIX": spec["c_prefix"],
              "SOURCES": " ".join(spec["c_sources"]), **start_constants(configuration, generated)}
    try:
        out.mkdir(parents=True, exist_ok=True)
        written = []
        for rel in spec["c_sources"] + spec["c_headers"]:
            shutil.copyfile(manifest.root / configuration / rel, out / rel)
            written.append(out / rel)
        for template, target in (("CMakeLists.txt.in", "CMakeLists.txt"),
                                 ("vsgen_example.c.in", "vsgen_example.c"),
                                 ("vsgen_start.h.in", "vsgen_start.h")):
            _write(out / target, _render(template, values))
            written.append(out / target)
    except OSError as exc:
        raise OutputError(exc.filename or out, exc.strerror or str(exc)) from None
    return written




def export_c_main(argv: Sequence[str]) -> int:
    ap = Parser(prog="vsgen export-c", description=__doc__.splitlines()[0])
    ap.add_argument("dir", type=Path, help="target folder (created if missing)")
    ap.add_argument("--configuration", default="camera_in_hand",
                    help="camera_in_hand (default; example: S1) or fixed_camera (example: S2)")
    ap.add_argument("--generated", type=Path, default=None,
                    help="a generated/ tree (default: the installed one)")
    try:
        args = ap.parse_args(list(argv))
        files = export(args.dir, args.configuration, args.generated)
    except (UsageError, OutputError) as exc:
        print(f"vsgen export-c: {exc}", file=sys.stderr)
        return 2
    except BackendError as exc:
        print(f"vsgen export-c: {exc}", file=sys.stderr)
        return 2 if args.generated is not None else exc.exit_code
    print(f"vsgen export-c: wrote {len(files)} files to {args.dir} "
          f"(cmake -S {args.dir} -B {args.dir / 'build'} && cmake --build {args.dir / 'build'})")
    return 0
