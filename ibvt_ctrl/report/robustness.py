"""Studies ``mismatch`` (plant/model mismatch Monte Carlo), ``actuator-limits`` (motor
voltage limits) and ``lyapunov`` (the bound of eq. 47 along the paper run)."""
from __future__ import annotations

import numpy as np

from ..analysis import lyapunov as ly
from ..analysis import robustness as rb
from ..analysis import roundoff as ro
from ..laws.options import ControllerOptions
from ..plotting.robustness import actuator_limits_figure, lyapunov_figure, mismatch_figure
from ..scenario import paper_scenario
from ..sim.engines import simulate
from .framework import StudyOutput, register_study

__all__ = ["run_mismatch_study", "run_actuator_limits_study", "run_lyapunov_study",
           "MC_SEED", "MC_THRESHOLD_PX"]

#: Seed of the mismatch Monte Carlo (numpy default_rng).
MC_SEED = 20240605
#: Success threshold on the steady-state max |e_x|, |e_y| [px].
MC_THRESHOLD_PX = 20.0
#: RK4 substeps per 10 ms sample for these runs (2 ms steps; the metrics agree with the
#: default 1 ms steps to 1e-5 px on the paper scenario).
SUBSTEPS = 5
ENGINE = "sampled"


def _fmt(v, nd=2):
    return "—" if v is None else f"{v:.{nd}f}"


