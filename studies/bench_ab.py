"""``vsgen bench --kernel-against FILE`` (section ``kernel_ab``): the generated kernel against
another kernel source, for work on the kernel.

FILE is a ``vsgen_<cfg>_kernel.c`` of the same configuration and layout (for instance an
earlier revision's: ``git show REV:generated/camera_in_hand/vsgen_camera_in_hand_kernel.c``).
It is compiled with the other generated sources and the runtime's flags, and both libraries
are timed by the bench's C timing program on the same S1 inputs as the ``step`` section, in
alternating order round by round, so that a slow phase of the machine hits both alike:
``ab_c_step_us`` / ``ab_c_step_other_us`` and ``ab_c_sim_step_us`` /
``ab_c_sim_step_other_us``, ratios ``ab_c_step_over_other`` and ``ab_c_sim_step_over_other``
(below 1: the generated kernel is faster). A FILE whose layout fingerprint differs from the
generated kernel's is refused (its offsets would misread the inputs)."""
from __future__ import annotations

import ctypes as ct
import hashlib
import re
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

from vsgen.studies.bench_step import s1_state, write_inputs
from vsgen.studies.bench_timing import TimingProgram
from vsgen.studies.bench_util import _env, _log, interleaved

if TYPE_CHECKING:
    from vsgen.studies.bench import Bench

__all__ = ["kernel_ab", "check_kernel_file"]

MODES = {"step": ("ab_c_step_us", 10000), "sim": ("ab_c_sim_step_us", 1000)}


def check_kernel_file(path: Path) -> str | None:
    """The problem with ``path`` as a kernel source, in words (None: usable)."""
    if not path.is_file():
        return f"{path}: no such file"
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        return f"{path}: cannot be read ({exc})"
    if not re.search(r"\bint \w+_sim_step\(", text):
        return f"{path}: not a generated kernel (no <prefix>_sim_step function)"
    return None


def _layout_hash(library: Path, prefix: str) -> str:
    fn = getattr(ct.CDLL(str(library)), f"{prefix}_layout_hash")
    fn.restype = ct.c_char_p
    return fn().decode()


def _other_library(b: Bench, other: Path) -> tuple[Path, Path]:
    """The generated sources with ``other`` as the kernel, compiled: (folder, library)."""
    from vsgen.runtime.backends.compile import build
    sources, folder, prefix = b._sources()
    alt = b.tmp / "kernel_ab"
    shutil.copytree(folder, alt)
    (alt / f"{prefix}_kernel.c").write_text(other.read_text())
    with _env("VSGEN_CACHE", str(b.tmp / "kernel_ab_cache")):   # not into the user's cache
        return alt, build([alt / s.name for s in sources], alt, f"{prefix}_ab").path


def kernel_ab(b: Bench) -> None:
    """Time the generated kernel and ``b.kernel_against`` interleaved (module doc)."""
    from vsgen.runtime.backends import load_backend
    from vsgen.studies.bench import CONFIG, SCENARIO
    other = b.kernel_against
    if other is None:
        raise ValueError("the kernel_ab section needs --kernel-against FILE")
    _sources, folder, prefix = b._sources()
    be = load_backend(CONFIG, backend="c")
    alt, lib = _other_library(b, other)
    mine, theirs = _layout_hash(be.library_path, prefix), _layout_hash(lib, prefix)
    if mine != theirs:
        raise ValueError(f"--kernel-against {other}: its layout fingerprint {theirs} is not the "
                         f"generated kernel's {mine}; compare kernels of the same layout")
    inputs = write_inputs(s1_state(be, SCENARIO), b.tmp / "ab_inputs.bin")
    progs = {"": TimingProgram(folder, prefix, be.library_path, b.tmp, "ab_generated"),
             "_other": TimingProgram(alt, prefix, lib, b.tmp, "ab_other")}
    calls = {mode: max(50, n // (20 if b.quick else 1)) for mode, (_key, n) in MODES.items()}
    samplers = {key.replace("_us", f"{tag}_us"):
                (lambda prog=prog, mode=mode: prog.run(mode, calls[mode], 1, inputs)[0][0])
                for mode, (key, _n) in MODES.items() for tag, prog in progs.items()}
    _log(f"kernel_ab: {b.batches} rounds")
    for name, values in interleaved(samplers, b.batches, alternate=True).items():
        b.record(name, values, f"{'FILE' if 'other' in name else 'generated kernel'}, "
                               f"interleaved with the other")
    for key, _n in MODES.values():
        b.ratio(key.replace("_us", "_over_other"), key, key.replace("_us", "_other_us"))
    b.extra["kernel_against"] = str(other)
    b.extra["kernel_against_sha256_16"] = hashlib.sha256(other.read_bytes()).hexdigest()[:16]
