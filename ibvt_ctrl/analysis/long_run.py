"""Beyond the paper's 20 s window: long runs, real voltage limits, the robust-eso ablation,
start grids and the mismatch Monte Carlo (``docs/robust.md``).

Every function runs the sampled engine (compiled by default) and returns plain numbers
(JSON-friendly dicts) with, where asked, the :class:`~ibvt_ctrl.sim.result.SimulationResult`.
A run that diverges or loses the target is recorded with when and why, not raised.
"""
from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np

from ..errors import IbvtError
from ..laws.options import ControllerOptions
from ..laws.robust import MODIFICATIONS, ROBUST_DEFAULTS, RobustTuning
from ..model.robot import coriolis_torque
from ..scenario import Scenario, paper_scenario, robot_scenario
from ..sim.batch import simulate_batch
from ..sim.engines import simulate, start_perturbation
from . import roundoff as ro
from .robustness import perturb_parameters

__all__ = ["TARGET_X_PX", "TARGET_Y_PX", "window_table", "growth_check", "saturated_fraction",
           "long_run_record", "long_run_runs", "ablation_variants", "ablation_runs", "ablation_grid",
           "robot_grid", "initial_point_grid", "mismatch_samples", "motor_gain_factor",
           "MISMATCH_SEEDS", "BATCH_SUBSTEPS", "batch_substeps", "voltage_needed", "mismatch_check",
           "delta_max_sweep", "operating_point_margins",
           "visual_observer_lag", "AT_THE_LIMIT", "NEAR_LOSS_PX", "worst_error", "kept_within",
           "lost_any"]

#: The accuracy robust-eso is asked for after 20 s (the robust-eso issue's targets) [px].
TARGET_X_PX, TARGET_Y_PX = 2.5, 0.3


def window_table(res, window_s: float) -> list:
    """Per window of ``window_s`` [s]: worst |e_x|, |e_y| [px], peak |u| [V], largest δ̂
    [m/s] and ‖d̂‖ [N·m/s] (where the controller has them)."""
    t = res.t
    e = np.abs(res.e1_px)
    u = np.abs(res.stack(("u1", "u2")))
    has_delta = "delta_hat1" in res.signals
    has_d = "d_hat1" in res.signals
    rows = []
    for t0 in np.arange(0.0, res.scenario.t_final - 1e-9, window_s):
        sel = (t >= t0 - 1e-12) & (t < t0 + window_s - 1e-12)
        if not sel.any():
            continue
        row = {"t0_s": float(t0), "max_abs_error_px_x": float(e[sel, 0].max()),
               "max_abs_error_px_y": float(e[sel, 1].max()),
               "max_abs_voltage_V": float(u[sel].max())}
        if has_delta:
            row["delta_hat_max"] = [float(res["delta_hat1"][sel].max()),
                                    float(res["delta_hat2"][sel].max())]
        if has_d:
            row["d_hat_norm_max"] = float(np.hypot(res["d_hat1"][sel], res["d_hat2"][sel]).max())
        rows.append(row)
    return rows


def growth_check(res, t_from: float = 20.0, early_s: float = 100.0, late_s: float = 100.0,
                 factor: float = 1.2, slack_px: float = 0.1) -> dict:
    """No growth: worst |e_x| over the last ``late_s`` [s] against ``factor`` × the worst
    over ``[t_from, t_from + early_s]`` plus ``slack_px`` (the robust-eso targets: 1.2 and
    0.1 px over 20–120 s and the last 100 s)."""
    t, ex = res.t, np.abs(res.e1_px[:, 0])
    early = ex[(t >= t_from - 1e-12) & (t <= t_from + early_s + 1e-12)]
    late = ex[t >= t[-1] - late_s - 1e-12]
    e_max, l_max = float(early.max()), float(late.max())
    return {"early_px": e_max, "late_px": l_max, "limit_px": factor * e_max + slack_px,
            "no_growth": bool(l_max <= factor * e_max + slack_px)}


def saturated_fraction(res, limit: float | None, t_from: float = 0.0) -> float:
    """Fraction of samples from ``t_from`` [s] with either voltage at the limit."""
    if limit is None:
        return 0.0
    sel = res.t >= t_from - 1e-12
    u = np.abs(res.stack(("u1", "u2"))[sel])
    return float(np.mean(np.any(u >= limit * (1.0 - 1e-9), axis=1)))


