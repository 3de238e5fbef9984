"""The round-off sensitivity check (``ibvt_ctrl.analysis.roundoff``) on its planted cases:
robust-eso's run without the scaled layer (it limit-cycles against ±12 V: chaotic) and
robust-eso's defaults (not), and the perturbation itself."""
from __future__ import annotations

import numpy as np
import pytest

import ibvt_ctrl as ib
from ibvt_ctrl.analysis import roundoff as ro
from ibvt_ctrl.model.world import project, world_to_camera


def _s0(sc):
    XZ = world_to_camera(np.asarray(sc.pose0[:2]), sc.pose0[2], sc.target.position(0.0))
    return project(XZ, sc.params.camera)


@pytest.mark.parametrize("rel", [1e-12, -2e-12])
def test_perturbation_moves_the_initial_image_point_by_rel_of_itself(rel):
    sc = ib.robot_scenario(2.0, 80.0, t_final=1.0)
    s, s2 = _s0(sc), _s0(ro.perturbed(sc, rel))
    # sideways: x moves by rel·|s|, y (the depth's row) by round-off only
    assert (s2[0] - s[0]) == pytest.approx(rel * np.hypot(*s), rel=1e-3)
    assert abs(s2[1] - s[1]) < 1e-3 * abs(rel) * np.hypot(*s)
    img = ib.paper_scenario()
    assert ro.perturbed(img, rel).s0_px == pytest.approx(tuple(np.array(img.s0_px) * (1 + rel)),
                                                         rel=1e-15)


def test_the_planted_cases():
    sc = ib.robot_scenario(1.0, 0.0, t_final=60.0)
    off = ib.ControllerOptions(voltage_limit=12.0, scaled_layer=False, camera_noise_px=0.0)
    on = ib.ControllerOptions(voltage_limit=12.0, camera_noise_px=0.0)
    chaotic = ro.ensemble_check([sc], "robust-eso", options=off)[0]
    calm = ro.ensemble_check([sc], "robust-eso", options=on)[0]
    assert chaotic["chaotic"] and not calm["chaotic"]
    ex = chaotic["max_abs_error_px_x"]
    # measured 2.6–18 px (the written test's 21.2 px and an AMD EPYC's 4.62 px inside it)
    assert ex.high > 2 * ex.low and "round-off chaotic" in ro.range_text(ex)
    e = calm["max_abs_error_px_x"]
    assert e.high - e.low < 1e-9 and ro.range_text(e) == f"{e.nominal:.2f} px"


def test_a_checked_runs_own_batch_stands_for_it_in_its_ensemble(monkeypatch):
    # ensemble_check(nominal=(batch, indices)) reads the runs themselves from the batch they
    # were run in and runs only the reruns: the same verdicts and ranges to the last bit
    # (a run of a batch does not depend on the other runs in it), a failed run among them.
    from ibvt_ctrl.sim.batch import simulate_batch

    scs = [ib.robot_scenario(1.0, 0.0, t_final=30.0), ib.robot_scenario(2.0, 150.0, t_final=30.0),
           ib.robot_scenario(1.0, 150.0, t_final=30.0)]
    # ±6 V, the reference trajectory and the paper's torque loop: the run from 1 m at
    # 150 px loses the target in every member, the centred one limit-cycles (chaotic)
    off = ib.ControllerOptions(voltage_limit=6.0, scaled_layer=False, camera_noise_px=0.0,
                               reference_trajectory=True, stiff_torque_loop=False)
    batch = simulate_batch(scs, "robust-eso", options=off)
    picked = [2, 0]
    full = ro.ensemble_check([scs[i] for i in picked], "robust-eso", options=off)
    reused = ro.ensemble_check([scs[i] for i in picked], "robust-eso", options=off,
                               nominal=(batch, picked))
    assert reused == full
    assert (reused[0]["status"], reused[0]["max_abs_error_px_x"].lost) == ("target_lost", 6)
    assert reused[1]["status"] == "ok" and reused[1]["chaotic"]
    assert [r["status"] for r in reused] == [str(batch.status[i]) for i in picked]
    assert reused[1]["max_abs_error_px_x"].nominal == batch.metrics["max_abs_error_px_x"][0]
    # only the reruns run: one batch of 2 × 5 perturbed starts, none of them a run itself
    calls = []
    real = ro.simulate_batch

    def spy(runs, *args, **kwargs):
        calls.append(list(runs))
        return real(runs, *args, **kwargs)

    monkeypatch.setattr(ro, "simulate_batch", spy)
    again = ro.ensemble_check([scs[i] for i in picked], "robust-eso", options=off,
                              nominal=(batch, picked))
    assert again == full and len(calls) == 1 and len(calls[0]) == 2 * len(ro.PERTURBATIONS)
    assert not any(r == sc for r in calls[0] for sc in scs)
    monkeypatch.undo()
    # the 2 ms substeps of the studies' batch records, the same to the last bit
    at5 = simulate_batch(scs, "robust-eso", options=off, substeps=5)
    assert ro.ensemble_check([scs[0]], "robust-eso", options=off, substeps=5,
                             nominal=(at5, [0])) == \
        ro.ensemble_check([scs[0]], "robust-eso", options=off, substeps=5)
    # a batch run otherwise is refused: other substeps, other options
    with pytest.raises(ValueError, match=r"nominal's substeps = 5 must be the reruns' 10"):
        ro.ensemble_check([scs[0]], "robust-eso", options=off, nominal=(at5, [0]))
    with pytest.raises(ValueError, match=r"run with the options checked"):
        ro.ensemble_check([scs[0]], "robust-eso", nominal=(batch, [0]),
                          options=ib.ControllerOptions(voltage_limit=12.0, camera_noise_px=0.0))
    with pytest.raises(ValueError, match=r"must hold the 2 scenarios checked"):
        ro.ensemble_check([scs[i] for i in picked], "robust-eso", options=off,
                          nominal=(batch, [0, 2]))
    with pytest.raises(ValueError, match=r"controller 'robust-eso' must be the one checked"):
        ro.ensemble_check([scs[0]], "adaptive-eso", options=off, nominal=(batch, [0]))


