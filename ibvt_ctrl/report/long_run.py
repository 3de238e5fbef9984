"""Studies ``long-run`` (ten minutes of the paper scenario, ideal supply and ±12 V) and
``robust-eso`` (the ablation of robust-eso's modifications, the ``robot`` start grid, the
paper scenario from starts across the image, and the ±30 % mismatch Monte Carlo)."""
from __future__ import annotations

import numpy as np

from ..analysis import long_run as lr
from ..analysis import lyapunov as ly
from ..laws.eso import DiscreteESO
from ..laws.options import ControllerOptions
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


def _dhat(rec):
    w = rec.get("windows") or []
    if not w or "d_hat_norm_max" not in w[0]:
        return "—"
    late = [x["d_hat_norm_max"] for x in w if x["t0_s"] >= 20.0 - 1e-9]
    return f"{w[0]['d_hat_norm_max']:.3g} / {max(late):.3g}" if late else "—"


def _strip(rec):
    return {k: v for k, v in rec.items() if k != "result"}


@register_study("long-run", "Ten minutes of the paper scenario: drift, voltage limits")
def run_long_run_study(quick: bool = False) -> StudyOutput:
    t_final = 60.0 if quick else 600.0
    window = 6.0 if quick else 10.0
    recs = lr.long_run_runs(t_final, window_s=window)
    lines = ["| controller | supply | max \\|e_x\\| / \\|e_y\\| from 20 s [px] | no growth (last 100 s vs 20–120 s) | peak \\|u\\| [V] | steady peak \\|u\\| [V] | saturated after 20 s | δ̂ at end [m/s] | max δ̂ [m/s] | max ‖d̂‖, first window / after 20 s [N·m/s] |",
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
                     f"{'—' if dm is None else f'{dm[0]:.2f}, {dm[1]:.2f}'} | {_dhat(r)} |")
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
and keeps δ̂ for the residual, bounded by the leakage and the projection. The motor ESO's d̂
(last column) lumps, with d, the error of the backward-difference τ̇_d: in the violent start it
reaches thousands of N·m/s for every controller with ESOs, then stays at the scale of the true d
(‖d‖ ≤ 3.4 N·m/s) plus that error. A bound on d̂ was not tried.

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