def _failure(exc: IbvtError) -> dict:
    return {"completed": False, "error_type": type(exc).__name__,
            "error_time_s": getattr(exc, "t", None), "error": str(exc).split(";")[0]}


def long_run_record(scenario: Scenario, controller: str, options: ControllerOptions | None,
                    *, t_from: float = 20.0, window_s: float = 10.0, keep: bool = False,
                    **engine_kwargs) -> dict:
    """One long run summarised: steady worst errors from ``t_from``, the growth check, the
    saturated fraction, peak voltages, δ̂ at the end and per-window worst values."""
    opts = scenario.options_for_run(options)
    try:
        res = simulate(scenario, controller, options=opts, **engine_kwargs)
    except IbvtError as exc:
        rec = {"controller": controller, **_failure(exc), "result": None}
        t_fail = rec["error_time_s"]
        upto = None if t_fail is None else window_s * np.floor(t_fail / window_s)
        if upto is not None and upto >= window_s:
            # the same run up to the last whole window before the failure, for its windows
            part = simulate(scenario.replace(t_final=float(upto), steady_state_from=None),
                            controller, options=opts, **engine_kwargs)
            rec["windows"] = window_table(part, window_s)
            rec["windows_until_s"] = float(upto)
        return rec
    ss = res.t >= t_from - 1e-12
    e = np.abs(res.e1_px[ss])
    u = np.abs(res.stack(("u1", "u2")))
    rec = {"controller": controller, "completed": True, "t_from_s": float(t_from),
           "max_abs_error_px": [float(e[:, 0].max()), float(e[:, 1].max())],
           "max_abs_voltage_V": float(u.max()),
           "max_abs_voltage_ss_V": float(u[ss].max()),
           "saturated_fraction_ss": saturated_fraction(res, opts.voltage_limit, t_from),
           "windows": window_table(res, window_s)}
    if res.t[-1] - t_from > 200.0:
        rec["growth"] = growth_check(res, t_from)
    if "delta_hat1" in res.signals:
        rec["delta_hat_final"] = [float(res["delta_hat1"][-1]), float(res["delta_hat2"][-1])]
        rec["delta_hat_max"] = [float(res["delta_hat1"].max()), float(res["delta_hat2"].max())]
    rec["meets_targets"] = bool(rec["max_abs_error_px"][0] <= TARGET_X_PX
                                and rec["max_abs_error_px"][1] <= TARGET_Y_PX)
    rec["result"] = res if keep else None
    return rec


def long_run_runs(t_final: float = 600.0, limits=(None, 12.0),
                  controllers=("backstepping", "adaptive-eso", "robust-eso"),
                  base: Scenario | None = None, window_s: float = 10.0) -> list:
    """The paper scenario (its own, no field-of-view limit) for ``t_final`` [s] with each
    voltage limit [V] (None: the paper's ideal source) and controller; results kept."""
    base = (base or paper_scenario()).replace(t_final=t_final)
    out = []
    for lim in limits:
        for c in controllers:
            rec = long_run_record(base, c, ControllerOptions(camera_noise_px=0.0, voltage_limit=lim),
                                  t_from=min(20.0, 0.25 * t_final), window_s=window_s,
                                  keep=True)
            rec["limit_V"] = lim
            out.append(rec)
    return out


def ablation_variants() -> list:
    """``(label, controller, ControllerOptions changes)``: robust-eso, each modification
    switched from its default in turn, and the paper's adaptive-eso (all off)."""
    rows = [("robust-eso (all defaults)", "robust-eso", {})]
    for name in MODIFICATIONS:
        on = ROBUST_DEFAULTS[name]
        rows.append((f"{name} {'off' if on else 'on'}", "robust-eso", {name: not on}))
    rows.append(("adaptive-eso (the paper's design)", "adaptive-eso", {}))
    return rows


def ablation_runs(scenario: Scenario, limit: float | None = 12.0, t_from: float = 20.0) -> list:
    """Each :func:`ablation_variants` row on ``scenario`` with the voltage ``limit`` [V]."""
    out = []
    for label, ctrl, changes in ablation_variants():
        rec = long_run_record(scenario, ctrl, ControllerOptions(camera_noise_px=0.0, voltage_limit=limit, **changes),
                              t_from=t_from)
        rec.update(label=label, changes=changes)
        out.append(rec)
    return out