def test_the_studies_records_check_the_runs_at_the_limit_and_judge_over_the_ensemble():
    # analysis.long_run's batch records (the robust-eso study's robot grid, ablation and
    # mismatch columns): the planted chaotic run reaches ±12 V after its steady-state start
    # and is rerun; the defaults' run stays within the limit and is recorded as settled.
    from ibvt_ctrl.analysis import long_run as lr

    sc = ib.robot_scenario(1.0, 0.0, t_final=60.0)
    off = ib.ControllerOptions(voltage_limit=12.0, scaled_layer=False, camera_noise_px=0.0)
    on = ib.ControllerOptions(voltage_limit=12.0, camera_noise_px=0.0)
    (chaotic,) = lr._run_batch_records([sc], "robust-eso", off)
    (calm,) = lr._run_batch_records([sc], "robust-eso", on)
    assert (calm["round_off_chaotic"], calm["round_off_check"]) == (False, "settled")
    assert lr.worst_error(calm) == calm["max_abs_error_px"] and lr.kept_within(calm, 5.0)
    assert chaotic["round_off_check"] == "ensemble" and chaotic["round_off_chaotic"]
    ens = chaotic["round_off_ensemble"]["x"]
    assert ens["low"] <= chaotic["max_abs_error_px"][0] <= ens["high"]
    # the worst error is the ensemble's, and a verdict needs every member
    assert lr.worst_error(chaotic)[0] == ens["high"] > 2 * ens["low"]
    assert lr.kept_within(chaotic, ens["high"]) and not lr.kept_within(chaotic, ens["low"])
    assert chaotic["meets_targets"] is (ens["high"] <= lr.TARGET_X_PX
                                        and chaotic["round_off_ensemble"]["y"]["high"]
                                        <= lr.TARGET_Y_PX)


def test_the_comparison_reruns_its_failed_and_near_lost_runs():
    # eso-vs-kalman (analysis.comparison): the paper scenario has no voltage limit, so the
    # runs it checks are those that fail or nearly lose the target. Planted: adaptive-eso
    # under ±20 % frame-time jitter, seed 0 (measured 2026-12-24: 296 px, 479 px in another
    # member, one member lost), and robust-eso on the ideal camera (0.58 px, settles).
    from concurrent.futures import ThreadPoolExecutor

    from ibvt_ctrl.analysis import comparison as cmp

    cases = {c.key: c for c in cmp.camera_cases(20.0)}
    jit, ideal = cases["jitter-20"], cases["ideal"]
    recs = [cmp.run_case(jit, "adaptive-eso", 0), cmp.run_case(ideal, "robust-eso", 0)]
    assert [cmp.round_off_suspect(r) for r in recs] == [True, False]
    with ThreadPoolExecutor(2) as pool:
        n = cmp.check_round_off(recs, [jit, ideal], 20.0, executor=pool)
    chaotic, calm = recs
    assert n == 1 and chaotic.round_off_checked and chaotic.round_off_chaotic
    assert chaotic.judged_max_error_px[0] >= chaotic.max_error_px[0]
    assert chaotic.judged_ok == (chaotic.ok and chaotic.ensemble_failed == 0)
    assert not calm.round_off_checked and not calm.round_off_chaotic
    assert calm.judged_ok and calm.judged_max_error_px == calm.max_error_px
    # the summary counts the chaotic run and judges it over its ensemble
    s = cmp.summarize(recs)["jitter-20"]["adaptive-eso"]
    assert s["round_off_chaotic"] == 1
    assert s["failures"] == (0 if chaotic.judged_ok else 1)


def test_the_batch_records_take_2_ms_steps_only_with_a_voltage_limit(monkeypatch):
    # analysis.long_run.BATCH_SUBSTEPS: at ±12 V settled runs agree with 1 ms steps to
    # 5.2e-3 px or better; with the ideal supply (thousands of volts) 2 ms moved settled
    # runs by up to 5 px, so those keep 1 ms. The reruns take the runs' substeps.
    from ibvt_ctrl.analysis import long_run as lr

    sc = ib.robot_scenario(1.0, 0.0, t_final=30.0)
    off = ib.ControllerOptions(voltage_limit=12.0, scaled_layer=False, camera_noise_px=0.0)
    ideal = ib.ControllerOptions(camera_noise_px=0.0)
    assert lr.batch_substeps([sc], off) == lr.BATCH_SUBSTEPS == 5
    assert lr.batch_substeps([sc], ideal) is None
    assert lr.batch_substeps([sc, sc.replace(controller_options=ideal)]) is None
    seen = {"batch": [], "check": []}
    real_batch, real_check = lr.simulate_batch, lr.ro.ensemble_check
    monkeypatch.setattr(lr, "simulate_batch", lambda runs, c, **kw: (
        seen["batch"].append(kw.get("substeps")), real_batch(runs, c, **kw))[1])
    monkeypatch.setattr(lr.ro, "ensemble_check", lambda runs, c, **kw: (
        seen["check"].append((kw.get("substeps"), kw.get("nominal") is not None)),
        real_check(runs, c, **kw))[1])
    (rec,) = lr._run_batch_records([sc], "robust-eso", off)       # chaotic: checked
    assert rec["round_off_check"] == "ensemble"
    assert seen == {"batch": [5], "check": [(5, True)]}
    lr._run_batch_records([sc], "robust-eso", ideal)
    assert seen["batch"][-1] is None
