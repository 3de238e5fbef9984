"""Studies ``long-run`` (ten minutes of the paper scenario, ideal supply and ±12 V) and
``robust-eso`` (the ablation of robust-eso's modifications, the ``robot`` start grid, the
paper scenario from starts across the image, and the ±30 % mismatch Monte Carlo)."""
from __future__ import annotations

import numpy as np

from ..analysis import long_run as lr
from ..analysis import lyapunov as ly
from ..analysis import roundoff as ro
from ..laws import camera_rule
from ..laws.eso import DiscreteESO
from ..laws.options import ControllerOptions
from ..plotting.long_run import long_run_figure, robot_run_figure
from ..scenario import paper_scenario, robot_scenario
from ..sim.engines import simulate
from .framework import StudyOutput, register_study

__all__ = ["run_long_run_study", "run_robust_study"]


def _f(v, nd=2):
    return "—" if v is None else f"{v:.{nd}f}"


def _chaotic_range(rec):
    """The x and y :class:`~ibvt_ctrl.analysis.roundoff.EnsembleMetric` of a round-off
    chaotic record (its ``ensemble`` from ``roundoff.ensemble_check``, or the
    ``round_off_ensemble`` of an ``analysis.long_run`` grid record); None otherwise."""
    ens = rec.get("ensemble")
    if ens is not None and ens["chaotic"]:
        return ens["max_abs_error_px_x"], ens["max_abs_error_px_y"]
    grid = rec.get("round_off_ensemble")
    if grid is not None and rec.get("round_off_chaotic"):
        return tuple(ro.EnsembleMetric(d["value"], d["low"], d["high"], d["round_off_chaotic"],
                                       d["ensemble_lost"], rec["ensemble_members"])
                     for d in (grid["x"], grid["y"]))
    return None


def _outcome(rec):
    chaotic = _chaotic_range(rec)       # shown as the ensemble's range (analysis.roundoff)
    if chaotic is not None:
        ex, ey = chaotic
        if not rec["completed"]:
            return (f"**{rec['error_type']}** at {_f(rec['error_time_s'], 1)} s; round-off "
                    f"chaotic: {ex.lost} of the {ex.members} members of its ensemble fail")
        return f"{ro.range_text(ex, 1)} / {ro.range_text(ey, 2)}"
    if not rec["completed"]:
        return f"**{rec['error_type']}** at {_f(rec['error_time_s'], 1)} s"
    return f"{rec['max_abs_error_px'][0]:.2f} / {rec['max_abs_error_px'][1]:.3f}"


def _check_ensembles(recs, base, ss) -> int:
    """Each run rerun with its start moved by ±1e-12 (:mod:`~ibvt_ctrl.analysis.roundoff`,
    the error window from ``ss``); the ensemble goes into the record. Returns how many runs
    are round-off chaotic."""
    sc = base.replace(steady_state_from=ss)
    n = 0
    for r in recs:
        r["ensemble"] = ro.ensemble_check([sc], r["controller"], options=ControllerOptions(
            camera_noise_px=0.0, voltage_limit=r["limit_V"]))[0]
        n += bool(r["ensemble"]["chaotic"])
    return n


def _ensemble_dict(rec):
    ens = rec.get("ensemble") or {}
    return {k: v.as_dict() for k, v in ens.items() if isinstance(v, ro.EnsembleMetric)}


def _dhat_late(recs, controller, t_from):
    vals = [max(x["d_hat_norm_max"] for x in r["windows"] if x["t0_s"] >= t_from - 1e-9)
            for r in recs if r["controller"] == controller and r.get("windows")
            and "d_hat_norm_max" in r["windows"][0]]
    return f"{max(vals):.3g}" if vals else "—"


def _dhat(rec, t_from):
    w = rec.get("windows") or []
    if not w or "d_hat_norm_max" not in w[0]:
        return "—"
    late = [x["d_hat_norm_max"] for x in w if x["t0_s"] >= t_from - 1e-9]
    return f"{w[0]['d_hat_norm_max']:.3g} / {max(late):.3g}" if late else "—"