def ablation_grid(t_final: float = 600.0, limit: float = 12.0,
                  mismatch_seeds=((20240606, 12), (3, 20)), mismatch_t_final: float = 200.0,
                  threshold_px: float = 5.0) -> list:
    """Each :func:`ablation_variants` row on the robot scenario's nine starts
    (:func:`robot_grid`'s) and on mismatched plants (:func:`mismatch_samples`, ``mismatch_t_final``
    [s]), with the voltage ``limit`` [V]: the worst robot errors and how many starts meet
    the targets; the share of plants within ``threshold_px``."""
    starts = [(d, x) for d in (1.0, 2.0, 3.0) for x in (-150.0, 0.0, 150.0)]
    robots = [robot_scenario(d, x, t_final=t_final) for d, x in starts]
    plants = [sc.replace(t_final=mismatch_t_final,
                         steady_state_from=min(20.0, 0.25 * mismatch_t_final))
              for sc, _ in mismatch_samples(0.3, mismatch_seeds, paper_scenario())]
    out = []
    for label, ctrl, changes in ablation_variants():
        opts = ControllerOptions(camera_noise_px=0.0, voltage_limit=limit, **changes)
        rob = _batch_records(robots, ctrl, opts)
        done = [r for r in rob if r["completed"]]
        mc = _batch_records(plants, ctrl, opts)
        out.append({"label": label, "changes": changes,
                    "robot_starts_meeting_targets": sum(bool(r.get("meets_targets"))
                                                        for r in rob),
                    "robot_starts": len(rob), "robot_failed": sum(lost_any(r) for r in rob),
                    "robot_worst_px": ([max(worst_error(r)[0] for r in done),
                                        max(worst_error(r)[1] for r in done)]
                                       if done else None),
                    "robot_round_off_chaotic": sum(bool(r["round_off_chaotic"]) for r in rob),
                    "mismatch_plants": len(mc), "mismatch_t_final_s": mismatch_t_final,
                    "mismatch_within_rate": sum(kept_within(r, threshold_px)
                                                for r in mc) / len(mc),
                    "mismatch_round_off_chaotic": sum(bool(r["round_off_chaotic"])
                                                      for r in mc)})
    return out


#: Records of the last batches (by scenarios, controller and the options each run gets):
#: the studies run some batches twice (robust-eso and adaptive-eso on the robot starts in
#: the ablation grid and in the robot grid); a batch is deterministic, so the second is
#: the first's records.
_RECENT_BATCHES: dict = {}
_RECENT_BATCHES_SIZE = 64


def _batch_records(scenarios, controller, options=None) -> list:
    scenarios = tuple(scenarios)
    key = (scenarios, controller, tuple(sc.options_for_run(options) for sc in scenarios),
           BATCH_SUBSTEPS, start_perturbation())
    if key not in _RECENT_BATCHES:
        _RECENT_BATCHES[key] = _run_batch_records(scenarios, controller, options)
        while len(_RECENT_BATCHES) > _RECENT_BATCHES_SIZE:
            _RECENT_BATCHES.pop(next(iter(_RECENT_BATCHES)))
    return copy.deepcopy(_RECENT_BATCHES[key])


#: RK4 substeps per camera frame of the batch records whose runs all have a voltage limit
#: (:func:`batch_substeps`; the robot grid, the starts, the ablation's columns and the
#: mismatch check's ±12 V rows): 2 ms steps at 10 ms, against the engines' 1 ms. On the
#: robust-eso study's 24 batches (2026-12-24, ``docs/performance.md``) the runs at ±12 V that
#: settle agree with 1 ms steps to 2.1e-9 px (robust-eso's robot grid) … 5.2e-3 px (the
#: backstepping baseline on the mismatched plants), and no status changed; the loop takes 35 %
#: less time (nine 600 s runs on one thread: 1.16 → 0.76 s). With the ideal supply the
#: voltages reach thousands of volts and 2 ms steps are not fine enough: settled runs moved by
#: up to 5.0 px (adaptive-eso) and 0.14 px (robust-eso), and one run's status changed, so those
#: keep 1 ms. A round-off-chaotic run is another member of its range
#: (``docs/reproducibility.md``).
BATCH_SUBSTEPS = 5


