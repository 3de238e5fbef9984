"""The ESO-versus-Kalman study's computation (the full study runs in the report)."""
from concurrent.futures import ThreadPoolExecutor

import pytest

from ibvt_ctrl.analysis.comparison import (
    CameraCase,
    CaseRecord,
    camera_cases,
    run_case,
    run_cases,
    summarize,
    winners,
)
from ibvt_ctrl.sensing import CameraConditions


def test_camera_cases_place_events_in_the_steady_state_window():
    for t_final in (6.0, 20.0):
        cases = {c.name: c for c in camera_cases(t_final)}
        occ = next(c for n, c in cases.items() if n.startswith("occlusion"))
        (a, b), = occ.conditions.occlusions
        assert 0.25 * t_final <= a < b <= t_final
        man = next(c for c in cases.values() if c.maneuver)
        assert 0.25 * t_final <= man.maneuver_times[0] and man.maneuver_times[-1] < t_final
    assert not cases["ideal camera"].random and cases["Gaussian noise 2 px"].random


def test_camera_cases_have_distinct_keys_that_the_claims_name():
    from ibvt_ctrl.analysis.comparison import IDEAL_CASE, PAPER_CLAIMS
    keys = [c.key for c in camera_cases()]
    assert len(set(keys)) == len(keys) and keys[0] == IDEAL_CASE
    assert {k for ks in PAPER_CLAIMS.values() for k in ks} <= set(keys)
    assert CameraCase("ad hoc").key == "ad hoc"          # the key defaults to the name


def test_run_cases_seeds_only_random_cases_and_matches_run_case():
    cases = [CameraCase("ideal"), CameraCase("noisy", CameraConditions(noise_px=1.0))]
    recs = run_cases(cases, seeds=[0, 1], t_final=1.0, controllers=("adaptive-eso", "kalman-vse"),
                     executor=ThreadPoolExecutor(2))
    assert [(r.case, r.controller, r.seed) for r in recs] == [
        ("ideal", "adaptive-eso", 0), ("ideal", "kalman-vse", 0),
        ("noisy", "adaptive-eso", 0), ("noisy", "adaptive-eso", 1),
        ("noisy", "kalman-vse", 0), ("noisy", "kalman-vse", 1)]
    assert all(r.ok for r in recs)
    again = run_case(cases[1], "kalman-vse", 1, t_final=1.0)
    assert again.max_error_px == recs[-1].max_error_px        # seeded: bit for bit
    assert recs[-1].theta_err_rms is not None and recs[0].theta_err_rms is None
    assert recs[2].max_error_px != recs[3].max_error_px         # the seeds differ


def test_run_case_reports_a_failure_instead_of_raising():
    # The Kalman VSE, not told of a one-frame latency, diverges in the transient (at
    # t = 0.40 s, measured 2026-12-13; the eso-vs-kalman report shows it).
    case = CameraCase("late", CameraConditions(latency_frames=1))
    rec = run_case(case, "kalman-vse", 0, t_final=1.0)
    assert not rec.ok and rec.failure.startswith("DivergenceError")
    assert 0.2 <= rec.failure_time_s <= 0.6


def test_claim_verdicts_judge_degradation_not_absolute_error():
    from ibvt_ctrl.analysis.comparison import claim_verdicts

    def s(fail, ex=None):
        d = {"failures": int(fail > 0), "runs": 1, "failure_rate": fail}
        if ex is not None:
            d["worst_max_error_px"] = {"x": ex}
        return d

    summary = {   # by case key (camera_cases)
        "ideal": {"kalman-vse": s(0, 2.0), "adaptive-eso": s(0, 5.0)},
        # Kalman still better in absolute terms (4 < 6) but degrades 2x against 1.2x:
        "student-t": {"kalman-vse": s(0, 4.0), "adaptive-eso": s(0, 6.0)},
        "outliers": {"kalman-vse": s(0, 3.0), "adaptive-eso": s(1.0)},          # ESO fails
        "maneuver": {"kalman-vse": s(0, 2.1), "adaptive-eso": s(0, 5.1)},  # tie
    }
    v = claim_verdicts(summary)
    assert [c for _, c, _ in v["Gaussian noise"][1]] == ["supports", "contradicts"]
    assert v["Gaussian noise"][0] == "partly supported"
    assert v["smooth target motion"][0] == "undecided"
    assert v["uniform sampling"] == ("no data", [])


def _rec(case, ctrl, seed, ok=True, ex=1.0):
    return CaseRecord(case, ctrl, seed, ok, None if ok else "DivergenceError: x",
                      None if ok else 1.0, (ex, 0.1) if ok else None, (ex / 2, 0.05) if ok else None,
                      1.0 if ok else None, 10.0 if ok else None, 5.0 if ok else None)


def test_summarize_and_winners_by_hand():
    recs = [_rec("A", "adaptive-eso", 0, ex=2.0), _rec("A", "adaptive-eso", 1, ex=4.0),
            _rec("A", "kalman-vse", 0, ex=1.0), _rec("A", "kalman-vse", 1, ex=8.0),
            _rec("B", "adaptive-eso", 0, ex=3.0), _rec("B", "kalman-vse", 0, ok=False),
            _rec("C", "adaptive-eso", 0, ok=False), _rec("C", "kalman-vse", 0, ok=False)]
    s = summarize(recs)
    assert s["A"]["adaptive-eso"]["worst_max_error_px"]["x"] == 4.0
    assert s["A"]["kalman-vse"]["median_max_error_px"]["x"] == 4.5
    assert s["B"]["kalman-vse"]["failure_rate"] == 1.0
    assert s["B"]["kalman-vse"]["failures_detail"] == ["seed 0: DivergenceError: x at t = 1 s"]
    w = winners(s)
    assert w["A"] == ("adaptive-eso", pytest.approx(2.0), "lower worst-case max |e_x|")
    assert w["B"][0] == "adaptive-eso" and "kalman-vse fails in 1 of 1" in w["B"][2]
    assert w["C"] == (None, None, "both fail in some runs")
    # Within 10 % is a tie, not a win.
    s["A"]["kalman-vse"]["worst_max_error_px"]["x"] = 4.2
    assert winners(s)["A"][0] is None and "a tie" in winners(s)["A"][2]


def test_eso_vs_kalman_study_builds_its_report(monkeypatch):
    # The study itself on two conditions (the full list runs in `ibvt-ctrl report`).
    from ibvt_ctrl.report import eso_kalman
    monkeypatch.setattr(eso_kalman, "camera_cases",
                        lambda t_final: camera_cases(t_final)[:1] + [
                            CameraCase("Gaussian noise 2 px", CameraConditions(noise_px=2.0),
                                       key="noise-2px")])
    out = eso_kalman.run_eso_kalman_study(quick=True)
    assert set(out.figures) == {"conditions", "estimators"}   # no trace condition among the two
    assert "traces.png" not in out.markdown
    assert "| ideal camera | kalman-vse | 1 | 0 |" in out.markdown
    assert out.metrics["gain_equivalence"]["continuous_gain_rel_error"] < 1e-9
    assert set(out.metrics["summary"]) == {"ideal camera", "Gaussian noise 2 px"}
    assert "## Where each one wins" in out.markdown
    assert "needs Gaussian noise: **no data** here" in out.markdown   # no claim condition run