def _ablation_table(abl) -> list:
    lines = ["| variant | paper, ±12 V: max \\|e_x\\| / \\|e_y\\| [px] | saturated | δ̂ at end [m/s] | "
             "robot 2 m: max \\|e_x\\| / \\|e_y\\| [px] | saturated | δ̂ at end [m/s] |",
             "|---|---|---|---|---|---|---|"]

    def cells(r):
        if not r["completed"]:
            return f"{_outcome(r)} | | "
        dh = r.get("delta_hat_final")
        return (f"{_outcome(r)} | {100 * r['saturated_fraction_ss']:.1f} % | "
                + ("—" if dh is None else f"{dh[0]:.3g}, {dh[1]:.3g}"))

    for a, b in zip(abl["paper"], abl["robot"]):
        lines.append(f"| {a['label']} | {cells(a)} | {cells(b)} |")
    return lines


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
def run_robust_study(quick: bool = False) -> StudyOutput:
    t_final = 40.0 if quick else 600.0
    paper = paper_scenario(t_final=t_final, steady_state_from=min(20.0, t_final / 4))
    robot = robot_scenario(2.0, 0.0, t_final=t_final)
    abl = {"paper": lr.ablation_runs(paper, 12.0), "robot": lr.ablation_runs(robot, 12.0)}
    unbounded = next(r for r in abl["paper"] if r["changes"] == {"bounded_adaptation": False})
    unbounded_dh = ("—" if unbounded.get("delta_hat_final") is None else
                    ", ".join(f"{v:.3g}" for v in unbounded["delta_hat_final"]) + " m/s")
    sweep = lr.delta_max_sweep(paper, (1.0, 2.0, 4.0, 8.0))
    wlines = ["| δ_max [m/s] | " + " | ".join(f"{r['delta_max']:g}" for r in sweep) + " |",
              "|---|" + "---|" * len(sweep),
              "| max \\|e_x\\| / \\|e_y\\| [px] | " + " | ".join(_outcome(r) for r in sweep) + " |",
              "| δ̂ at end [m/s] | " + " | ".join(
                  "—" if r.get("delta_hat_final") is None
                  else f"{r['delta_hat_final'][0]:.3g}, {r['delta_hat_final'][1]:.3g}"
                  for r in sweep) + " |"]
    grid = lr.robot_grid(t_final, distances=(1.0, 2.0, 3.0), x0s=(-150.0, 0.0, 150.0))
    glines = ["| controller | " + " | ".join(f"{d:g} m, x0 = {x:g} px" for d in (1.0, 2.0, 3.0)
                                          for x in (-150.0, 0.0, 150.0)) + " |",
              "|---|" + "---|" * 9]
    for c in ("backstepping", "adaptive-eso", "robust-eso"):
        rs = [g for g in grid if g["controller"] == c]
        glines.append(f"| {c} | " + " | ".join(_outcome(g) for g in rs) + " |")
    grid_ok = all(g.get("meets_targets") for g in grid if g["controller"] == "robust-eso")
    starts = lr.initial_point_grid(t_final)
    slines = ["| s(0) [px] | max \\|e_x\\| / \\|e_y\\| [px] |", "|---|---|"]
    slines += [f"| ({p['s0_px'][0]:g}, {p['s0_px'][1]:g}) | {_outcome(p)} |" for p in starts]
    starts_ok = all(p.get("meets_targets") for p in starts)
    seeds = ((20240606, 4),) if quick else ((20240606, 12), (3, 20), (11, 20))
    mc = lr.mismatch_check(seeds=seeds, t_final=t_final,
                           baseline_t_final=20.0 if quick else 200.0)
    mlines = ["| controller, supply | horizon [s] | within 5 px | failed | median / worst max error [px] |",
              "|---|---|---|---|---|"]
    for key, v in mc["summary"].items():
        mlines.append(f"| {key} | {v['t_final_s']:g} | {100 * v['within_rate']:.0f} % | "
                      f"{v['failed']} | {_f(v['median_error_px'])} / {_f(v['worst_error_px'])} |")
    rob12 = mc["summary"]["robust-eso, ±12 V"]
    end = next(r for r in abl["paper"] if r["label"].startswith("robust-eso"))
    dh_end = end.get("delta_hat_final") or [0.0, 0.0]
    lin_rows = [lr.operating_point_margins("adaptive-eso"),
                lr.operating_point_margins("robust-eso", dh_end),
                lr.operating_point_margins("robust-eso", (4.0, 4.0))]
    # the linearized loop's gain margin at u1 at robust-eso's end point (table below)
    gm_db = lin_rows[1]["loop_at_a_time"]["u1"]["gain_margin_db"]
    gm = 10 ** (gm_db / 20)
    misses = [r for r in mc["runs"] if not (r["robust-eso, ±12 V"]["completed"]
                                            and max(r["robust-eso, ±12 V"]["max_abs_error_px"])
                                            <= mc["threshold_px"])]
    above = [r for r in mc["runs"] if r["motor_gain_factor"] > gm]
    misses_above = [r for r in misses if r["motor_gain_factor"] > gm]
    misses_diverge_ideal = [r for r in misses if not r["robust-eso, ideal supply"]["completed"]]
    lyap = ly.check_lyapunov_bound(simulate(paper.replace(t_final=min(t_final, 60.0)),
                                            "robust-eso",
                                            options=ControllerOptions(voltage_limit=12.0)),
                                   (0.0, 1.0, 2.0, 5.0, 10.0))
    ly2 = next((r for r in lyap["rows"] if r["T_m_s"] == 2.0), lyap["rows"][-1])
    W = paper.params.gains.matrix("W")
    bound = np.maximum(np.asarray(ControllerOptions().robust.delta_max),
                       np.asarray(paper.theta.bound(), dtype=float))
    beta_prior = float(np.linalg.eigvalsh(W).max() * np.sum(bound ** 2))
    vis = ControllerOptions().robust.visual_bandwidth
    eso = DiscreteESO(vis, paper.dt)
    run = simulate(robot, "robust-eso")
    figures = {"robot_run": robot_run_figure(
        run, f"robust-eso on the robot scenario (target 2 m ahead, ±12 V), {t_final:g} s")}
    md = f"""
What each modification of robust-eso buys (`docs/robust.md`), measured at 10 ms with a ±12 V
supply for {t_final:g} s, errors from 20 s. Each row switches one `ControllerOptions` field from
robust-eso's default (all on but the reference trajectory); the last row is the paper's
adaptive-eso. Numbers produced by `ibvt-ctrl report robust-eso{' --quick' if quick else ''}`.

{chr(10).join(_ablation_table(abl))}

Reading the table: the visual observer is what brings the error from tens of pixels to about one;
the scaled layer is what keeps the sgn·δ̂ term from chattering when the target is near (robot,
2 m). With them, the unbounded eq. 19 (bounded adaptation off) is more accurate over
{t_final:g} s ({_outcome(unbounded)} px on the paper scenario): its δ̂ keeps growing (it ends at
{unbounded_dh}), and the scaled layer turns the growing term into a fixed gain on e1. That is
harmless on this run and unbounded in principle; the projection and the leakage keep δ̂ bounded
(`docs/robust.md`) at that cost in accuracy. The command limits and the reference trajectory change
nothing measurable here.

**How the result depends on the projection bound δ_max** (paper scenario, ±12 V): δ̂ reaches
δ_max only in the saturated start and ends inside it, so δ_max does not act as a fixed gain in
steady state.

{chr(10).join(wlines)}

**The `robot` scenario from every start of the grid** (target 1, 2, 3 m away × image column −150,
0, 150 px; ±12 V, field of view on, a target walking at up to 1.2 m/s): max |e_x| / |e_y| from
20 s [px]. robust-eso {'meets' if grid_ok else '**misses**'} the targets (≤ {lr.TARGET_X_PX:g} px, ≤
{lr.TARGET_Y_PX:g} px) from every start.

{chr(10).join(glines)}

**The paper scenario from starts across the image** below the horizon (|x| ≤ 200 px), ±12 V:
robust-eso {'meets' if starts_ok else '**misses**'} the targets from every start.

{chr(10).join(slines)}

**Plant/model mismatch ±{100 * mc['level']:g} %**: {mc['n']} plants (the `mismatch` study's ±30 %
samples, seed 20240606, and others; seeds {', '.join(str(s[0]) for s in mc['seeds'])}), the mismatch
study's perturbation of M̄, R, K1, K2, r, b, h, controllers on the nominal model, paper scenario.

{chr(10).join(mlines)}

robust-eso at ±12 V keeps {100 * rob12['within_rate']:.0f} % of the plants within
{mc['threshold_px']:g} px (target ≥ 90 %: {'met' if rob12['within_rate'] >= 0.9 else '**missed**'}, by
{len(misses)} plants of {mc['n']}). Why: {len(misses_diverge_ideal)} of the {len(misses)} missed plants
make robust-eso diverge with the ideal supply, as they make the paper's controllers diverge
(rows above): the sampled voltage loop is not stable for these plants, and the ±12 V limit turns
the divergence into a bounded limit cycle with the voltage at the limit. The linearized loop's gain
margin at each motor voltage is {gm_db:.2f} dB (a factor {gm:.2f}; table below), and
{len(misses_above)} of the {len(misses)} misses have a motor whose gain K2/(jω + R) at
{mc['omega']:g} rad/s exceeds the model's by more than that; but so do {len(above) - len(misses_above)}
plants that are tracked within {mc['threshold_px']:g} px, so the margin explains only part of it.
Tried, and not adopted (`docs/robust.md`): a smaller dead zone and leakage, a faster visual ESO, a
larger layer gain, leaving part of Rτ + K1ϖ to the motor ESO, a faster motor ESO.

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
               "ablation": {k: [_strip(r) for r in v] for k, v in abl.items()},
               "delta_max_sweep": [_strip(r) for r in sweep],
               "robot_grid": grid, "paper_starts": starts, "mismatch": mc,
               "operating_point": lin_rows,
               "lyapunov": {"holds_from_s": lyap["holds_from_s"], "rows": lyap["rows"],
                            "beta_prior": beta_prior}}
    headline = (f"robot grid {'all within' if grid_ok else 'NOT all within'} "
                f"{lr.TARGET_X_PX:g}/{lr.TARGET_Y_PX:g} px; mismatch ±30 % at ±12 V: "
                f"{100 * rob12['within_rate']:.0f} % within {mc['threshold_px']:g} px")
    return StudyOutput(title="robust-eso: ablation, robot start grid, starts across the image, "
                             "±30 % mismatch, operating point", markdown=md, metrics=metrics,
                       figures=figures, headline=headline)