def batch_substeps(scenarios, options=None) -> int | None:
    """The RK4 substeps of a batch record's runs: :data:`BATCH_SUBSTEPS` when every run has
    a voltage limit, else None (the engines' 1 ms steps)."""
    limited = all(sc.options_for_run(options).voltage_limit is not None for sc in scenarios)
    return BATCH_SUBSTEPS if limited else None


#: A run whose voltage reaches this fraction of its limit after the steady-state start may
#: limit-cycle against it, and is checked for round-off chaos (:func:`_run_batch_records`).
AT_THE_LIMIT = 1.0 - 1e-9
#: A run whose steady-state error passes this [px] nearly lost the target, and is checked
#: whatever its supply (:data:`~ibvt_ctrl.analysis.roundoff.NEAR_LOSS_PX`).
NEAR_LOSS_PX = ro.NEAR_LOSS_PX


def _run_batch_records(scenarios, controller, options=None) -> list:
    """One record per run, checked for round-off chaos where it can be chaotic.

    A run that stays within its voltage limit after the steady-state start and keeps its
    error under :data:`NEAR_LOSS_PX` settles: its metrics differ between machines by
    round-off (``docs/reproducibility.md``), and it is recorded ``round_off_chaotic: false``
    as ``"settled"``. A run that loses the target, nearly loses it, or whose voltage reaches
    the limit in the window, is rerun with its start moved by
    ±1e-12·|s| (:func:`~ibvt_ctrl.analysis.roundoff.ensemble_check`): its record gets the
    ensemble's verdict, its range (``round_off_ensemble``) and ``ensemble_max_abs_error_px`` (the
    worst over the members that kept the target), which the studies' worst errors and
    success rates take (:func:`worst_error`, :func:`kept_within`)."""
    scenarios = list(scenarios)
    substeps = batch_substeps(scenarios, options)
    res = simulate_batch(scenarios, controller, options=options, substeps=substeps)
    out = []
    suspects = []
    for i in range(len(scenarios)):
        f = res.failures[i]
        limit = scenarios[i].options_for_run(options).voltage_limit
        if f is not None:
            out.append({"completed": False, "error_type": f.error_type,
                        "error_time_s": f.t, "error": f.condition})
            suspects.append(i)
            continue
        ex, ey = (float(res.metrics[k][i]) for k in ("max_abs_error_px_x",
                                                      "max_abs_error_px_y"))
        u_ss = float(res.metrics["max_abs_voltage_ss_V"][i])
        out.append({"completed": True, "max_abs_error_px": [ex, ey],
                    "max_abs_voltage_V": float(res.metrics["max_abs_voltage_V"][i]),
                    "meets_targets": bool(ex <= TARGET_X_PX and ey <= TARGET_Y_PX)})
        if (limit is not None and u_ss >= AT_THE_LIMIT * limit) or max(ex, ey) > NEAR_LOSS_PX:
            suspects.append(i)
        else:
            out[-1].update(round_off_chaotic=False, round_off_check="settled")
    if suspects:
        checked = ro.ensemble_check([scenarios[i] for i in suspects], controller,
                                    options=options, substeps=substeps,
                                    nominal=(res, suspects))
        for i, row in zip(suspects, checked):
            mx, my = row["max_abs_error_px_x"], row["max_abs_error_px_y"]
            rec = out[i]
            rec.update(round_off_chaotic=bool(row["chaotic"]), round_off_check="ensemble",
                       round_off_ensemble={"x": mx.as_dict(), "y": my.as_dict()},
                       ensemble_lost=mx.lost, ensemble_members=mx.members)
            if mx.lost < mx.members:
                rec["ensemble_max_abs_error_px"] = [mx.high, my.high]
            if rec["completed"]:            # (the targets met by every member)
                rec["meets_targets"] = bool(mx.lost == 0 and mx.high <= TARGET_X_PX
                                            and my.high <= TARGET_Y_PX)
    return out


def worst_error(rec) -> list | None:
    """The worst max |e_x|, |e_y| [px] of a record of :func:`_run_batch_records`: over its
    ensemble where it was checked, its own otherwise (None for a run every member lost)."""
    if "ensemble_max_abs_error_px" in rec:
        return rec["ensemble_max_abs_error_px"]
    return rec.get("max_abs_error_px")


