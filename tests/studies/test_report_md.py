"""The Theorem 1 text judges limit claims by what a finite run can show."""
import numpy as np

from vsgen.studies.report_md import adaptation_section, theorem_section


def _inputs(r1: float):
    summ = {"t_end": 10.0, "rms_initial": 86.8, "rms_final": 0.05, "rms_at": {"2": 0.6},
            "stability_number": 1.4, "stability_limit": 2.785, "pred_rms_initial": 253.0,
            "pred_rms_final": 0.004, "dt": 1e-3}
    modes = {"measured_tau": 90.0, "slowest_tau": 129.0, "t": 10.0, "n_zero": 2, "spread": 1e5,
             "stability_number": 1.0, "nonzero": np.array([1.0, 0.01]),
             "time_constants": [1.0, 100.0]}
    resid = {"r0": 0.2, "r1": r1, "c0": 1.0, "c1": 1.0, "n0": 0.3, "n1": 0.2}
    w = {"t0": 0.0, "t1": 1.0, "eig50": np.array([1.0, 1e-6]), "rank50": 8, "rank51": 100,
         "eig51": np.ones(120)}
    pe = {"windows": [w, dict(w, eig50=np.array([1.0, 1e-12]), rank50=6)], "size50": 8,
          "size51": 120, "rank51_whole_run": 119, "window": 1.0, "stride": 10}
    lyap = {"increases": 0, "samples": 10001, "monotone": True, "rel": 0.01, "V0": 2.0,
            "V_end": 1.0, "max_increase": 0.0}
    return summ, modes, resid, pe, lyap, {"theta": "a.png", "pe": "b.png", "lyapunov": "c.png"}


def test_limit_claims_never_print_holds():
    """Mutation of the old rule: a residual that merely shrinks (here to 1 % of its start) and an
    error that is small at T must not be reported as limits that hold."""
    text = theorem_section("S1", *_inputs(r1=0.002))
    table = text.split("### 4.1")[0]
    assert "| holds |" not in table and "holds" not in table.replace("V̇", "")
    assert "not shown" in table and "consistent with" in table and "[0, 10] s" in table


def test_headroom_comes_from_the_measured_stability_number():
    text = theorem_section("S1", *_inputs(r1=0.2))
    assert "stability number at t = 0 is 1.4 against the limit 2.785" in text
    assert f"{2.785 / 1.4:.2g}×" in text


def test_adaptation_verdict_follows_the_numbers():
    r = {"T": 10.0, "rms_final": {"adaptive": 0.37, "frozen": 0.38}, "depth_err_0": 0.12,
         "depth_err_end": {"adaptive": 0.24, "frozen": 0.10},
         "slowest_tau": {"estimated": 254.0, "calibrated": 129.0},
         "spread": {"estimated": 2.6e5, "calibrated": 1.3e5}, "stability_number": 1.0}
    text = adaptation_section({"S1": r})
    assert "no measurable benefit" in text and "2.4×" in text
    better = dict(r, rms_final={"adaptive": 0.1, "frozen": 0.38})
    assert "no measurable benefit" not in adaptation_section({"S1": better})
