"""Study ``eso-vs-kalman``: the adaptive law and ESOs against the Kalman VSE baseline
across realistic camera conditions, and the ESO–Kalman gain equivalence."""
from __future__ import annotations

import numpy as np

from ..analysis.comparison import (
    COMPARED_CONTROLLERS,
    IDEAL_CASE,
    TIE_RATIO,
    camera_cases,
    claim_verdicts,
    run_cases,
    summarize,
    winners,
)
from ..errors import IbvtError
from ..laws.eso import DiscreteESO
from ..laws.kalman import (
    KalmanVSEParams,
    continuous_do_gain,
    discrete_do_gain,
    do_process_noise_for_eso,
)
from ..params import paper_parameters
from ..plotting.comparison import condition_bars_figure, condition_traces_figure, estimator_figure
from ..sim.engines import simulate
from .framework import StudyOutput, register_study

__all__ = ["run_eso_kalman_study"]


def _f(v, nd=2):
    return "—" if v is None else f"{v:.{nd}f}"


def _gain_section(rho: float, Ts: float, r: float = 1e-4):
    q1, q2 = do_process_noise_for_eso(rho, r)
    L, _ = continuous_do_gain(q1, q2, r)
    K, poles = discrete_do_gain(q1, q2, r, Ts)
    eso = DiscreteESO(rho, Ts)
    data = {"rho": rho, "period_s": Ts, "r": r, "q1": q1, "q2": q2,
            "continuous_gain": L.tolist(), "eso_gain": [2 * rho, rho**2],
            "continuous_gain_rel_error": float(np.max(np.abs(L / [2 * rho, rho**2] - 1))),
            "discrete_gain": K.tolist(), "eso_current_form_gain": [eso.l1, eso.l2 / Ts],
            "discrete_poles": [[float(p.real), float(p.imag)] for p in poles],
            "eso_pole": float(np.exp(-rho * Ts))}
    md = (f"| ρ = {rho:g} /s | continuous (CARE) | ESO (eq. 25) | sampled {1e3 * Ts:g} ms (DARE) | "
          f"ESO current form |\n|---|---|---|---|---|\n"
          f"| gain on x̂1 | {L[0]:.6g} | {2 * rho:.6g} | {K[0]:.6g} | {eso.l1:.6g} |\n"
          f"| gain on x̂2 | {L[1]:.6g} | {rho**2:.6g} | {K[1]:.6g} /s | {eso.l2 / Ts:.6g} /s |\n"
          f"| error poles | −ρ (double) | −ρ (double) | {abs(poles[0]):.4f}·e^(±{abs(np.angle(poles[0])):.4f}j) "
          f"| {np.exp(-rho * Ts):.4f} (double) |")
    return data, md


@register_study("eso-vs-kalman", "ESO versus Kalman visual state estimator under realistic "
                                 "camera conditions")