def lost_any(rec) -> bool:
    """The run lost the target, or a member of its ensemble did where it was checked."""
    return (not rec["completed"]) or rec.get("ensemble_lost", 0) > 0


def kept_within(rec, threshold_px: float) -> bool:
    """The run kept the target within ``threshold_px`` on both axes, in every member of its
    ensemble where it was checked."""
    return not lost_any(rec) and max(worst_error(rec)) <= threshold_px


def robot_grid(t_final: float = 600.0, distances=(1.0, 2.0, 3.0), x0s=(-150.0, 0.0, 150.0),
               controllers=("backstepping", "adaptive-eso", "robust-eso")) -> list:
    """The ``robot`` scenario from each start (target ``distance`` [m] away at image column
    ``x0`` [px]), each controller with the scenario's ±12 V options (robust-eso told its
    camera is ideal: the ideal-camera design, ``docs/real-camera.md``); errors from the
    scenario's steady-state start (20 s for horizons over 20 s)."""
    starts = [(d, x) for d in distances for x in x0s]
    scs = [robot_scenario(d, x, t_final=t_final) for d, x in starts]
    out = []
    for c in controllers:       # (the scenario's ±12 V; robust-eso's ideal-camera design)
        opts = replace(scs[0].controller_options, camera_noise_px=0.0)
        for (d, x), rec in zip(starts, _batch_records(scs, c, opts)):
            out.append({"controller": c, "distance_m": d, "x0_px": x, **rec})
    return out


def initial_point_grid(t_final: float = 600.0, limit: float = 12.0,
                       xs=(-200.0, -100.0, 0.0, 100.0, 200.0), ys=(30.0, 100.0, 200.0),
                       controller: str = "robust-eso") -> list:
    """The paper scenario from initial image points across the image below the horizon
    (|x| ≤ 200 px, y > 0) with the voltage ``limit`` [V]; errors from the quarter of the
    horizon or 20 s, whichever is earlier."""
    pts = [(x, y) for y in ys for x in xs]
    base = paper_scenario(t_final=t_final, steady_state_from=min(20.0, 0.25 * t_final))
    scs = [base.replace(s0_px=p) for p in pts]
    recs = _batch_records(scs, controller, ControllerOptions(camera_noise_px=0.0, voltage_limit=limit))
    return [{"s0_px": list(p), **r} for p, r in zip(pts, recs)]


def mismatch_samples(level: float = 0.3, seeds=((20240606, 12), (3, 20), (11, 20)),
                     base: Scenario | None = None) -> list:
    """Plants perturbed at ±``level`` (:func:`~ibvt_ctrl.analysis.robustness.perturb_parameters`)
    for each ``(seed, n)``, as ``(scenario, factors)`` with the nominal model
    (``model_params``). The default seeds: the ``mismatch`` study's ±30 % samples (seed
    20240606, 12 samples) and 40 others."""
    base = base or paper_scenario()
    out = []
    for seed, n in seeds:
        rng = np.random.default_rng(seed)
        for i in range(int(n)):
            true_p, factors = perturb_parameters(base.params, rng, level)
            out.append((base.replace(params=true_p, model_params=base.controller_params,
                                     name=f"{base.name}-mc{seed}-{i}"), factors))
    return out


def motor_gain_factor(params, model, omega: float) -> float:
    """The largest factor, over the two motors, by which the true motor's voltage-to-torque
    gain ``K2/(jω + R)`` at ``omega`` [rad/s] exceeds the model's: the number to set
    against the loop's gain margin at the voltages."""
    K2, R = np.asarray(params.motor.K2), np.asarray(params.motor.R)
    K2m, Rm = np.asarray(model.motor.K2), np.asarray(model.motor.R)
    return float(np.max((K2 / K2m) * np.abs(1j * omega + Rm) / np.abs(1j * omega + R)))


#: Seeds and sizes of the mismatch check: the ``mismatch`` study's ±30 % samples (seed
#: 20240606, 12 plants) and 90 others; the first 52 were the design set of robust-eso's
#: tuning, the last 50 (seeds 101, 202) were held out (``docs/robust.md``).
MISMATCH_SEEDS = ((20240606, 12), (3, 20), (11, 20), (101, 25), (202, 25))