def _strip(rec):
    out = {k: v for k, v in rec.items() if k not in ("result", "ensemble")}
    if "ensemble" in rec:
        out["round_off_chaotic"] = bool(rec["ensemble"]["chaotic"])
        out["ensemble"] = _ensemble_dict(rec)
    return out


@register_study("long-run", "Ten minutes of the paper scenario: drift, voltage limits")
def run_long_run_study(quick: bool = False) -> StudyOutput:
    t_final = 60.0 if quick else 600.0
    window = 6.0 if quick else 10.0
    recs = lr.long_run_runs(t_final, window_s=window)
    ss = min(20.0, 0.25 * t_final)       # the steady-state start of long_run_runs
    n_chaotic = _check_ensembles(recs, paper_scenario(t_final=t_final), ss)
    lines = [f"| controller | supply | max \\|e_x\\| / \\|e_y\\| from {ss:g} s [px] | no growth (last 100 s vs 20–120 s) | peak \\|u\\| [V] | steady peak \\|u\\| [V] | saturated after {ss:g} s | δ̂ at end [m/s] | max δ̂ [m/s] | max ‖d̂‖, first window / after {ss:g} s [N·m/s] |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in recs:
        sup = "ideal" if r["limit_V"] is None else f"±{r['limit_V']:g} V"
        if not r["completed"]:
            lines.append(f"| {r['controller']} | {sup} | {_outcome(r)} | | | | | | | |")
            continue
        g = r.get("growth")
        gtxt = "—" if g is None else (f"{'yes' if g['no_growth'] else '**no**'} "
                                      f"({g['late_px']:.2f} vs {g['early_px']:.2f} px)")
        dh = r.get("delta_hat_final")
        dm = r.get("delta_hat_max")
        lines.append(f"| {r['controller']} | {sup} | {_outcome(r)} | {gtxt} | "
                     f"{r['max_abs_voltage_V']:.4g} | {r['max_abs_voltage_ss_V']:.3g} | "
                     f"{100 * r['saturated_fraction_ss']:.1f} % | "
                     f"{'—' if dh is None else f'{dh[0]:.3f}, {dh[1]:.3f}'} | "
                     f"{'—' if dm is None else f'{dm[0]:.2f}, {dm[1]:.2f}'} | {_dhat(r, ss)} |")
    rob = next(r for r in recs if r["controller"] == "robust-eso" and r["limit_V"] == 12.0)
    verdict = ""
    if rob["completed"]:
        g = rob.get("growth") or {}
        verdict = (f"robust-eso at ±12 V: max |e_x| = {rob['max_abs_error_px'][0]:.2f} px and "
                   f"|e_y| = {rob['max_abs_error_px'][1]:.3f} px from {ss:g} s (targets ≤ "
                   f"{lr.TARGET_X_PX:g} and ≤ {lr.TARGET_Y_PX:g} px: "
                   f"{'met' if rob['meets_targets'] else '**missed**'}); saturated "
                   f"{100 * rob['saturated_fraction_ss']:.1f} % of the time after {ss:g} s (target "
                   f"< 5 %); growth check {'passed' if g.get('no_growth') else 'not run or failed'}.")
    figures = {"long_run": long_run_figure(
        recs, f"Paper scenario for {t_final:g} s (sampled 10 ms), worst values per {window:g} s")}
    md = f"""
The paper scenario as the paper ran it (no field-of-view limit), {t_final:g} s instead of 20 s, at
10 ms, with the paper's ideal voltage source and with a ±12 V supply
(`ControllerOptions(camera_noise_px=0.0, voltage_limit=12)`). Numbers produced by
`ibvt-ctrl report long-run{' --quick' if quick else ''}`; the design of robust-eso and why each
modification is there: `docs/robust.md`.

{chr(10).join(lines)}

**Round-off chaotic runs: {n_chaotic} of {len(recs)}** (each rerun with its initial image point
moved by ±1e-12·|s|, `docs/reproducibility.md`; a chaotic run's errors are the ensemble's
range, and its windows below are the nominal run's, which another machine would not repeat).

{verdict}

The paper's adaptive-eso integrates |Φᵀe1| for ever (eq. 19): with the boundary layer e1 never
reaches zero, so δ̂ grows without bound, the layer's effective gain passes 1/Ts and the loop
degrades and, with the ideal supply, diverges; under the ±12 V limit the same growth winds the
bound estimate up at once. robust-eso estimates the target motion with the visual ESO instead
and keeps δ̂ for the residual, bounded by the leakage and the projection. The motor ESO's d̂
(last column) lumps, with d, the error of the backward-difference τ̇_d: in the violent start it
reaches thousands of N·m/s for both controllers with ESOs; after the start robust-eso's stays
within {_dhat_late(recs, 'robust-eso', ss)} N·m/s (true ‖d‖ ≤ 3.4 N·m/s plus that error), while the
paper's keeps winding up under the limit. A bound on d̂ was not tried.

![long run](long_run.png)
"""
    metrics = {"t_final_s": t_final, "window_s": window, "quick": quick,
               "runs": [_strip(r) for r in recs], "round_off_chaotic_runs": n_chaotic}
    def short(r):
        ens = r.get("ensemble")
        if ens is not None and ens["chaotic"] and r["completed"]:
            ex = ens["max_abs_error_px_x"]
            return f"{ex.low:.0f}–{ex.high:.0f} px in x (round-off chaotic)"
        return _outcome(r) + (" px" if r["completed"] else "")

    headline = ("robust-eso ±12 V: " + short(rob) + "; adaptive-eso: " + ", ".join(
        ("ideal " if r["limit_V"] is None else f"±{r['limit_V']:g} V ") + short(r)
        for r in recs if r["controller"] == "adaptive-eso"))
    return StudyOutput(title="Ten minutes of the paper scenario: drift, voltage limits",
                       markdown=md, metrics=metrics, figures=figures, headline=headline)


def _ablation_table(paper_rows, grid_rows) -> list:
    n_mc = grid_rows[0]["mismatch_plants"]
    t_mc = grid_rows[0]["mismatch_t_final_s"]
    lines = ["| variant | paper, ±12 V: max \\|e_x\\| / \\|e_y\\| [px] | saturated | δ̂ at end [m/s] | "
             "robot, 9 starts: meeting the targets | robot: worst \\|e_x\\| / \\|e_y\\| [px] | "
             f"±30 % mismatch, {n_mc} plants, {t_mc:g} s: within 5 px |",
             "|---|---|---|---|---|---|---|"]
    for a, g in zip(paper_rows, grid_rows):
        if a["completed"]:
            dh = a.get("delta_hat_final")
            left = (f"{_outcome(a)} | {100 * a['saturated_fraction_ss']:.1f} % | "
                    + ("—" if dh is None else f"{dh[0]:.3g}, {dh[1]:.3g}"))
        else:
            left = f"{_outcome(a)} | | "
        worst = g["robot_worst_px"]
        rw = "—" if worst is None else f"{worst[0]:.2f} / {worst[1]:.3f}"
        if g["robot_failed"]:
            rw += f" ({g['robot_failed']} lost or diverged, counting the ensembles)"
        if g["robot_round_off_chaotic"]:
            rw += f"; {g['robot_round_off_chaotic']} round-off chaotic"
        mw = f"{100 * g['mismatch_within_rate']:.0f} %"
        if g["mismatch_round_off_chaotic"]:
            mw += f" ({g['mismatch_round_off_chaotic']} round-off chaotic)"
        lines.append(f"| {a['label']} | {left} | {g['robot_starts_meeting_targets']} of "
                     f"{g['robot_starts']} | {rw} | {mw} |")
    return lines


def _checked_sentence(records) -> str:
    """How many of ``records`` (:func:`~ibvt_ctrl.analysis.long_run` batch records) were
    rerun for round-off chaos, and how many were chaotic."""
    checked = sum(r.get("round_off_check") == "ensemble" for r in records)
    chaotic = sum(bool(r.get("round_off_chaotic")) for r in records)
    return (f"Round-off check (`docs/reproducibility.md`): {checked} of the {len(records)} runs "
            f"lost the target, nearly lost it (over {lr.NEAR_LOSS_PX:g} px) or reached the "
            f"voltage limit after the steady-state start and were rerun with the start moved "
            f"by ±1e-12; {chaotic} of them round-off chaotic (shown as the ensemble's range, "
            f"judged over it). The others settle.")


def _grid_checked(grid_rows) -> str:
    """How many runs of the ablation's robot and mismatch columns were round-off chaotic."""
    robot = sum(g["robot_round_off_chaotic"] for g in grid_rows)
    plants = sum(g["mismatch_round_off_chaotic"] for g in grid_rows)
    n_r = sum(g["robot_starts"] for g in grid_rows)
    n_m = sum(g["mismatch_plants"] for g in grid_rows)
    return (f"round-off chaotic: {robot} of the {n_r} robot runs, {plants} of the {n_m} "
            f"mismatched plants")


def _ablation_reading(paper_rows, grid_rows) -> str:
    """One sentence per modification: what switching it from its default changed."""
    base_p, base_g = paper_rows[0], grid_rows[0]
    out = []
    for a, g in zip(paper_rows[1:-1], grid_rows[1:-1]):
        diffs = []
        if a["completed"] and base_p["completed"]:
            x0, x1 = base_p["max_abs_error_px"][0], a["max_abs_error_px"][0]
            if abs(x1 - x0) > max(0.1 * x0, 0.05):
                diffs.append(f"paper {x0:.2f} → {x1:.2f} px")
        elif not a["completed"]:
            diffs.append(f"paper run {_outcome(a)}")
        if g["robot_starts_meeting_targets"] != base_g["robot_starts_meeting_targets"]:
            diffs.append(f"robot starts meeting the targets {base_g['robot_starts_meeting_targets']}"
                         f" → {g['robot_starts_meeting_targets']} of {g['robot_starts']}")
        m0, m1 = base_g["mismatch_within_rate"], g["mismatch_within_rate"]
        if abs(m1 - m0) >= 0.02:
            diffs.append(f"mismatch within 5 px {100 * m0:.0f} → {100 * m1:.0f} %")
        dh = a.get("delta_hat_final")
        if dh is not None and max(dh) > 10.0:
            diffs.append(f"δ̂ ends at {max(dh):.3g} m/s and is still growing")
        out.append(f"- **{a['label']}**: " + ("; ".join(diffs) if diffs
                                              else "no measurable change on these runs") + ".")
    return "\n".join(out)


def _margins_table(rows) -> list:
    lines = ["| controller | δ̂ frozen at [m/s] | states | slowest pole [1/s] | fastest pole [1/s] | "
             "gain / phase margin at u1 | disk margin (voltages) | delay margin [ms] | "
             "camera latency margin [ms] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        m = r["loop_at_a_time"]["u1"]
        d = r["disk_voltages"]
        lines.append(
            f"| {r['controller']} | {r['delta_hat'][0]:.3g}, {r['delta_hat'][1]:.3g} | "
            f"{r['n_states']} | {r['slowest_pole'][0]:.2f} | {r['fastest_pole'][0]:.1f} | "
            f"{_f(m.get('gain_margin_db'))} dB / {_f(m.get('phase_margin_deg'), 1)}° | "
            f"±{_f(d['gain_margin_db'])} dB / ±{_f(d['phase_margin_deg'], 1)}° at "
            f"{d['omega']:.0f} rad/s | {_f(r['mimo_delay_ms'])} | {_f(r['camera_latency_ms'])} |")
    return lines


@register_study("robust-eso", "robust-eso: ablation, robot start grid, starts across the image, "
                              "±30 % mismatch, operating point")
def run_robust_study(quick: bool = False, progress=None, slow_demos: bool = False) -> StudyOutput:
    """The robust-eso study; ``progress(done, total)`` after each of its 11 steps (the
    ablation, its grid, the δ_max sweep, the robot grid, the starts, the mismatch check,
    three operating points, the Lyapunov check and the robot run). The mismatch check's
    side rows (the baselines, robust-eso with the ideal supply) run 60 s and 200 s by
    default, 200 s and the full horizon with ``slow_demos``; so do the ablation's
    mismatched plants (100 s, 200 s)."""
    t_final = 40.0 if quick else 600.0
    paper = paper_scenario(t_final=t_final, steady_state_from=min(20.0, t_final / 4))
    robot = robot_scenario(2.0, 0.0, t_final=t_final)
    long_sides = slow_demos and not quick
    steps = [0]

    def step(value):
        steps[0] += 1
        if progress is not None:
            progress(steps[0], 11)
        return value

    abl = step(lr.ablation_runs(paper, 12.0))
    sc_abl = paper.replace(steady_state_from=20.0)      # (ablation_runs' error window)
    for r in abl:                       # each paper row rerun with its start moved by ±1e-12
        r["ensemble"] = ro.ensemble_check([sc_abl], r["controller"], options=ControllerOptions(
            camera_noise_px=0.0, voltage_limit=12.0, **r["changes"]))[0]
    n_abl_chaotic = sum(bool(r["ensemble"]["chaotic"]) for r in abl)
    abl_grid = lr.ablation_grid(t_final, mismatch_seeds=((20240606, 4),) if quick else
                                ((20240606, 12), (3, 20)),
                                mismatch_t_final=20.0 if quick else
                                (200.0 if long_sides else 100.0))
    step(None)
    sweep = step(lr.delta_max_sweep(paper, (1.0, 2.0, 4.0, 8.0)))
    wlines = ["| δ_max [m/s] | " + " | ".join(f"{r['delta_max']:g}" for r in sweep) + " |",
              "|---|" + "---|" * len(sweep),
              "| max \\|e_x\\| / \\|e_y\\| [px] | " + " | ".join(_outcome(r) for r in sweep) + " |",
              "| δ̂ at end [m/s] | " + " | ".join(
                  "—" if r.get("delta_hat_final") is None
                  else f"{r['delta_hat_final'][0]:.3g}, {r['delta_hat_final'][1]:.3g}"
                  for r in sweep) + " |"]
    grid = step(lr.robot_grid(t_final, distances=(1.0, 2.0, 3.0), x0s=(-150.0, 0.0, 150.0)))
    glines = ["| controller | " + " | ".join(f"{d:g} m, x0 = {x:g} px" for d in (1.0, 2.0, 3.0)
                                          for x in (-150.0, 0.0, 150.0)) + " |",
              "|---|" + "---|" * 9]
    for c in ("backstepping", "adaptive-eso", "robust-eso"):
        rs = [g for g in grid if g["controller"] == c]
        glines.append(f"| {c} | " + " | ".join(_outcome(g) for g in rs) + " |")
    grid_ok = all(g.get("meets_targets") for g in grid if g["controller"] == "robust-eso")
    starts = step(lr.initial_point_grid(t_final))
    slines = ["| s(0) [px] | max \\|e_x\\| / \\|e_y\\| [px] |", "|---|---|"]
    slines += [f"| ({p['s0_px'][0]:g}, {p['s0_px'][1]:g}) | {_outcome(p)} |" for p in starts]
    starts_ok = all(p.get("meets_targets") for p in starts)
    seeds = ((20240606, 4),) if quick else lr.MISMATCH_SEEDS
    side_note = "" if long_sides or quick else (
        "\nThe side rows (the paper's controllers, robust-eso with the ideal supply) run shorter "
        "horizons in the default report (60 s and 200 s), as do the ablation's mismatched "
        "plants (100 s), to keep the report within two minutes; `ibvt-ctrl report robust-eso "
        "--slow-demos` runs them for 200 s and the full horizon (the report of 2026-12-16 "
        "ran them so: the paper's adaptive-eso with the ideal supply diverged on 56 of the "
        "102 plants within 200 s).")
    mc = step(lr.mismatch_check(seeds=seeds, t_final=t_final,
                                baseline_t_final=20.0 if quick else
                                (200.0 if long_sides else 60.0),
                                ideal_t_final=None if long_sides or quick else 200.0))
    mlines = ["| controller, supply | horizon [s] | within 5 px | within 5 px, plants that need ≤ 12 V | failed (any member) | median / worst max error [px] | round-off chaotic |",
              "|---|---|---|---|---|---|---|"]
    for key, v in mc["summary"].items():
        mlines.append(f"| {key} | {v['t_final_s']:g} | {100 * v['within_rate']:.0f} % | "
                      f"{100 * v['within_rate_feasible']:.0f} % of {v['feasible_plants']} | "
                      f"{v['failed']} | {_f(v['median_error_px'])} / {_f(v['worst_error_px'])} | "
                      f"{v['round_off_chaotic']} |")
    rob12 = mc["summary"]["robust-eso, ±12 V"]
    end = abl[0]
    dh_end = end.get("delta_hat_final") or [0.0, 0.0]
    lin_rows = [step(lr.operating_point_margins("adaptive-eso")),
                step(lr.operating_point_margins("robust-eso", dh_end)),
                step(lr.operating_point_margins("robust-eso", (4.0, 4.0)))]
    key12, key0 = "robust-eso, ±12 V", "robust-eso, ideal supply"

    def within(r):
        return lr.kept_within(r[key12], mc["threshold_px"])

    n_design = sum(n for _, n in seeds[:3])
    design, held = mc["runs"][:n_design], mc["runs"][n_design:]
    rate = lambda rs: sum(within(r) for r in rs) / len(rs) if rs else float("nan")  # noqa: E731
    misses = [r for r in mc["runs"] if not within(r)]
    infeasible = [r for r in mc["runs"] if r["voltage_needed_V"] > mc["limit_V"]]
    miss_feasible = [r for r in misses if r["voltage_needed_V"] <= mc["limit_V"]]
    near = [r for r in miss_feasible if r["voltage_needed_V"] > 0.75 * mc["limit_V"]]
    diverge0 = [r for r in miss_feasible if not r[key0]["completed"]]
    diverge_bs = [r for r in miss_feasible if not r["backstepping, ideal supply"]["completed"]]
    diverge_ae = [r for r in miss_feasible if not r["adaptive-eso, ideal supply"]["completed"]]
    need_max = max(r["voltage_needed_V"] for r in mc["runs"])
    why = f"""robust-eso at ±12 V keeps **{100 * rob12['within_rate']:.0f} %** of the {mc['n']} plants within
{mc['threshold_px']:g} px (target ≥ 90 %: {'met' if rob12['within_rate'] >= 0.9 else '**missed**'})"""
    if held:
        why += (f": {100 * rate(design):.0f} % of the {len(design)} plants its tuning was chosen on,"
                f" {100 * rate(held):.0f} % of the {len(held)} held out")
    why += (". No run diverged." if rob12["failed"] == 0 else
            f"; {rob12['failed']} runs diverged or lost the target.")
    if misses:
        why += f"""

**Why the others are missed.** {len(infeasible)} plants cannot be tracked with ±{mc['limit_V']:g} V at
all: to move the camera as robust-eso moves it on the nominal plant they need up to {need_max:.1f} V
(`analysis.long_run.voltage_needed` inverts the robot and motor models along the nominal run; the
nominal plant needs {mc['nominal_voltage_needed_V']:.1f} V). Among the {rob12['feasible_plants']} that can,
**{100 * rob12['within_rate_feasible']:.0f} %** are within {mc['threshold_px']:g} px. Of the
{len(miss_feasible)} feasible misses, {len(near)} need more than 75 % of the supply (little is left
for the transients) and {len(diverge0)} make robust-eso diverge with the ideal supply
({len(diverge_bs)} make the backstepping and {len(diverge_ae)} the paper's adaptive-eso diverge within
their {mc['summary']['backstepping, ideal supply']['t_final_s']:g} s)."""
    else:
        why += " Every plant is within the threshold."
    gm_paper = lin_rows[0]["loop_at_a_time"]["u1"]["gain_margin_db"]
    gm_rob = lin_rows[1]["loop_at_a_time"]["u1"]["gain_margin_db"]
    gm_30 = 20.0 * np.log10(1.3)
    why += f"""

The nominal continuous loop's gain margin at each motor voltage (loop at a time, table below) is
{gm_paper:.2f} dB for the paper's design and {gm_rob:.2f} dB for robust-eso at its end point; a motor
30 % stronger than the model is +{gm_30:.2f} dB, {'inside' if gm_rob > gm_30 else 'outside'} robust-eso's
margin and {'inside' if gm_paper > gm_30 else 'outside'} the paper's. The stiff torque loop is what raised it
(Γ3 = {ControllerOptions().robust.torque_gain:g} /s for the paper's 4 /s; its row in the ablation)."""
    lyap = ly.check_lyapunov_bound(simulate(paper.replace(t_final=min(t_final, 60.0)),
                                            "robust-eso",
                                            options=ControllerOptions(camera_noise_px=0.0, voltage_limit=12.0)),
                                   (0.0, 1.0, 2.0, 5.0, 10.0))
    step(None)
    ly2 = next((r for r in lyap["rows"] if r["T_m_s"] == 2.0), lyap["rows"][-1])
    W = paper.params.gains.matrix("W")
    bound = np.maximum(np.asarray(ControllerOptions().robust.delta_max),
                       np.asarray(paper.theta.bound(), dtype=float))
    beta_prior = float(np.linalg.eigvalsh(W).max() * np.sum(bound ** 2))
    vis = camera_rule.IDEAL_CAMERA["visual_bandwidth"]
    eso = DiscreteESO(vis, paper.dt)
    run = step(simulate(robot, "robust-eso",
                        options=ControllerOptions(camera_noise_px=0.0, voltage_limit=12.0)))
    figures = {"robot_run": robot_run_figure(
        run, f"robust-eso on the robot scenario (target 2 m ahead, ±12 V), {t_final:g} s")}
    md = f"""
What each modification of robust-eso buys (`docs/robust.md`), measured at 10 ms with a ±12 V
supply for {t_final:g} s, errors from {paper.steady_state_start:g} s. Each row switches one `ControllerOptions` field from
robust-eso's default (all on but the reference trajectory); the last row is the paper's
adaptive-eso. Numbers produced by `ibvt-ctrl report robust-eso{' --quick' if quick else ''}`.

{chr(10).join(_ablation_table(abl, abl_grid))}

Round-off chaotic rows of the paper column: {n_abl_chaotic} of {len(abl)} (each rerun with its
start moved by ±1e-12, `docs/reproducibility.md`: a chaotic row is the ensemble's range).
The robot and mismatch columns: every run that loses the target, nearly loses it (over
{lr.NEAR_LOSS_PX:g} px) or whose voltage reaches the limit after the steady-state start is rerun so too, and its worst error and its verdict
are taken over its ensemble; a run within the limit settles and differs between machines by
round-off only ({_grid_checked(abl_grid)}). These columns, the robot grid, the starts and the
mismatch check's ±12 V rows run the compiled batch engine with {lr.BATCH_SUBSTEPS} RK4 substeps per
10 ms frame (2 ms, against the engines' 1 ms: settled runs at ±12 V agree with 1 ms steps to
5.2e-3 px or better; the ideal-supply rows keep 1 ms, `analysis.long_run.BATCH_SUBSTEPS`).

What switching each modification from its default changed (thresholds: 10 % or 0.05 px on the
paper run, 2 points of the mismatch share):

{_ablation_reading(abl, abl_grid)}

**How the result depends on the projection bound δ_max** (paper scenario, ±12 V): δ̂ reaches
δ_max only in the saturated start and ends inside it, so δ_max does not act as a fixed gain in
steady state.

{chr(10).join(wlines)}

**The `robot` scenario from every start of the grid** (target 1, 2, 3 m away × image column −150,
0, 150 px; ±12 V, field of view on, a target walking at up to 1.2 m/s): max |e_x| / |e_y| from
{robot.steady_state_start:g} s [px]. robust-eso {'meets' if grid_ok else '**misses**'} the targets (≤ {lr.TARGET_X_PX:g} px, ≤
{lr.TARGET_Y_PX:g} px) from every start.

{chr(10).join(glines)}

{_checked_sentence(grid)}

**The paper scenario from starts across the image** below the horizon (|x| ≤ 200 px), ±12 V:
robust-eso {'meets' if starts_ok else '**misses**'} the targets from every start.

{chr(10).join(slines)}

{_checked_sentence(starts)}

**Plant/model mismatch ±{100 * mc['level']:g} %**: {mc['n']} plants (the `mismatch` study's ±30 %
samples, seed 20240606, and others; seeds {', '.join(str(s[0]) for s in mc['seeds'])}), the mismatch
study's perturbation of M̄, R, K1, K2, r, b, h, controllers on the nominal model, paper scenario.
The horizon of the paper's controllers is shorter: their result is plain well before (they diverge
or stay far above 5 px), and "failed" counts the divergences within it.{side_note}

{chr(10).join(mlines)}

{_checked_sentence([r[k] for r in mc["runs"] for k in mc["summary"]])} The shares
within 5 px count a checked run only if every member of its ensemble is within.

{why}

**At robust-eso's real operating point.** The continuous closed loop linearized at s = s_d
(`analysis.linear`), δ̂ frozen where the paper run ends ({dh_end[0]:.3g}, {dh_end[1]:.3g} m/s) and at
the projection bound, next to the paper's design at δ̂ = δ (the `margins` study):

{chr(10).join(_margins_table(lin_rows))}

The visual ESO at {vis:g} rad/s adds a double pole at −{vis:g} /s (discrete at {paper.dt * 1e3:g} ms:
{', '.join(f'{abs(p):.3f}' for p in eso.poles)}, the image of e^(−ρTs) = {np.exp(-vis * paper.dt):.3f});
its estimate of η lags a target motion at 3.3 rad/s (the paper's θ2) by
|η̃/η| = {100 * lr.visual_observer_lag(vis, 3.3):.1f} % (at 30 rad/s it would be
{100 * lr.visual_observer_lag(30.0, 3.3):.0f} %).

**Lyapunov function** along the robust-eso run (±12 V, {min(t_final, 60.0):g} s, eq. 47 with the paper's
constants, `analysis.lyapunov`): the bound holds from T_m = {_f(lyap['holds_from_s'], 1)} s; at
T_m = {ly2['T_m_s']:g} s, β = max δ̃ᵀWδ̃ = {ly2['beta']:.3g} and μ = {ly2['mu']:.3g} against
{ly2['mu_needed']:.3g} needed. With the projection β is bounded a priori by
λmax(W)·Σᵢ max(δ_max,i, δ_i)² = {beta_prior:.3g} whatever the length of the run; the paper's eq. 19
leaves it unbounded.

![robot run](robot_run.png)
"""
    metrics = {"t_final_s": t_final, "quick": quick,
               "ablation": {"paper": [_strip(r) for r in abl], "grid": abl_grid},
               "delta_max_sweep": [_strip(r) for r in sweep],
               "robot_grid": grid, "paper_starts": starts, "mismatch": mc,
               "operating_point": lin_rows,
               "lyapunov": {"holds_from_s": lyap["holds_from_s"], "rows": lyap["rows"],
                            "beta_prior": beta_prior}}
    headline = (f"robot grid {'all within' if grid_ok else 'NOT all within'} "
                f"{lr.TARGET_X_PX:g}/{lr.TARGET_Y_PX:g} px; mismatch ±30 % at ±12 V: "
                f"{100 * rob12['within_rate']:.0f} % within {mc['threshold_px']:g} px "
                f"({100 * rob12['within_rate_feasible']:.0f} % of the plants 12 V can drive)")
    return StudyOutput(title="robust-eso: ablation, robot start grid, starts across the image, "
                             "±30 % mismatch, operating point", markdown=md, metrics=metrics,
                       figures=figures, headline=headline)
