"""Studies ``long-run`` (ten minutes of the paper scenario, ideal supply and ±12 V) and
``robust-eso`` (the ablation of robust-eso's modifications, the ``robot`` start grid, the
paper scenario from starts across the image, and the ±30 % mismatch Monte Carlo)."""
from __future__ import annotations

from ..analysis import long_run as lr
from ..plotting.long_run import long_run_figure, robot_run_figure
from ..scenario import paper_scenario, robot_scenario
from ..sim.engines import simulate
from .framework import StudyOutput, register_study

__all__ = ["run_long_run_study", "run_robust_study"]


def _f(v, nd=2):
    return "—" if v is None else f"{v:.{nd}f}"


def _outcome(rec):
    if not rec["completed"]:
        return f"**{rec['error_type']}** at {_f(rec['error_time_s'], 1)} s"
    return f"{rec['max_abs_error_px'][0]:.2f} / {rec['max_abs_error_px'][1]:.3f}"


def _strip(rec):
    return {k: v for k, v in rec.items() if k != "result"}


@register_study("long-run", "Ten minutes of the paper scenario: drift, voltage limits")
def run_long_run_study(quick: bool = False) -> StudyOutput:
    t_final = 60.0 if quick else 600.0
    window = 6.0 if quick else 10.0
    recs = lr.long_run_runs(t_final, window_s=window)
    lines = ["| controller | supply | max \\|e_x\\| / \\|e_y\\| from 20 s [px] | no growth (last 100 s vs 20–120 s) | peak \\|u\\| [V] | steady peak \\|u\\| [V] | saturated after 20 s | δ̂ at end [m/s] | max δ̂ [m/s] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in recs:
        sup = "ideal" if r["limit_V"] is None else f"±{r['limit_V']:g} V"
        if not r["completed"]:
            lines.append(f"| {r['controller']} | {sup} | {_outcome(r)} | | | | | | |")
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
                     f"{'—' if dm is None else f'{dm[0]:.2f}, {dm[1]:.2f}'} |")
    rob = next(r for r in recs if r["controller"] == "robust-eso" and r["limit_V"] == 12.0)
    verdict = ""
    if rob["completed"]:
        g = rob.get("growth") or {}
        verdict = (f"robust-eso at ±12 V: max |e_x| = {rob['max_abs_error_px'][0]:.2f} px and "
                   f"|e_y| = {rob['max_abs_error_px'][1]:.3f} px from 20 s (targets ≤ "
                   f"{lr.TARGET_X_PX:g} and ≤ {lr.TARGET_Y_PX:g} px: "
                   f"{'met' if rob['meets_targets'] else '**missed**'}); saturated "
                   f"{100 * rob['saturated_fraction_ss']:.1f} % of the time after 20 s (target "
                   f"< 5 %); growth check {'passed' if g.get('no_growth') else 'not run or failed'}.")
    figures = {"long_run": long_run_figure(
        recs, f"Paper scenario for {t_final:g} s (sampled 10 ms), worst values per {window:g} s")}
    md = f"""
The paper scenario as the paper ran it (no field-of-view limit), {t_final:g} s instead of 20 s, at
10 ms, with the paper's ideal voltage source and with a ±12 V supply
(`ControllerOptions(voltage_limit=12)`). Numbers produced by
`ibvt-ctrl report long-run{' --quick' if quick else ''}`; the design of robust-eso and why each
modification is there: `docs/robust.md`.

{chr(10).join(lines)}

{verdict}

The paper's adaptive-eso integrates |Φᵀe1| for ever (eq. 19): with the boundary layer e1 never
reaches zero, so δ̂ grows without bound, the layer's effective gain passes 1/Ts and the loop
degrades and, with the ideal supply, diverges; under the ±12 V limit the same growth winds the
bound estimate up at once. robust-eso estimates the target motion with the visual ESO instead
and keeps δ̂ for the residual, bounded by the dead zone, the leakage and the projection.

![long run](long_run.png)
"""
    metrics = {"t_final_s": t_final, "window_s": window, "quick": quick,
               "runs": [_strip(r) for r in recs]}
    headline = ("robust-eso ±12 V: " + (_outcome(rob) + " px" if rob["completed"]
                                        else _outcome(rob))
                + "; adaptive-eso: " + ", ".join(
                    ("ideal " if r["limit_V"] is None else f"±{r['limit_V']:g} V ")
                    + (_outcome(r) + " px" if r["completed"] else _outcome(r))
                    for r in recs if r["controller"] == "adaptive-eso"))
    return StudyOutput(title="Ten minutes of the paper scenario: drift, voltage limits",
                       markdown=md, metrics=metrics, figures=figures, headline=headline)


@register_study("robust-eso", "robust-eso: ablation, robot start grid, starts across the image, "
                              "±30 % mismatch")