def _reference_motion(reference) -> tuple:
    """What :func:`voltage_needed` reads of the reference run, the same for every plant:
    its times, the robot's (ν, ω), and ε(t), d(t)."""
    sc, t = reference.scenario, reference.t
    vel = reference.stack(("w1", "w2")) @ sc.controller_params.robot.J_bar_matrix.T
    return t, vel, sc.eps(t), sc.d(t)


def voltage_needed(reference, params, t_from: float = 20.0, *, motion=None) -> float:
    """The largest motor voltage [V] a plant with ``params`` needs from ``t_from`` [s] to
    move the camera as it moves in ``reference`` (a run on the nominal plant), inverting
    eqs. 5, 13 and 14 along it: the robot's (ν, ω) of the reference run, ϖ = J̄⁻¹(ν, ω) with
    this plant's wheels, τ = M̄(ϖ̇ - ε) + C̄ϖ, u = K2⁻¹(τ̇ + Rτ + K1ϖ - d). Above the
    supply's limit, no controller tracks that plant as the reference run does.
    ``motion``: :func:`_reference_motion` of ``reference``, for many plants computed once."""
    t, vel, eps, d = _reference_motion(reference) if motion is None else motion
    w = vel @ np.linalg.inv(params.robot.J_bar_matrix).T
    cw = np.stack(coriolis_torque(w[:, 0], w[:, 1], params.robot.coriolis_coeff), axis=-1)
    tau = (np.gradient(w, t, axis=0) - eps) @ params.robot.M_matrix.T + cw
    R, K1, K2 = params.motor.diagonals
    u = (np.gradient(tau, t, axis=0) + R * tau + K1 * w - d) / K2
    return float(np.max(np.abs(u[t >= t_from - 1e-12])))


def mismatch_check(level: float = 0.3, seeds=MISMATCH_SEEDS, t_final: float = 600.0,
                   limit: float = 12.0, threshold_px: float = 5.0,
                   controllers=("backstepping", "adaptive-eso", "robust-eso"),
                   baseline_t_final: float = 60.0, omega: float = 25.0,
                   ideal_t_final: float | None = None) -> dict:
    """Plant/model mismatch Monte Carlo on the paper scenario (:func:`mismatch_samples`),
    every controller with the voltage ``limit`` [V] and with the ideal supply: per
    controller and supply the share of samples within ``threshold_px`` from
    ``min(20 s, a quarter of the horizon)``, the
    failures, median and worst errors; per sample its factors, its
    :func:`motor_gain_factor` at ``omega``, the :func:`voltage_needed` to track it as
    robust-eso tracks the nominal plant, and the errors; the share within the threshold
    among the plants that need no more than ``limit``. robust-eso runs ``t_final`` [s]
    (with the ideal supply ``min(t_final, ideal_t_final)`` when that is given), the others
    ``min(t_final, baseline_t_final)`` (their result is plain well before: they diverge or
    stay far above the threshold). Each summary row gives its horizon (``t_final_s``)."""
    samples = mismatch_samples(level, seeds, paper_scenario())
    nominal = paper_scenario(t_final=t_final, steady_state_from=min(20.0, 0.25 * t_final))
    reference = simulate(nominal, "robust-eso", options=ControllerOptions(camera_noise_px=0.0, voltage_limit=limit))
    motion = _reference_motion(reference)
    need = [voltage_needed(reference, sc.params, min(20.0, 0.25 * t_final), motion=motion)
            for sc, _ in samples]
    summary, per_run = {}, {}
    for c in controllers:
        for lim in (limit, None):
            T = t_final if c == "robust-eso" else min(t_final, baseline_t_final)
            if c == "robust-eso" and lim is None and ideal_t_final is not None:
                T = min(t_final, ideal_t_final)
            scs = [sc.replace(t_final=T, steady_state_from=min(20.0, 0.25 * T))
                   for sc, _ in samples]
            recs = _batch_records(scs, c, ControllerOptions(camera_noise_px=0.0, voltage_limit=lim))
            key = f"{c}, " + ("ideal supply" if lim is None else f"±{lim:g} V")
            done = [r for r in recs if r["completed"]]
            errs = [max(worst_error(r)) for r in done]
            summary[key] = {
                "controller": c, "limit_V": lim, "runs": len(recs), "t_final_s": T,
                "within_rate": sum(kept_within(r, threshold_px) for r in recs) / len(recs),
                "round_off_chaotic": sum(bool(r["round_off_chaotic"]) for r in recs),
                "failed": sum(lost_any(r) for r in recs),
                "median_error_px": float(np.median(errs)) if errs else None,
                "worst_error_px": float(np.max(errs)) if errs else None}
            per_run[key] = recs
    rows = []
    for i, (sc, factors) in enumerate(samples):
        rows.append({"sample": sc.name, "factors": factors,
                     "motor_gain_factor": motor_gain_factor(sc.params, sc.controller_params,
                                                            omega),
                     "voltage_needed_V": need[i],
                     **{k: v[i] for k, v in per_run.items()}})
    for key, v in summary.items():
        feasible = [r[key] for r in rows if r["voltage_needed_V"] <= limit]
        v["feasible_plants"] = len(feasible)
        v["within_rate_feasible"] = (sum(kept_within(r, threshold_px) for r in feasible)
                                     / len(feasible) if feasible else None)
    return {"level": level, "seeds": [list(s) for s in seeds], "n": len(samples),
            "nominal_voltage_needed_V": voltage_needed(reference, nominal.params,
                                                       min(20.0, 0.25 * t_final),
                                                       motion=motion),
            "threshold_px": threshold_px, "limit_V": limit, "omega": omega,
            "summary": summary, "runs": rows}


