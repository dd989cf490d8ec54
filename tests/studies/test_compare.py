"""vsgen compare: pairing of the draws, bad input before any work, numbers and words from records."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from vsgen.runtime import scenario as sc
from vsgen.studies import compare_md as md
from vsgen.studies.compare import compare_main
from vsgen.studies.compare_spec import CompareError, build_comparison, parse_laws, parse_sets, task_index
from vsgen.studies.compare_stats import best_law, summarise

LAWS = ("adaptive", "ibvs_wrong")


def _scenario(task):
    return sc.with_overrides(task["scenario"], task["values"])


def _calibration(s):
    return (np.asarray(s.q0), np.asarray(s.A_bar_hat), np.asarray(s.R_c_hat),
            np.asarray(s.p_c_hat), np.asarray(s.x_p_hat))


def test_a_draw_is_the_same_start_and_calibration_for_every_law():
    cmp_ = build_comparison(["S1"], LAWS, runs=3, seed=7)
    for d in range(3):
        a, b = (cmp_.task("S1", law, d) for law in LAWS)
        assert a["seed"] == b["seed"] and a["values"] == b["values"] and a["index"] != b["index"]
        for x, y in zip(_calibration(_scenario(a)), _calibration(_scenario(b)), strict=True):
            np.testing.assert_array_equal(x, y)
    # the check can fail: two draws differ in start and calibration
    d0, d1 = (_calibration(_scenario(cmp_.task("S1", "adaptive", d))) for d in (0, 1))
    assert not np.array_equal(d0[0], d1[0]) and not np.array_equal(d0[1], d1[1])


def test_draws_carry_the_camera_noise_seed_and_the_budget():
    cmp_ = build_comparison(["S1_CAMERA"], LAWS, runs=2, u_max=0.5)
    seeds = [cmp_.task("S1_CAMERA", law, 1)["values"]["sensing.seed"] for law in LAWS]
    assert seeds[0] == seeds[1]
    assert _scenario(cmp_.task("S1_CAMERA", "adaptive", 0)).controller.u_max == 0.5
    nominal = build_comparison(["S1_CAMERA"], LAWS, runs=2, nominal=True)
    assert set(nominal.cases["S1_CAMERA"].rows[0]["values"]) == {"sensing.seed"}


def test_journal_index_does_not_depend_on_the_other_runs():
    small = build_comparison(["S1"], LAWS, runs=2)
    big = build_comparison(["S1", "S2"], (*LAWS, "transpose_frozen"), runs=4)
    assert small.task("S1", "adaptive", 1)["index"] == big.task("S1", "adaptive", 1)["index"]
    assert small.task("S1", "adaptive", 1)["values"] == big.task("S1", "adaptive", 1)["values"]
    assert task_index("S1", "adaptive", 1) != task_index("S1", "adaptive", 2)


@pytest.mark.parametrize("call, option, allowed", [
    (lambda: build_comparison(["S9"], LAWS, 2), "CASES", "S1_ROT45"),
    (lambda: parse_laws("adaptive,bogus"), "--laws", "ibvs_wrong"),
    (lambda: build_comparison(["S1"], LAWS, 0), "--runs", ">= 1"),
    (lambda: build_comparison(["S1"], ("adaptive",), 2), "--laws", "two laws"),
    (lambda: build_comparison(["S1"], LAWS, 2, u_max=-1.0), "--u-max", "positive"),
    (lambda: build_comparison(["S1"], LAWS, 2, nominal=True), "--runs", "no camera noise"),
    (lambda: build_comparison(["S1"], LAWS, 2, baseline="ibvs_true"), "--baseline", "adaptive"),
    (lambda: parse_sets(["controller.u_max=3"]), "--set", "--u-max"),
    (lambda: build_comparison(["S1"], LAWS, 2, overrides={"integrator.dt": -1}), "integrator.dt", ""),
])
def test_bad_input_names_the_option_and_what_is_allowed(call, option, allowed):
    with pytest.raises(CompareError) as e:
        call()
    assert option in e.value.field and allowed in str(e.value)


def test_an_out_folder_of_another_campaign_is_refused_before_any_run(tmp_path, capsys):
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "campaign.json").write_text(json.dumps({"version": 1, "scenario": "S1"}))
    assert compare_main(["S1", "--laws", "adaptive,ibvs_wrong", "--runs", "2", "--out", str(sweep)]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "not a comparison" in err
    assert sorted(p.name for p in sweep.iterdir()) == ["campaign.json"]
    other = tmp_path / "notes"
    other.mkdir()
    (other / "mine.txt").write_text("keep me")
    assert compare_main(["S1", "--laws", "adaptive,ibvs_wrong", "--out", str(other)]) == 2
    assert "not a campaign folder" in capsys.readouterr().err
    assert compare_main(["S1", "--laws", "adaptive,nope", "--out", str(tmp_path / "x")]) == 2
    assert "allowed:" in capsys.readouterr().err and not (tmp_path / "x").exists()


@pytest.mark.integration      # Dask, and a 5 s connection timeout
def test_an_unreachable_scheduler_is_a_compare_error_naming_the_option(tmp_path, capsys):
    rc = compare_main(["S1", "--laws", "adaptive,ibvs_wrong", "--runs", "1", "--T", "0.01",
                       "--scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert rc == 2 and "compare '--scheduler'" in err and "sweep '" not in err
    assert not (tmp_path / "x" / "results.jsonl").exists()          # no run was started


# ---------------------------------------------------------------- numbers and words from records
def _rec(law, draw, status="converged", rms=0.05, t1=1.0, t01=3.0):
    return {"case": "S1", "law": law, "draw": draw, "status": status, "rms_T": rms, "t_1px": t1,
            "t_01px": t01, "rms_5s": rms, "pose_error_m": 1e-3, "pose_error_deg": 0.1,
            "max_abs_u": 1.0, "scale_residual": 0.25, "scale_c": 1.0, "scale_residual_0": 0.25,
            "depth_error": 0.1}


def _records(frozen_factor: float, n: int = 12):
    rng = np.random.default_rng(1)
    recs = []
    for d in range(n):
        base = float(rng.uniform(0.2, 0.5))
        jitter = float(rng.uniform(0.97, 1.03))
        recs.append(_rec("adaptive", d, rms=base, t01=None))
        recs.append(_rec("transpose_frozen", d, rms=base * frozen_factor * jitter, t01=None))
        recs.append(_rec("ibvs_wrong", d, "not_converged" if d % 3 == 0 else "converged",
                         rms=5.0 if d % 3 == 0 else 0.07, t1=None if d % 3 == 0 else 6.0))
        recs.append(_rec("dls", d, rms=0.001, t1=0.4, t01=0.9))
    return recs


LAWS4 = ["adaptive", "transpose_frozen", "ibvs_wrong", "dls"]


def test_statistics_of_records():
    s = summarise(_records(1.0), ["S1"], LAWS4, 12, "adaptive", ["ibvs_true"])
    ib = s["per"]["S1"]["ibvs_wrong"]
    assert (ib["n"], ib["successes"]) == (12, 8)
    assert ib["t_1px"]["reached"] == 8 and ib["t_1px"]["p90"] is None      # 4 of 12 never
    assert s["per"]["S1"]["dls"]["t_01px"]["median"] == pytest.approx(0.9)
    assert s["best"]["S1"] == "dls"
    vs = s["best_vs_reference"]["S1"]["success"]
    assert (vs["better"], vs["worse"], vs["n"]) == (4, 0, 4)
    assert vs["p"] == pytest.approx(2 / 16)
    assert s["paired"]["S1"]["dls"]["log10_rms_T"]["better"] == 12


def test_a_law_given_the_true_calibration_never_wins():
    def law(t01, rms, rate=1.0):
        return {"n": 3, "success_rate": rate, "t_1px": {"median": 0.1}, "t_01px": {"median": t01},
                "rms_T": {"median": rms}}
    per = {"ibvs_true": law(0.5, 0.0), "adaptive": law(None, 0.3), "dls": law(None, 0.2)}
    assert best_law(per, ["ibvs_true"]) == "dls" and best_law(per) == "ibvs_true"
    per["adaptive"] = law(4.0, 0.09)        # reaching 0.1 px outranks a lower RMS at T
    assert best_law(per, ["ibvs_true"]) == "adaptive"
    per["dls"] = law(None, 0.2, rate=1.0)
    per["adaptive"] = law(4.0, 0.09, rate=2 / 3)   # success first
    assert best_law(per, ["ibvs_true"]) == "dls"


def test_the_conclusion_follows_the_numbers():
    same = md.conclusion(summarise(_records(1.0), ["S1"], LAWS4, 12, "adaptive"))
    assert "adaptation does not help" in same and "best law is `dls`" in same
    # mutation of the data: frozen ends at 3x the RMS of the adaptive law on every draw
    better = md.conclusion(summarise(_records(3.0), ["S1"], LAWS4, 12, "adaptive"))
    assert "adaptation helps" in better and "does not help" not in better
    worse = md.conclusion(summarise(_records(1 / 3), ["S1"], LAWS4, 12, "adaptive"))
    assert "adaptation hurts" in worse
    partial = summarise(_records(1.0)[:-8], ["S1"], LAWS4, 12, "adaptive")
    assert "8 of 48 runs are missing" in md.conclusion(partial)


def test_the_conclusion_says_whether_the_best_law_and_ibvs_used_the_same_effort():
    recs = _records(1.0)
    same = md.conclusion(summarise(recs, ["S1"], LAWS4, 12, "adaptive"))
    assert "the same effort" in same and "NOT effort-matched" not in same
    for r in recs:                        # mutation: IBVS at a fifth of the others' effort
        if r["law"] == "ibvs_wrong":
            r["max_abs_u"] = 0.2
    low = md.conclusion(summarise(recs, ["S1"], LAWS4, 12, "adaptive"))
    assert "NOT effort-matched" in low and "(ratio 5)" in low and "about 5" in low


def test_tables_show_intervals_and_never():
    s = summarise(_records(1.0), ["S1"], LAWS4, 12, "adaptive")
    t = md.law_table(s, "S1")
    assert "8/12 [" in t and "never" in t and "| `dls` |" in t
    p = md.paired_table(s, "S1")
    assert "`dls` − `adaptive`" in p and "wilcoxon" in p
    assert not math.isnan(s["paired"]["S1"]["dls"]["log10_rms_T"]["p"])


# ---------------------------------------------------------------- the report's section
def _compare_folder(tmp_path, frozen_factor):
    from vsgen.studies.sweep import write_json
    folder = tmp_path / f"cmp{frozen_factor}"
    folder.mkdir()
    s = summarise(_records(frozen_factor), ["S1"], LAWS4, 12, "adaptive")
    s.update(command="vsgen compare S1 --runs 12 --out x", u_max=1.0, complete=True, nominal=False)
    write_json(folder / "summary.json", s)
    write_json(folder / "campaign.json", {"kind": "compare"})
    return folder


def test_report_section_words_come_from_the_compare_folder(tmp_path):
    from vsgen.runtime.io.output import RunFolder
    from vsgen.studies import report_studies
    texts = []
    for factor in (1.0, 3.0):
        folder = report_studies.check_compare_dir(_compare_folder(tmp_path, factor))
        with RunFolder(tmp_path / f"rep{factor}") as rf:
            texts.append(report_studies.comparison(rf, folder))
    assert "adaptation does not help" in texts[0] and "adaptation helps" in texts[1]
    assert "u_max = 1 rad/s" in texts[0] and "| `dls` |" in texts[0]


def test_report_refuses_a_folder_that_is_not_a_comparison(tmp_path, capsys):
    from vsgen.studies.report import report_main
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "campaign.json").write_text(json.dumps({"scenario": "S1"}))
    (sweep / "summary.json").write_text("{}")
    for bad, why in ((sweep, "not a comparison"), (tmp_path / "none", "not a vsgen compare folder")):
        assert report_main(["--out", str(tmp_path / "rep"), "--compare", str(bad)]) == 2
        err = capsys.readouterr().err
        assert "--compare" in err and why in err
    assert not (tmp_path / "rep").exists()


def test_paired_panel_without_a_pair_says_so_instead_of_an_empty_legend():
    """An interrupted comparison may have no draw finished by two laws: the panel says so and
    matplotlib warns of no empty legend (the warning reached the user's terminal)."""
    import warnings

    import matplotlib.pyplot as plt

    from vsgen.studies import compare_figures
    fig, ax = plt.subplots()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        compare_figures._paired_panel(ax, ["a", "b"], "a", {"a": [{"rms_T": 0.5}], "b": [None]},
                                      {"a": "C0", "b": "C1"})
    assert ax.get_legend() is None and any("no draw" in t.get_text() for t in ax.texts)
    plt.close(fig)
