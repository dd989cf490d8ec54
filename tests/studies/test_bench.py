"""`vsgen bench --quick`: the command runs and reports every figure. No timing is asserted:
the figures only have to be positive finite numbers with a consistent spread."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from vsgen.studies import bench
from vsgen.studies.bench_util import interleaved

pytestmark = pytest.mark.e2e

REQUIRED = [
    "derive_s", "verify_s", "compile_s", "compile_default_s",
    "c_step_us", "c_step_ctypes_us", "c_core_us", "ctypes_overhead_us",
    "casadi_step_us", "numpy_step_us", "casadi_over_c", "numpy_over_c",
    "sim_c_s", "sim_casadi_s", "sim_numpy_s", "sim_casadi_over_c", "sim_numpy_over_c",
    "simulate_cli_s", "simulate_cli_no_figures_s", "simulate_cli_import_s",
]
MACHINE = ["platform", "cpu", "cores", "python", "numpy", "casadi", "compiler", "flags_default",
           "flags_O2"]


def _positive_finite(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[subprocess.CompletedProcess, dict, Path]:
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    proc = subprocess.run([sys.executable, "-m", "vsgen.cli", "bench", "--quick", "--json",
                           "--out", str(out)], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc, json.loads(proc.stdout), out


def test_quick_json_has_every_figure(quick) -> None:
    _proc, d, _out = quick
    missing = [k for k in REQUIRED if k not in d]
    assert not missing, f"missing keys {missing}; notes: {d.get('notes')}"
    bad = {k: d[k] for k in REQUIRED if not _positive_finite(d[k])}
    assert not bad, f"not positive finite: {bad}"
    # the sweep is measured, never replaced by a note (a failed sweep writes one)
    assert _positive_finite(d.get("sweep_runs_per_min")), d["notes"]
    assert not any("sweep" in n for n in d["notes"]), d["notes"]
    assert "sim_extrapolated" in d
    # the kernel's floors, and the large-N step (N = 5 in a quick run: same code, small tree)
    assert all(_positive_finite(d.get(k)) for k in ("fma_gflops", "c_step_floor_ratio",
                                                     "c_sim_step_floor_ratio", "sim_step_N5_us")), d["notes"]
    # the peak is sampled in the kernel's interleaved rounds: as many samples, the same phases
    assert d["stats"]["fma_gflops"]["n"] == d["stats"]["c_step_us"]["n"] == d["settings"]["micro_batches"]


def test_quick_spread_and_machine(quick) -> None:
    _proc, d, _out = quick
    for key, st in d["stats"].items():
        assert st["min"] <= st["p25"] <= st["median"] <= st["p75"], (key, st)
        assert st["n"] >= 1 and st["median"] == d[key]
    for key in MACHINE:
        assert d["machine"].get(key), f"machine.{key} is empty"
    assert d["settings"]["quick"] is True
    assert d["ratios"]["casadi_over_c"] == pytest.approx(d["casadi_step_us"] / d["c_step_us"])
    # the timed routes compute the same step
    for key in ("agreement_casadi_api_vs_c", "agreement_numpy_api_vs_c", "agreement_c_api_vs_c",
                "agreement_c_program_vs_ctypes", "agreement_c_core_vs_backend"):
        assert d["extra"][key] < 1e-9, (key, d["extra"][key])


def test_quick_table_and_out_file(quick) -> None:
    proc, d, out = quick
    assert "c_step_us" in proc.stderr and "machine" in proc.stderr
    assert json.loads(out.read_text()) == d


def test_table_without_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert bench.bench_main(["--quick", "--only", "sweep"]) == 0
    text = capsys.readouterr().out
    assert "machine" in text and "cpu" in text and "settings" in text


def test_the_long_campaign_is_a_measured_optional_section() -> None:
    assert "sweep_200" in bench.SECTIONS and "sweep_200" not in bench.DEFAULT_SECTIONS
    d = bench.run(quick=True, only=["sweep_200"])
    assert _positive_finite(d.get("sweep_quick_s")), d["notes"]
    assert "sweep_200_s" not in d                   # a quick campaign is not the 200-run figure
    prof = d["extra"]["sweep_quick_s_profile"]
    assert prof["workers"] >= 1 and 0 < prof["run_median_s"] <= prof["run_max_s"]


def test_targets_are_the_documented_ones(quick) -> None:
    _proc, d, _out = quick
    assert bench.TARGETS["sim_c_s"] == ("<=", 0.3) and bench.TARGETS["sweep_200_s"] == ("<=", 60.0)
    for key in ("sim_c_s", "simulate_cli_s", "compile_s", "verify_s"):
        t = d["targets"][key]
        assert t["value"] == d[key] and t["met"] == (d[key] <= t["limit"])
    parts = d["extra"]["simulate_cli_breakdown_s"]
    assert parts["figures"] == pytest.approx(d["simulate_cli_s"] - d["simulate_cli_no_figures_s"])


def test_bad_arguments() -> None:
    with pytest.raises(SystemExit) as exc:
        bench.bench_main(["--only", "derive,bogus"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        bench.bench_main(["--repeat", "0"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        bench.bench_main(["--all", "--only", "sim"])
    assert exc.value.code == 2


def test_spread() -> None:
    st = bench.spread([5.0, 1.0, 3.0, 2.0, 4.0])
    assert st == {"median": 3.0, "min": 1.0, "p25": 2.0, "p75": 4.0, "n": 5}


def test_kernel_against_refuses_a_missing_or_foreign_file(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    for argv, words in ((["--kernel-against", str(tmp_path / "none.c")], "no such file"),
                        (["--only", "kernel_ab"], "needs --kernel-against")):
        with pytest.raises(SystemExit) as exc:
            bench.bench_main(argv)
        assert exc.value.code == 2 and words in capsys.readouterr().err
    other = tmp_path / "other.c"
    other.write_text("int main(void) { return 0; }\n")
    with pytest.raises(SystemExit):
        bench.bench_main(["--kernel-against", str(other)])
    assert "not a generated kernel" in capsys.readouterr().err


def test_kernel_against_times_both_kernels_and_refuses_another_layout(tmp_path: Path) -> None:
    from vsgen.runtime.backends import load_manifest
    man = load_manifest()
    kernel = man.root / bench.CONFIG / f"{man.config(bench.CONFIG)['c_prefix']}_kernel.c"
    same = tmp_path / "same_kernel.c"
    same.write_text(kernel.read_text() + "\n/* a copy */\n")
    d = bench.run(quick=True, only=["kernel_ab"], kernel_against=same)
    for key in ("ab_c_step_us", "ab_c_step_other_us", "ab_c_sim_step_us", "ab_c_sim_step_other_us"):
        assert _positive_finite(d.get(key)), (key, d["notes"])
    assert _positive_finite(d["ratios"]["ab_c_sim_step_over_other"])
    # another layout (the fingerprint the kernel returns) must be refused, not timed
    prefix = man.config(bench.CONFIG)["c_prefix"]
    text, fingerprint = kernel.read_text(), f"{{ return {prefix}_LAYOUT_HASH; }}"
    assert fingerprint in text
    foreign = tmp_path / "foreign_kernel.c"
    foreign.write_text(text.replace(fingerprint, '{ return "another layout"; }'))
    d = bench.run(quick=True, only=["kernel_ab"], kernel_against=foreign)
    assert "ab_c_step_other_us" not in d and any("layout fingerprint" in n for n in d["notes"]), d["notes"]


def test_interleaved_alternates_the_order_when_asked() -> None:
    calls: list[str] = []
    samplers = {k: (lambda k=k: calls.append(k) or 1.0) for k in ("a", "b", "c")}
    out = interleaved(samplers, 3, alternate=True)
    assert calls == list("abc" "cba" "abc") and all(len(v) == 3 for v in out.values())
    calls.clear()
    interleaved(samplers, 2)
    assert calls == list("abcabc")