def delta_max_sweep(scenario: Scenario, values=(1.0, 2.0, 4.0, 8.0), limit: float = 12.0,
                    t_from: float = 20.0) -> list:
    """robust-eso on ``scenario`` with each projection bound δ_max [m/s] (both
    components): how the result depends on it."""
    out = []
    for v in values:
        o = ControllerOptions(camera_noise_px=0.0, voltage_limit=limit, robust=RobustTuning(delta_max=(v, v)))
        rec = long_run_record(scenario, "robust-eso", o, t_from=t_from)
        rec["delta_max"] = float(v)
        out.append(rec)
    return out


def operating_point_margins(controller: str, delta_hat=None, scenario: Scenario | None = None,
                            omega=None) -> dict:
    """The continuous closed loop linearized at s = s_d with δ̂ frozen at ``delta_hat``
    [m/s] (:mod:`~ibvt_ctrl.analysis.linear`): slowest and fastest poles, stability,
    loop-at-a-time gain and phase margins at the voltages, the MIMO disk margin, the
    equal-delay margin at the voltages and the camera-latency margin [ms]."""
    from . import linear as lin
    from . import margins as mg

    omega = np.logspace(-2, 4, 1500) if omega is None else np.asarray(omega, dtype=float)
    op = lin.operating_point(scenario, controller, delta_hat=delta_hat)
    poles = lin.closed_loop_poles(op)
    blocks = lin.linear_blocks(scenario, controller, delta_hat=delta_hat)
    voltages = ("u1", "u2")
    lat = mg.loop_at_a_time(blocks, voltages, omega=omega)
    Lu = mg.balanced_loop_response(blocks, voltages, omega=omega)
    slow = lin.slowest_pole(poles)
    fast = poles[np.argmin(poles.real)]
    return {"controller": controller, "delta_hat": [float(v) for v in op.delta_hat],
            "n_states": int(poles.size), "stable": bool(np.all(poles.real < 0)),
            "slowest_pole": [float(slow.real), float(slow.imag)],
            "fastest_pole": [float(fast.real), float(fast.imag)],
            "loop_at_a_time": {k: v.as_dict() for k, v in lat.items()},
            "disk_voltages": mg.disk_margin(Lu, omega),
            "mimo_delay_ms": mg.mimo_delay_margin(blocks, voltages),
            "camera_latency_ms": mg.camera_latency_margin(blocks)}


def visual_observer_lag(rho: float, omega: float) -> float:
    """|η̃/η| of the visual ESO at a target-motion frequency ``omega`` [rad/s]: the error
    transfer ``s(s + 2ρ)/(s + ρ)²`` of the extended state (about 2ω/ρ for ω ≪ ρ)."""
    s = 1j * float(omega)
    return float(abs(s * (s + 2.0 * rho) / (s + rho) ** 2))