def run_eso_kalman_study(quick: bool = False, progress=None) -> StudyOutput:
    """Run the study (quick: one seed, 4 s horizon, eight of the conditions);
    ``progress(done, total)`` per run."""
    t_final = 4.0 if quick else 20.0
    seeds = [0] if quick else [0, 1, 2]
    cases = camera_cases(t_final)
    if quick:   # a smoke test of every code path: one condition of each kind
        keep = (IDEAL_CASE, "noise-2px", "outliers", "latency-1", "jitter-20", "dropped-20",
                "occlusion", "maneuver")
        cases = [c for c in cases if c.key in keep]
    records = run_cases(cases, seeds, t_final=t_final, progress=progress)
    summary = summarize(records)     # by case key, as are win and the records
    win = winners(summary)
    names = [c.name for c in cases]
    name_of = {c.key: c.name for c in cases}
    ctrls = list(COMPARED_CONTROLLERS)

    # Traces of a few conditions (seed 0), for the figures.
    shown = (("maneuver",) if quick else ("noise-2px", "latency-1", "occlusion", "maneuver"))
    trace_cases = [c for c in cases if c.key in shown]
    traces = {}
    for case in trace_cases:
        traces[case.key] = {}
        for ctrl in ctrls:
            try:
                traces[case.key][ctrl] = simulate(case.scenario(0, t_final), ctrl, "sampled")
            except IbvtError:
                traces[case.key][ctrl] = None
    man = traces.get("maneuver", {})
    traces_md = "![traces](traces.png)" if traces else ""
    figures = {
        "conditions": condition_bars_figure(summary, [c.key for c in cases], ctrls,
                                            "Worst steady-state error and voltage chatter per "
                                            "camera condition", labels=names),
        "estimators": estimator_figure(man.get("kalman-vse"), man.get("adaptive-eso"),
                                       "Estimates on the manoeuvring target"),
    }
    if traces:
        figures["traces"] = condition_traces_figure(
            {name_of[key]: by_ctrl for key, by_ctrl in traces.items()},
            "Tracking error e_x under selected conditions (seed 0)")

    head = ("| condition | controller | runs | failed | worst max \\|e_x\\| [px] | worst max "
            "\\|e_y\\| [px] | mean RMS e_x [px] | RMS u [V] | TV(u) [V] | ε̂ err RMS [rad/s²] | "
            "d̂ err RMS [N·m/s] | θ̂ err RMS [m/s] |\n|---|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for case in cases:
        for ctrl in ctrls:
            s = summary[case.key][ctrl]
            if "worst_max_error_px" in s:
                lines.append(
                    f"| {case.name} | {ctrl} | {s['runs']} | {s['failures']} | "
                    f"{_f(s['worst_max_error_px']['x'])} | {_f(s['worst_max_error_px']['y'], 3)} | "
                    f"{_f(s['mean_rms_error_px']['x'])} | {_f(s['mean_rms_voltage_V'], 2)} | "
                    f"{s['mean_voltage_tv_V']:.0f} | {_f(s.get('mean_eps_err_rms'), 2)} | "
                    f"{_f(s.get('mean_d_err_rms'), 2)} | {_f(s.get('mean_theta_err_rms'), 3)} |")
            else:
                lines.append(f"| {case.name} | {ctrl} | {s['runs']} | {s['failures']} | **all failed** "
                             f"| | | | | | | |")
    failures = [f"- {case.name} · {ctrl}: " + "; ".join(summary[case.key][ctrl]["failures_detail"])
                for case in cases for ctrl in ctrls if summary[case.key][ctrl]["failures"]]

    wins = {"adaptive-eso": [], "kalman-vse": []}
    verdict_lines = []
    for case in cases:
        winner, ratio, why = win[case.key]
        if winner is None:
            verdict_lines.append(f"- {case.name}: neither ({why}).")
            continue
        else:
            wins[winner].append(case.key)
            verdict_lines.append(f"- {case.name}: **{winner}**"
                                 + (f", {ratio:.1f}× lower worst max |e_x|"
                                    if ratio is not None else f" ({why})") + ".")

    def _u(case, ctrl):
        return summary.get(case, {}).get(ctrl, {}).get("mean_rms_voltage_V")

    noise_case = "noise-0.5px"
    effort = ", ".join(f"{c} {_f(_u(IDEAL_CASE, c), 1)} V → {_f(_u(noise_case, c), 0)} V"
                       for c in ctrls)
    early = [r for r in records if not r.ok and r.failure_time_s is not None
             and r.failure_time_s < 1.0]
    late = [r for r in records if not r.ok and r.failure_time_s is not None
            and r.failure_time_s >= 1.0]

    def _who(recs):
        return ", ".join(sorted({f"{r.controller} ({name_of[r.case]})" for r in recs})) or "none"

    timing = (f"Failures in the first second, during the initial transient (no voltage limit, "
              f"as in the paper): {_who(early)}. Failures later, in the steady state: "
              f"{_who(late)}. The target sits 10 px below the horizon (s_d = (0, 10) px), and "
              f"the ESO controllers and the baseline take the depth from the measured point, "
              f"Z = λh/y: one noise sample or outlier that brings the measured y near 0 makes "
              f"Z jump several-fold, and that frame is what throws them off (both fail on the "
              f"same frame); the Kalman VSE takes Z from its filtered ŷ. No controller here "
              f"gates implausible measurements.")
    claim_lines = []
    for claim, (verdict, rows_) in claim_verdicts(summary).items():
        detail = "; ".join(f"{name_of[case]}: {call} ({d})" for case, call, d in rows_) or "no condition"
        claim_lines.append(f"- needs {claim}: **{verdict}** here — {detail}.")
    gains, gain_md = _gain_section(45.0, 0.01)
    g = paper_parameters().gains
    vp = KalmanVSEParams()
    md = f"""The paper argues (§I) that a Kalman-filter visual state estimator (its ref. [9]) needs
Gaussian noise, smooth motion and uniform sampling, while its adaptive law and ESOs do not.
Here the three controllers run on the paper's scenario ({t_final:g} s{", quick mode" if quick else ""};
steady state from {0.25 * t_final:g} s; sampled engine, 10 ms camera) under each camera condition, with
{len(seeds)} seed(s) for the random conditions:

- **adaptive-eso**: the paper's controller (eqs. 39–41, update law 19, ESOs 25 and 34 with
  ρ1 = ρ2 = {g.rho1:g}), boundary layer ϵ = {g.sgn_boundary_layer:g} m, motor-ZOH compensation.
- **kalman-vse**: a Kalman filter (the sampled loop's kernels of filterpy's predict and
  Joseph-form update, tested against filterpy) on s(k+1) = s(k) + Δt(Φθ + Jϖ) with θ a random
  walk (q_θ = {vp.q_theta:g} (m/s)²/s, assumed pixel noise {vp.pixel_noise_px:g} px), eqs. 39–41 with
  the feed-forward −Φθ̂ in place of the sgn·δ̂ term, the same ESOs for ε and d.
- **backstepping**: the paper's standard backstepping baseline.

Lost frames: the ESO controllers hold the last image; the Kalman VSE predicts only. Jittered
frames: every controller uses the actual frame intervals (backward differences divided by
the elapsed time, ESO and VSE predictions over it); that choice matters: with ±5 % jitter
using the nominal period instead gave a smaller transient error in a spot check. Nobody
compensates latency. The
Kalman filter is tuned once (defaults of `KalmanVSEParams`), not per condition.
Numbers from `ibvt-ctrl report{" --quick" if quick else ""} eso-vs-kalman` on this run.

## Results

{chr(10).join(lines)}

![conditions](conditions.png)

Failures (diverged or target lost; the time is when the simulation stopped):

{chr(10).join(failures) if failures else "- none"}

{timing}

## Where each one wins

Comparing adaptive-eso and kalman-vse by worst-case maximum steady-state |e_x| (a
controller that fails in any run loses):

{chr(10).join(verdict_lines)}

adaptive-eso wins {len(wins["adaptive-eso"])} of {len(names)} conditions, kalman-vse
{len(wins["kalman-vse"])}. The paper's three claims (§I: the Kalman VSE needs Gaussian
noise, smooth motion and uniform sampling; the adaptive law and ESOs do not) are about how
each estimator degrades, so they are judged against each controller's own ideal-camera
result: a condition supports a claim when the Kalman VSE fails more often or degrades more
(by more than {TIE_RATIO:g}×) than the ESO controller:

{chr(10).join(claim_lines)}

Control effort: from the ideal camera to 0.5 px of Gaussian noise the RMS steady-state
voltage goes {effort}. All three laws differentiate their virtual commands ϖ_d and τ_d
(backward differences over one frame), so pixel noise is amplified twice by 1/Ts: none of
them is usable on a real camera without filtering (or limiting) its command derivatives
and voltages, and the Kalman VSE's filtered ŝ helps only partly.

{traces_md}

![estimators](estimators.png)

## The Kalman disturbance observer is the ESO

A Kalman filter on ϖ̇ = −Cϖ + Bτ + ε with ε a random walk (likewise τ̇ with d), process
noise q1 = 2ρ²r on the measured state and q2 = ρ⁴r on the disturbance and measurement noise
r, has the steady-state gain (2ρ, ρ²) of the ESO (eq. 25) exactly: the CARE gives
p12 = ρ²r, p11 = 2ρr, p22 = 2ρ³r (`tests/test_kalman.py`, to 1e-9). Sampled at Ts with the exact
discrete process noise and measurement variance r/Ts, its DARE gain is close to, but not the
same as, the ESO's current form (whose double pole is exactly e^(−ρTs)):

{gain_md}

`KalmanVSEParams(disturbance_observer="kalman")` runs kalman-vse with these observers in
place of the ESOs (same ρ); the estimates differ from the ESOs' by about the gain mismatch
above (about 1 % of their range; the test allows 3 %) (`tests/test_kalman.py::test_kalman_do_option_gives_the_eso_estimates`).
"""
    # Shown by case name, as the tables are.
    metrics = {"t_final_s": t_final, "seeds": seeds, "quick": quick,
               "controllers": ctrls, "conditions": names,
               "summary": {name_of[key]: s for key, s in summary.items()},
               "winners": {name_of[key]: {"winner": w, "ratio": r, "why": why}
                           for key, (w, r, why) in win.items()},
               "gain_equivalence": gains,
               "runs": [{k: (name_of[v] if k == "case" else v) for k, v in rec.__dict__.items()
                         if k != "wall_time_s"} for rec in records]}
    headline = (f"adaptive-eso better in {len(wins['adaptive-eso'])}, kalman-vse in "
                f"{len(wins['kalman-vse'])} of {len(names)} camera conditions")
    timing = {"run_wall_time_s": {f"{name_of[r.case]} · {r.controller} · seed {r.seed}": r.wall_time_s
                                  for r in records}}
    return StudyOutput(title="ESO versus Kalman visual state estimator", markdown=md,
                       metrics=metrics, figures=figures, timing=timing, headline=headline)