@register_study("mismatch", "Plant/model mismatch Monte Carlo (±10 %, ±30 %)")
def run_mismatch_study(quick: bool = False) -> StudyOutput:
    n = 2 if quick else 12
    t_final = 3.0 if quick else 10.0
    base = paper_scenario(t_final=t_final, steady_state_from=t_final / 2)
    levels = (0.1, 0.3)
    recs = {lv: rb.monte_carlo(lv, n, seed=MC_SEED + k, base=base, engine=ENGINE,
                               engine_kwargs=dict(substeps=SUBSTEPS))
            for k, lv in enumerate(levels)}
    nominal = {c: rb.run_summary(base, c, ENGINE, engine_kwargs=dict(substeps=SUBSTEPS))
               for c in ("backstepping", "adaptive-eso")}
    summ = {lv: rb.monte_carlo_summary(r, MC_THRESHOLD_PX) for lv, r in recs.items()}
    # Each run with its round-off ensemble (analysis.roundoff): a sample succeeds over the
    # ensemble when every member completes within the threshold.
    for lv, rs in recs.items():
        for c in summ[lv]:
            mine = [r for r in rs if r["summary"].controller == c]
            ens = ro.ensemble_check([r["scenario"] for r in mine], c, substeps=SUBSTEPS)
            ok = [e["max_abs_error_px_x"].lost == 0
                  and max(e["max_abs_error_px_x"].high, e["max_abs_error_px_y"].high)
                  <= MC_THRESHOLD_PX for e in ens]
            summ[lv][c]["ensemble_success_rate"] = sum(ok) / len(ok)
            summ[lv][c]["round_off_chaotic_runs"] = sum(bool(e["chaotic"]) for e in ens)
    lines = ["| plant perturbation | controller | runs | completed | success (≤ "
             f"{MC_THRESHOLD_PX:g} px) | success over the round-off ensembles | chaotic runs | median max \\|e_x\\| [px] | worst max \\|e_x\\| / \\|e_y\\| [px] | failures (sample: error at t) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for lv, s in summ.items():
        for c, v in s.items():
            w = v["worst_max_error_px"]
            fails = ", ".join(f"{f['sample']}: {f['error']} at {_fmt(f['t_s'])} s" for f in v["failures"]) or "none"
            lines.append(f"| ±{100 * lv:g} % | {c} | {v['runs']} | {100 * v['completed_rate']:.0f} % | "
                         f"{100 * v['success_rate']:.0f} % | {100 * v['ensemble_success_rate']:.0f} % | "
                         f"{v['round_off_chaotic_runs']} | {_fmt(v['median_max_error_x_px'])} | "
                         f"{_fmt(w[0]) if w else '—'} / {_fmt(w[1], 3) if w else '—'} | {fails} |")
    nom_lines = [f"- nominal plant, {c}: max |e_x| = {_fmt(s.max_error_px[0])} px, |e_y| = "
                 f"{_fmt(s.max_error_px[1], 3)} px" if s.completed else f"- nominal plant, {c}: {s.error_type}"
                 for c, s in nominal.items()]
    # Which factors go with the failures at the larger level.
    fail_factors = [r["factors"] for r in recs[levels[-1]] if not r["summary"].completed
                    and r["summary"].controller == "adaptive-eso"]
    ff_line = ""
    if fail_factors:
        keys = list(fail_factors[0])
        ok_f = [r["factors"] for r in recs[levels[-1]] if r["summary"].completed
                and r["summary"].controller == "adaptive-eso"]
        diffs = []
        for k in keys:
            a = np.mean([f[k] for f in fail_factors])
            b = np.mean([f[k] for f in ok_f]) if ok_f else np.nan
            diffs.append((abs(a - b) if np.isfinite(b) else 0.0, k, a, b))
        diffs.sort(reverse=True)
        ff_line = ("Mean factors of the failed adaptive-eso samples at ±30 % against the completed "
                   "ones (largest differences): " + "; ".join(
                       f"{k}: {a:.2f} vs {b:.2f}" for _, k, a, b in diffs[:4]) + ".")
    figures = {"mismatch": mismatch_figure(
        recs, MC_THRESHOLD_PX, f"Steady-state error with a perturbed plant, nominal controller model ({n} samples per level)")}
    md = f"""
The controllers keep the nominal model (`Scenario.model_params` = paper parameters) while the
true plant (`Scenario.params`) has M̄11, M̄22, M̄12 (kept symmetric; positive definite at these
levels), R, K1, K2 (per motor), r, b and h scaled by independent uniform factors in
[1 − level, 1 + level]. h changes the true depth Z = λh/y, which the camera measures, so the
controller sees the true Z. Paper scenario (θ, ε, d̄ of §IV, d̄ read as d), {t_final:g} s,
steady state from {t_final / 2:g} s; engine `"{ENGINE}"` (10 ms controller, default options,
{SUBSTEPS} RK4 substeps per sample), `numpy.random.default_rng({MC_SEED} + level index)`;
{n} samples per level{' (quick mode: few samples, short horizon — indicative only)' if quick else ''}.
Success = the run completes (no divergence: finite states, image point within 100 image
half-widths; no y ≤ 0) **and** steady-state max |e_x|, |e_y| ≤ {MC_THRESHOLD_PX:g} px. Numbers produced by
`ibvt-ctrl report mismatch{' --quick' if quick else ''}`.

{chr(10).join(nom_lines)}

{chr(10).join(lines)}

Standard backstepping never meets {MC_THRESHOLD_PX:g} px, even on the nominal plant (its steady-state
error is set by the uncompensated target motion). {ff_line}

![mismatch](mismatch.png)
"""
    metrics = {"seed": MC_SEED, "threshold_px": MC_THRESHOLD_PX, "samples_per_level": n,
               "t_final_s": t_final, "engine": ENGINE, "substeps": SUBSTEPS, "quick": quick,
               "perturbed": list(rb.PERTURBED),
               "summary": {f"{lv:g}": s for lv, s in summ.items()},
               "nominal": {c: s.as_dict() for c, s in nominal.items()},
               "runs": {f"{lv:g}": [{"sample": r["sample"], "factors": r["factors"],
                                     **r["summary"].as_dict()} for r in rs]
                        for lv, rs in recs.items()}}
    headline = "; ".join(
        f"±{100 * lv:g} %: " + ", ".join(
            f"{c} {100 * v['success_rate']:.0f} % success"
            + (f" ({100 * v['ensemble_success_rate']:.0f} % over the round-off ensembles)"
               if v["ensemble_success_rate"] != v["success_rate"] else "")
            for c, v in s_.items()) for lv, s_ in summ.items())
    return StudyOutput(title="Plant/model mismatch Monte Carlo (±10 %, ±30 %)", markdown=md,
                       metrics=metrics, figures=figures, headline=headline)


@register_study("actuator-limits", "Motor voltage limits ±6, ±12, ±24, ±48 V")
def run_actuator_limits_study(quick: bool = False) -> StudyOutput:
    t_final = 3.0 if quick else 20.0
    base = paper_scenario(t_final=t_final)
    band = 20.0
    runs = rb.actuator_limit_runs((None, 48.0, 24.0, 12.0, 6.0),
                                  ("backstepping", "adaptive-eso", "robust-eso"), base=base,
                                  engine=ENGINE, engine_kwargs=dict(substeps=SUBSTEPS),
                                  band_px=band)
    # Each run rerun with its start moved by ±1e-12 (analysis.roundoff): a saturated run's
    # steady error is round-off chaotic and is shown as the ensemble's range.
    for r in runs:
        ens = ro.ensemble_check([base], r["controller"], options=ControllerOptions(
            camera_noise_px=0.0, voltage_limit=r["limit_V"]), substeps=SUBSTEPS)[0]
        r["ensemble"] = ens
    n_chaotic = sum(1 for r in runs if r["ensemble"]["chaotic"])

    def steady(r):
        ex, ey = r["ensemble"]["max_abs_error_px_x"], r["ensemble"]["max_abs_error_px_y"]
        if not r["ensemble"]["chaotic"]:
            return f"{r['summary'].max_error_px[0]:.2f} / {r['summary'].max_error_px[1]:.3f}"
        return f"{ro.range_text(ex, 1)} / {ro.range_text(ey, 2)}"

    lines = ["| controller | limit | outcome | peak ‖e1‖ [px] | x overshoot [px] | settles in "
             f"{band:g} px at [s] | steady max \\|e_x\\| / \\|e_y\\| [px] | max \\|u\\| [V] | time saturated | δ̂ at end [m/s] | steady max ‖d̂‖ [N·m/s] |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        lab = "none" if r["limit_V"] is None else f"±{r['limit_V']:g} V"
        s, tr = r["summary"], r["transient"]
        if not s.completed:
            lines.append(f"| {r['controller']} | {lab} | **{s.error_type}** at {_fmt(s.error_time_s)} s | | | | | | |")
            continue
        lines.append(f"| {r['controller']} | {lab} | ok | {tr['peak_error_px']:.0f} | {tr['overshoot_x_px']:.0f} | "
                     f"{'never' if tr['settling_time_s'] is None else _fmt(tr['settling_time_s'])} | "
                     f"{steady(r)} | {tr['max_abs_voltage_V']:.0f} | "
                     f"{100 * tr['saturated_fraction']:.0f} % | "
                     + (f"{tr['delta_hat_final'][0]:.2f}, {tr['delta_hat_final'][1]:.2f} | {tr['d_hat_max_ss']:.3g} |"
                        if r["controller"] in ("adaptive-eso", "robust-eso") else "— | — |"))
    free = {r["controller"]: r for r in runs if r["limit_V"] is None}
    umax = {c: (r["transient"]["max_abs_voltage_V"] if r["transient"] else None) for c, r in free.items()}
    uss = {c: (r["transient"]["steady_max_abs_voltage_V"] if r["transient"] else None) for c, r in free.items()}
    limited_adaptive = [r for r in runs if r["controller"] == "adaptive-eso" and r["limit_V"] is not None and r["transient"]]
    d_true = free["adaptive-eso"]["transient"]["d_max_ss"] if free.get("adaptive-eso", {}).get("transient") else None
    bs = [r for r in runs if r["controller"] == "backstepping" and r["summary"].completed]
    bs_free = next((r for r in bs if r["limit_V"] is None), None)
    bs_note = ""
    if bs_free is not None:
        same = all(abs(r["summary"].max_error_px[0] - bs_free["summary"].max_error_px[0])
                   <= 0.05 * bs_free["summary"].max_error_px[0] for r in bs)
        bs_note = ("The standard backstepping, which integrates nothing, only loses transient "
                   "accuracy (larger peak and overshoot) and returns to its unlimited steady-state error "
                   "under every limit." if same else
                   "The standard backstepping, which integrates nothing, loses steady-state accuracy "
                   "progressively as the limit tightens (table).")
    windup = ""
    if limited_adaptive and d_true is not None:
        windup = ("With a limit, the proposed controller's steady-state error is far worse than without: "
                  + "; ".join(f"±{r['limit_V']:g} V: δ̂ ends at [{r['transient']['delta_hat_final'][0]:.1f}, "
                              f"{r['transient']['delta_hat_final'][1]:.1f}] m/s and ‖d̂‖ reaches "
                              f"{r['transient']['d_hat_max_ss']:.3g} N·m/s" for r in limited_adaptive)
                  + f" (true bound [0.5, 3.6] m/s, true ‖d‖ ≤ {d_true:.2f} N·m/s). The bound estimate of "
                  "eq. 19 only grows, so the large errors of a saturated transient wind it up; the numbers are "
                  "consistent with the larger δ̂ keeping the command saturated, and the torque-rate estimate "
                  "d̂ runs away although the ESO is told the applied voltage. " + bs_note + " robust-eso "
                  "(`docs/robust.md`: visual ESO, bounded adaptation, scaled layer, command limits) is the "
                  "controller built for a real supply: its rows above, and ten minutes of it in the "
                  "`long-run` study.")
    # Rounding sensitivity: the same limited adaptive-eso runs on the other backend, which
    # differs from the default (compiled) one in the last bit of tanh (docs/performance.md).
    limited = tuple(r["limit_V"] for r in limited_adaptive)
    other = rb.actuator_limit_runs(limited, ("adaptive-eso",), base=base, engine=ENGINE,
                                   engine_kwargs=dict(substeps=SUBSTEPS, backend="reference"),
                                   band_px=band) if limited else []
    spread = []
    for r, o in zip(limited_adaptive, other):
        a = r["summary"].max_error_px[0]
        b = o["summary"].max_error_px[0] if o["summary"].completed else float("nan")
        spread.append({"limit_V": r["limit_V"], "compiled_px": a, "numpy_px": b,
                       "relative_difference": abs(a - b) / max(a, b)})
    sensitivity = ""
    if spread:
        worst = max(d["relative_difference"] for d in spread)
        sensitivity = (
            "Under saturation the loop amplifies last-bit rounding differences: the same limited "
            "runs on the per-sample numpy reference engine (identical operations, another `tanh` rounding) give steady "
            "max |e_x| of " + ", ".join(f"{d['numpy_px']:.0f} px (±{d['limit_V']:g} V)" for d in spread)
            + " against " + ", ".join(f"{d['compiled_px']:.0f} px" for d in spread)
            + f" above, up to {100 * worst:.0f} % apart. Read these steady errors to that "
            "precision; the windup and its size against the unlimited run do not depend on it. "
            "Without a limit the two backends agree to 1e-15.")
    figures = {"actuator_limits": actuator_limits_figure(
        runs, f"Paper scenario with motor voltage limits (sampled 10 ms, {t_final:g} s)")}
    md = f"""
Paper scenario, {t_final:g} s (steady state from {base.steady_state_start:g} s), each controller with
`ControllerOptions(voltage_limit=V)` (symmetric clip of u; the torque ESO is told the applied
voltage), engine `"{ENGINE}"` at 10 ms. Without a limit the proposed controller asks for up to
**{_fmt(umax.get('adaptive-eso'), 0)} V** in the first samples and the baseline for
{_fmt(umax.get('backstepping'), 0)} V: the paper's design assumes an ideal voltage source. In steady state
(t ≥ {base.steady_state_start:g} s) they need only {_fmt(uss.get('adaptive-eso'), 1)} V and {_fmt(uss.get('backstepping'), 1)} V,
so every limit here acts on the transient first.
Settling: the first time after which ‖e1‖ stays within {band:g} px. Numbers produced by
`ibvt-ctrl report actuator-limits{' --quick' if quick else ''}`.

{chr(10).join(lines)}

**Round-off chaotic runs: {n_chaotic} of {len(runs)}.** Each run was rerun with its initial
image point moved by ±1e-12·|s| (five reruns, `ibvt_ctrl.analysis.roundoff`); a run whose steady
error spreads over that ensemble by more than max(1 %, 0.01 px) is shown as the ensemble's
range: its exact size is decided by the last bits of the arithmetic, which differ between
CPUs.

{windup}

{sensitivity}

![actuator limits](actuator_limits.png)
"""
    metrics = {"t_final_s": t_final, "band_px": band, "engine": ENGINE, "quick": quick,
               "runs": [{"controller": r["controller"], "limit_V": r["limit_V"],
                         **r["summary"].as_dict(), "transient": r["transient"],
                         "round_off_chaotic": r["ensemble"]["chaotic"],
                         "ensemble": {k: v.as_dict() for k, v in r["ensemble"].items()
                                      if isinstance(v, ro.EnsembleMetric)}} for r in runs],
               "round_off_chaotic_runs": n_chaotic,
               "backend_sensitivity": spread}
    def _limited(c):
        def one(r):
            if not r["summary"].completed:
                return r["summary"].error_type
            ex = r["ensemble"]["max_abs_error_px_x"]
            return (f"{ex.low:.0f}–{ex.high:.0f} px (chaotic)" if ex.chaotic
                    else f"{r['summary'].max_error_px[0]:.1f} px")
        return ", ".join(f"±{r['limit_V']:g} V " + one(r)
                         for r in runs if r["controller"] == c and r["limit_V"] is not None)

    headline = (f"steady max |e_x| with limits: adaptive-eso {_limited('adaptive-eso')}; "
                f"robust-eso {_limited('robust-eso')}")
    return StudyOutput(title="Motor voltage limits ±6, ±12, ±24, ±48 V", markdown=md,
                       metrics=metrics, figures=figures, headline=headline)


@register_study("lyapunov", "Lyapunov function V(t) (eq. 42) and the bound of eq. 47")
def run_lyapunov_study(quick: bool = False) -> StudyOutput:
    t_final = 6.0 if quick else 20.0
    sc = paper_scenario(t_final=t_final)
    res = simulate(sc, "adaptive-eso", ENGINE, substeps=SUBSTEPS)
    grid = (0.0, 0.5, 1.0, 2.0, 3.0, 5.0)
    chk = ly.check_lyapunov_bound(res, grid)
    rows = chk["rows"]
    lines = ["| T_m [s] | ξ12 = max‖ε−ε̂‖ | ξ22 = max‖d−d̂‖ | β = max δ̃ᵀWδ̃ | μ | ζ | μ/ζ | V(T_m) | holds | smallest μ that would hold | max V late / (μ/ζ) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['T_m_s']:g} | {r['xi12']:.3g} | {r['xi22']:.3g} | {r['beta']:.2e} | {r['mu']:.3g} | "
                     f"{r['zeta']:g} | {r['mu_over_zeta']:.3g} | {r['V_Tm']:.3g} | "
                     f"{'yes' if r['holds'] else 'no, first at ' + _fmt(r['first_violation_s']) + ' s'} | "
                     f"{r['mu_needed']:.3g} | {r['late_V_over_ultimate']:.2e} |")
    g = sc.params.gains
    row_2s = next((r for r in rows if r["T_m_s"] == 2.0), rows[-1])
    holds_all = all(r["holds"] for r in rows)
    terms = {"βλmin(Γ)": row_2s["beta"] * row_2s["lambda_min"], "σξ12² (ε ESO, rad/s²)": g.sigma * row_2s["xi12"] ** 2,
             "σξ22² (d ESO, N·m/s)": g.sigma * row_2s["xi22"] ** 2}
    dominant = max(terms, key=terms.get)
    early = ", ".join(f"ξ12 = {r['xi12']:.3g}, ξ22 = {r['xi22']:.3g} from T_m = {r['T_m_s']:g} s"
                      for r in rows if r["T_m_s"] < 1.0)
    figures = {"lyapunov": lyapunov_figure(
        res, [r for r in rows if r["T_m_s"] in (0.5, 1.0, 2.0)],
        "V(t) along the paper run (adaptive-eso, sampled 10 ms) and the bound of eq. 47")}
    md = f"""
V(t) = ½(e1ᵀe1 + δ̃ᵀWδ̃ + e2ᵀe2 + e3ᵀe3) (eq. 42, SI units: e1 in m, e2 in rad/s, e3 in N·m) is
the controller output `V`, with δ = [0.5, 3.6] m/s (the bound of θ including its e^(−t) term) and
W = {g.W[0][0]:g}·I. Paper run, {t_final:g} s, adaptive-eso, engine `"{ENGINE}"` (10 ms). Numbers produced by
`ibvt-ctrl report lyapunov{' --quick' if quick else ''}`.

Eq. 46–47 with the paper's values: λmin(Γ) = {rows[0]['lambda_min']:g} /s (Γ1 = Γ2 = Γ3 = diag(4, 4)),
**ζ = 2λmin(Γ) = {rows[0]['zeta']:g} /s**, σ = {g.sigma:g} s, μ = βλmin(Γ) + σ(ξ12² + ξ22²). The paper gives
neither ξ12, ξ22 (the ESO error bounds after T_m of Lemmas 1–2), nor β (δ̃ changes with δ̂) nor
T_m. **Choice:** ξ12 = max_(t ≥ T_m) ‖ε − ε̂‖ and ξ22 = max_(t ≥ T_m) ‖d − d̂‖ measured on the run,
β = max_(t ≥ T_m) δ̃ᵀWδ̃, and T_m scanned.

{chr(10).join(lines)}

**Result.** {'The bound of eq. 47 holds at every sample from every T_m tried' if holds_all else 'The bound of eq. 47 holds from T_m = ' + _fmt(chk['holds_from_s']) + ' s'}
({'from t = 0' if chk['holds_from_s'] == 0.0 else ''}), but only because μ is large: with T_m = {row_2s['T_m_s']:g} s,
μ = {row_2s['mu']:.3g} (dominated by {dominant} = {terms[dominant]:.3g}) while the smallest μ
that would still make eq. 47 hold on this run is {row_2s['mu_needed']:.3g}; late in the run V stays
{row_2s['late_V_over_ultimate']:.1e} times the ultimate bound μ/ζ. In the first second the ESOs peak
({early}), so μ and the bound are huge there: the theorem's "after a finite time T_m" matters. The bound mixes units (m², (rad/s)², (N·m)²) as
the paper's proof does; V is dominated by e2 and e3, so the image error is barely visible in it.

![V and the bound](lyapunov.png)
"""
    metrics = {"t_final_s": t_final, "engine": ENGINE, "quick": quick, "rows": rows,
               "holds_from_s": chk["holds_from_s"], "V_max": float(np.max(res["V"])),
               "V_final": float(res["V"][-1])}
    headline = (f"eq. 47 holds from t = {chk['holds_from_s']:g} s with ζ = 2λmin(Γ), "
                f"μ = {row_2s['mu']:.3g} (needed: {row_2s['mu_needed']:.3g})"
                if chk["holds_from_s"] is not None else "eq. 47 does not hold on this run")
    return StudyOutput(title="Lyapunov function V(t) (eq. 42) and the bound of eq. 47",
                       markdown=md, metrics=metrics, figures=figures, headline=headline)
