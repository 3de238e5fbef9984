"""``ib.tune`` / ``ibvt-ctrl tune`` (``ibvt_ctrl.analysis.tuning``): the search on a planted
problem, the tuned file round trip, determinism, the constraint and the CLI's refusals.
Short protocols (one start, 25 s): the real protocol runs in ``benchmarks/bench_tune.py``."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import tomllib

from ibvt_ctrl.analysis import tuning as tu
from ibvt_ctrl.cli import main
from ibvt_ctrl.config import scenario_from_mapping, scenario_toml
from ibvt_ctrl.report.tune import tuned_file_text, write_tuning

SMALL = dataclasses.replace(tu.TuneProtocol(), grid=((2.0, 0.0),), seeds=(0,), t_final=25.0,
                            held_out_n=2, held_out_seeds=(101, 102))
SPEC = tu.CameraSpec(noise_px=0.2)


def test_log_search_finds_a_planted_optimum_and_repeats_itself():
    # A shifted quadratic bowl in 3 dimensions with its minimum inside the box.
    z_star = np.array([0.7, -1.2, 2.0])
    bounds = [(-3.0, 3.0)] * 3

    def f(z):
        return float(np.sum((np.asarray(z) - z_star) ** 2))

    a = tu.log_search(f, bounds, np.zeros(3), seed=4, max_evals=900, budget_s=60.0)
    b = tu.log_search(f, bounds, np.zeros(3), seed=4, max_evals=900, budget_s=60.0)
    assert a["evaluations"] == 900 and a["stopped_by"] == "evaluations"
    # 900 evaluations of DE (population 9) reach the bowl's bottom to 1e-2 in each z
    np.testing.assert_allclose(a["best_z"], z_star, atol=1e-2)
    assert a["best_f"] == b["best_f"] and np.array_equal(a["best_z"], b["best_z"])
    assert a["scores"] == b["scores"]


def test_log_search_stops_on_time():
    import time

    def slow(z):
        time.sleep(0.01)
        return float(np.sum((np.asarray(z) - 0.3) ** 2))

    out = tu.log_search(slow, [(-1.0, 1.0)] * 2, np.zeros(2), seed=0, max_evals=10**9,
                        budget_s=0.2)
    assert out["stopped_by"] == "time" and out["evaluations"] >= 1


def test_the_tunables_follow_the_derivative_the_defaults_take():
    # below 0.5 px the defaults take the analytic derivatives: no command filter to tune
    low, high = tu.CameraSpec(noise_px=0.2), tu.CameraSpec(noise_px=0.5)
    names = {t.name for t in tu.tunables("robust-eso", low)}
    assert "command_filter_w" not in names and "visual_bandwidth_x" in names
    assert tu.tunables("robust-eso", high) == tu.TUNABLES["robust-eso"]
    assert tu.tunables("kalman-vse", high) == tu.TUNABLES["kalman-vse"]
    assert "command_filter_w" not in {t.name for t in tu.tunables("kalman-vse", low)}
    for c in ("robust-eso", "kalman-vse"):          # (the same rule for both)
        tables = tu.candidate_tables(c, tu.default_values(c, low), low)
        assert tables["controller"]["derivative"] == "analytic"
        assert "command_filter_bandwidth" not in tables["controller"]
        tables = tu.candidate_tables(c, tu.default_values(c, high), high)
        assert tables["controller"]["derivative"] == "command-filtered"


@pytest.mark.parametrize("controller", sorted(tu.TUNABLES))
def test_candidate_file_round_trip_is_bit_for_bit(controller):
    tun = tu.TUNABLES[controller]
    rng = np.random.default_rng(1)
    values = np.array([math.exp(rng.uniform(math.log(t.bounds[0]), math.log(t.bounds[1])))
                       for t in tun])
    spec = tu.CameraSpec(noise_px=0.5, latency_frames=2, drop_prob=0.1)
    mapping = tu.scenario_mapping(controller, values, spec, SMALL)
    text = scenario_toml(mapping, "a comment")
    assert tomllib.loads(text) == mapping
    sc = scenario_from_mapping(tomllib.loads(text))
    opts, gains = sc.controller_options, sc.params.gains
    got = {"rho": gains.rho1, "Gamma1": gains.Gamma1[0][0],
           "command_filter_w": opts.command_filter_bandwidth[0],
           "command_filter_tau": opts.command_filter_bandwidth[1]}
    if controller == "robust-eso":
        got.update(visual_bandwidth_x=opts.robust.visual_bandwidth[0],
                   visual_bandwidth_y=opts.robust.visual_bandwidth[1],
                   torque_gain=opts.robust.torque_gain)
    else:
        got["target_accel_rms"] = opts.kalman.target_accel_rms
    for t, v in zip(tun, values):
        assert got[t.name] == v, t.name
    assert gains.rho2 == gains.rho1 and gains.Gamma1[0][1] == 0.0
    assert opts.camera_noise_px == 0.5 and opts.known_latency_frames == 2
    cam = sc.camera_conditions
    assert (cam.noise_px, cam.latency_frames, cam.drop_prob) == (0.5, 2, 0.1)


def test_candidate_tables_refuse_bad_values():
    with pytest.raises(ValueError, match=r"must be 7 positive numbers"):
        tu.candidate_tables("robust-eso", [1.0, 2.0])
    with pytest.raises(ValueError, match=r"controller = 'adaptive-eso' has no tunable gains"):
        tu.candidate_tables("adaptive-eso", [1.0])


@pytest.mark.parametrize("kw, match", [
    ({"noise_px": -0.1}, r"noise_px = -0.1 must be finite and >= 0"),
    ({"latency_frames": 1.5}, r"latency_frames = 1.5 must be an integer"),
    ({"drop_prob": 1.0}, r"drop_prob = 1.0 must be in \[0, 1\)"),
    ({"voltage_limit": 0.0}, r"voltage_limit = 0.0 must be > 0"),
])
def test_camera_spec_refuses(kw, match):
    with pytest.raises(ValueError, match=match):
        tu.CameraSpec(**kw)


#: The fastest corner of robust-eso's box (the y observer at 40 rad/s).
FAST = {"visual_bandwidth_x": 300.0, "visual_bandwidth_y": 40.0, "rho": 200.0,
        "command_filter_w": 400.0, "command_filter_tau": 1000.0, "Gamma1": 20.0,
        "torque_gain": 100.0}


def _fast(spec):
    return np.array([FAST[t.name] for t in tu.tunables("robust-eso", spec)])


def test_constraint_separates_stable_from_unstable_gains():
    default = tu.scenario_mapping("robust-eso", tu.default_values("robust-eso", SPEC), SPEC,
                                  SMALL)
    assert tu.latency_constraint(default, "robust-eso", SPEC) < 1.0
    # the fastest corner of the box loses stability with one frame of latency
    fast = tu.scenario_mapping("robust-eso", _fast(SPEC), SPEC, SMALL)
    assert tu.latency_constraint(fast, "robust-eso", SPEC) > 1.0


def test_objective_ranks_an_infeasible_candidate_below_any_feasible_one():
    # ρ = 200 /s and Γ1 = 20 /s, the rest the defaults: the run keeps the target, but the
    # sampled linearization with one more frame of latency is unstable (spectral radius
    # 1.20, measured 2026-12-24; the whole fast corner loses the target instead).
    obj = tu.Objective("robust-eso", SPEC, SMALL)
    names = [t.name for t in tu.tunables("robust-eso", SPEC)]
    base = dict(zip(names, tu.default_values("robust-eso", SPEC)))
    fast = {"rho": 200.0, "Gamma1": 20.0}
    infeasible = obj(np.log([fast.get(n, base[n]) for n in names]))
    default = obj(np.log(tu.default_values("robust-eso", SPEC)))
    assert infeasible >= SMALL.fail_px > default
    assert obj.history[0][1].lost == 0 and obj.history[0][2] > 1.0
    assert obj.history[1][2] < 1.0


@pytest.fixture(scope="module")
def small_result():
    return tu.tune("robust-eso", SPEC, SMALL, max_evals=5, seed=3)


def test_tune_result_is_feasible_reproducible_and_its_file_reproduces_it(small_result,
                                                                         tmp_path):
    r = small_result
    assert r.evaluations == 5 and r.stopped_by == "evaluations"
    assert r.constraint < 1.0                       # the constraint holds for the result
    assert r.tuned.objective <= min(h[3] for h in r.history)
    again = tu.tune("robust-eso", SPEC, SMALL, max_evals=5, seed=3)
    assert tuned_file_text(again) == tuned_file_text(r)     # same seed, same file
    held = tu.compare_held_out("robust-eso", {"tuned": r.mapping}, SPEC, SMALL, t_final=25.0)
    write_tuning(r, held, tmp_path, held_out_t=25.0)
    loaded = tomllib.loads((tmp_path / "tuned.toml").read_text())
    ev = tu.evaluate(loaded, "robust-eso", SPEC, SMALL)
    assert ev == r.tuned                            # the file runs what was tuned, exactly
    for name in ("report.md", "metrics.json", "convergence.png", "gains.png"):
        assert (tmp_path / name).stat().st_size > 0


def test_one_lost_run_ranks_worse_than_any_kept_set(monkeypatch):
    # 27 runs with one lost: the 95th percentile is the kept runs' alone; the objective adds
    # fail_px·(1 + lost), so the candidate ranks below every one that keeps them all.
    import types

    import ibvt_ctrl.sim.batch as batch_mod

    protocol = dataclasses.replace(tu.TuneProtocol(), t_final=25.0)
    spec = tu.CameraSpec(noise_px=0.2)

    def fake(runs, controller, **kw):
        n = len(runs)
        status = np.array(["ok"] * n, dtype=object)
        if n == 27:
            status[5] = "target_lost"
        t = np.arange(0.0, 25.0, 0.01)
        return types.SimpleNamespace(
            status=status, t=t, output_names=("u1", "u2"),
            outputs=np.zeros((t.size, n, 2)),
            metrics={"max_abs_error_px_x": np.ones(n), "max_abs_error_px_y": np.ones(n)})

    monkeypatch.setattr(batch_mod, "simulate_batch", fake)
    m = tu.scenario_mapping("robust-eso", tu.default_values("robust-eso", spec), spec, protocol)
    ev = tu.evaluate(m, "robust-eso", spec, protocol)
    assert ev.lost == 1 and ev.p95_max_error_px == 1.0 and ev.p95_kept_px == 1.0
    assert ev.objective >= protocol.fail_px * 2


def test_candidates_that_lose_alike_rank_by_the_runs_they_keep(monkeypatch):
    # 27 runs, three lost: the 95th percentile over all runs is fail_px for any candidate
    # (the 26th of 27 is lost), so it cannot tell them apart; the objective takes the kept
    # runs' percentile, so the candidate that tracks them at 2 px ranks below the one at 1 px
    # by the 1 px (the same voltage departure: zero in both).
    import types

    import ibvt_ctrl.sim.batch as batch_mod

    protocol = dataclasses.replace(tu.TuneProtocol(), t_final=25.0)
    spec = tu.CameraSpec(noise_px=0.2)
    kept_error = [1.0]

    def fake(runs, controller, **kw):
        n = len(runs)
        status = np.array(["ok"] * n, dtype=object)
        if n == 27:
            status[[2, 11, 20]] = "target_lost"
        t = np.arange(0.0, 25.0, 0.01)
        err = np.full(n, kept_error[0])
        return types.SimpleNamespace(
            status=status, t=t, output_names=("u1", "u2"), outputs=np.zeros((t.size, n, 2)),
            metrics={"max_abs_error_px_x": err, "max_abs_error_px_y": err})

    monkeypatch.setattr(batch_mod, "simulate_batch", fake)
    m = tu.scenario_mapping("robust-eso", tu.default_values("robust-eso", spec), spec, protocol)
    good = tu.evaluate(m, "robust-eso", spec, protocol)
    kept_error[0] = 2.0
    worse = tu.evaluate(m, "robust-eso", spec, protocol)
    assert good.lost == worse.lost == 3
    assert good.p95_max_error_px == worse.p95_max_error_px == protocol.fail_px
    assert (good.p95_kept_px, worse.p95_kept_px) == (1.0, 2.0)
    assert worse.objective - good.objective == pytest.approx(1.0, abs=1e-12)
    assert good.objective >= protocol.fail_px * 4        # (any loss still ranks worst)


def test_tune_refuses_bad_budgets():
    with pytest.raises(ValueError, match=r"max_evals = 0 must be an integer >= 1"):
        tu.tune("robust-eso", SPEC, SMALL, max_evals=0)
    with pytest.raises(ValueError, match=r"budget_s = -1.0 must be > 0"):
        tu.tune("robust-eso", SPEC, SMALL, budget_s=-1.0)


@pytest.mark.parametrize("argv, match", [
    (["--controller", "robust-eso", "--noise-px", "-1"], "noise_px = -1.0 must be"),
    (["--controller", "adaptive-eso"], "tunable controllers are kalman-vse, robust-eso"),
    (["--controller", "robust-eso", "--scenario", "paper"], "tuning runs the robot scenario"),
])
def test_cli_tune_refuses_with_one_line_and_status_2(argv, match, tmp_path, capsys):
    assert main(["tune", *argv, "--out", str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0]


def test_cli_tune_refuses_an_unwritable_out(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["tune", "--controller", "robust-eso", "--out", str(blocker)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is a file; expected a folder" in err[0]


def test_cli_tune_reads_the_camera_from_a_scenario_file(tmp_path, capsys):
    f = tmp_path / "cam.toml"
    f.write_text('base = "robot"\n[camera_conditions]\nnoise_px = 0.3\nlatency_frames = 1\n'
                 '[controller]\nvoltage_limit = 24.0\n')
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "robot"\n[camera_conditions]\nquantize = true\n')
    assert main(["tune", "--controller", "robust-eso", "--scenario", str(bad),
                 "--out", str(tmp_path / "o")]) == 2
    assert "tuning takes noise_px, latency_frames and drop_prob only" in capsys.readouterr().err
    from ibvt_ctrl.cli import _tune_spec, build_parser

    args = build_parser().parse_args(["tune", "--controller", "robust-eso", "--scenario",
                                      str(f), "--out", str(tmp_path / "o")])
    spec, base = _tune_spec(args)
    assert spec == tu.CameraSpec(noise_px=0.3, latency_frames=1, voltage_limit=24.0)
    assert "camera_conditions" not in base