def run_robust_study(quick: bool = False) -> StudyOutput:
    t_final = 40.0 if quick else 600.0
    paper = paper_scenario(t_final=t_final, steady_state_from=min(20.0, t_final / 4))
    robot = robot_scenario(2.0, 0.0, t_final=t_final)
    abl = {"paper": lr.ablation_runs(paper, 12.0), "robot": lr.ablation_runs(robot, 12.0)}
    lines = ["| variant | paper, ±12 V: max \\|e_x\\| / \\|e_y\\| [px] | saturated | robot 2 m: max \\|e_x\\| / \\|e_y\\| [px] | saturated |",
             "|---|---|---|---|---|"]
    for a, b in zip(abl["paper"], abl["robot"]):
        sat = lambda r: f"{100 * r['saturated_fraction_ss']:.1f} %" if r["completed"] else ""  # noqa: E731
        lines.append(f"| {a['label']} | {_outcome(a)} | {sat(a)} | {_outcome(b)} | {sat(b)} |")
    grid = lr.robot_grid(t_final, distances=(1.0, 2.0, 3.0), x0s=(-150.0, 0.0, 150.0))
    glines = ["| controller | " + " | ".join(f"{d:g} m, x0 = {x:g} px" for d in (1.0, 2.0, 3.0)
                                          for x in (-150.0, 0.0, 150.0)) + " |",
              "|---|" + "---|" * 9]
    for c in ("backstepping", "adaptive-eso", "robust-eso"):
        rs = [g for g in grid if g["controller"] == c]
        glines.append(f"| {c} | " + " | ".join(_outcome(g) for g in rs) + " |")
    rob_grid = [g for g in grid if g["controller"] == "robust-eso"]
    grid_ok = all(g.get("meets_targets") for g in rob_grid)
    starts = lr.initial_point_grid(t_final)
    slines = ["| s(0) [px] | " + " | ".join(f"({p['s0_px'][0]:g}, {p['s0_px'][1]:g})"
                                            for p in starts) + " |",
              "|---|" + "---|" * len(starts),
              "| max \\|e_x\\| / \\|e_y\\| [px] | " + " | ".join(_outcome(p) for p in starts) + " |"]
    starts_ok = all(p.get("meets_targets") for p in starts)
    mc = lr.mismatch_check(n=4 if quick else 20, t_final=t_final)
    ms = mc["summary"]["robust-eso"]
    worst = max(mc["runs"], key=lambda r: max(r["max_error_px"] or (0.0,)))
    run = simulate(robot, "robust-eso")
    figures = {"robot_run": robot_run_figure(
        run, f"robust-eso on the robot scenario (target 2 m ahead, ±12 V), {t_final:g} s")}
    md = f"""
What each modification of robust-eso buys (`docs/robust.md`), measured at 10 ms with a ±12 V
supply for {t_final:g} s, errors from 20 s. Each row switches one `ControllerOptions` field from
robust-eso's default (all on but the reference trajectory); the last row is the paper's
adaptive-eso. Numbers produced by `ibvt-ctrl report robust-eso{' --quick' if quick else ''}`.

{chr(10).join(lines)}

**The `robot` scenario from every start of the grid** (target 1, 2, 3 m away × image column −150,
0, 150 px; ±12 V, field of view on, a target walking at up to 1.2 m/s): max |e_x| / |e_y| from
20 s [px]. robust-eso {'meets' if grid_ok else '**misses**'} the targets (≤ {lr.TARGET_X_PX:g} px, ≤
{lr.TARGET_Y_PX:g} px) from every start.

{chr(10).join(glines)}

**The paper scenario from starts across the image** below the horizon (|x| ≤ 200 px), ±12 V:
robust-eso {'meets' if starts_ok else '**misses**'} the targets from every start.

{chr(10).join(slines)}

**Plant/model mismatch ±{100 * mc['level']:g} %** ({mc['n']} samples, seed {mc['seed']}, the
mismatch study's perturbation of M̄, R, K1, K2, r, b, h; paper scenario, ±12 V): within
{mc['threshold_px']:g} px in **{100 * ms['success_rate']:.0f} %** of the samples (target ≥ 90 %:
{'met' if ms['success_rate'] >= 0.9 else '**missed**'}); median max |e_x| {_f(ms['median_max_error_x_px'])} px,
worst {_f(max(ms['worst_max_error_px'] or [float('nan')]))} px (sample {worst['sample']},
factors {', '.join(f'{k} {v:.2f}' for k, v in worst['factors'].items())}); no run diverged:
{'yes' if ms['completed_rate'] == 1.0 else '**no**'}.

![robot run](robot_run.png)
"""
    metrics = {"t_final_s": t_final, "quick": quick,
               "ablation": {k: [_strip(r) for r in v] for k, v in abl.items()},
               "robot_grid": grid, "paper_starts": starts, "mismatch": mc}
    headline = (f"robot grid {'all within' if grid_ok else 'NOT all within'} "
                f"{lr.TARGET_X_PX:g}/{lr.TARGET_Y_PX:g} px; mismatch ±30 %: "
                f"{100 * ms['success_rate']:.0f} % within {mc['threshold_px']:g} px")
    return StudyOutput(title="robust-eso: ablation, robot start grid, starts across the image, "
                             "±30 % mismatch", markdown=md, metrics=metrics, figures=figures,
                       headline=headline)
