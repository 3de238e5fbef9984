"""Study ``paper``: the reproduction of §IV (Figs. 3–5 and the error table)."""
from __future__ import annotations

import numpy as np

from ..analysis.paper import (
    PAPER_MAX_ERROR_PX,
    TARGET_MAX_ERROR_PX,
    Variant,
    period_sweep_variants,
    reproduction_variants,
    run_variant,
)
from ..plotting.animation import image_plane_animation
from ..plotting.paper import (
    image_plane_figure,
    period_sweep_figure,
    tracking_error_figure,
    voltage_figure,
)
from ..scenario import paper_scenario
from .framework import StudyOutput, register_study

__all__ = ["run_paper_study", "run_order"]


def _fmt(v, nd=2):
    return "—" if v is None else f"{v:.{nd}f}"


def _table(rows, skipped=()) -> str:
    head = ("| run | max \\|e_x\\| [px] | max \\|e_y\\| [px] | RMS e_x [px] | max \\|u\\| t≥5 s [V] "
            "| max \\|u\\| [V] | TV(u) t≥5 s [V] | wall [s] |\n|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        if r["ok"]:
            lines.append(f"| {r['label']} | {_fmt(r['max_x_px'])} | {_fmt(r['max_y_px'], 3)} | "
                         f"{_fmt(r['rms_x_px'])} | {_fmt(r['max_u_ss_V'], 1)} | {_fmt(r['max_u_V'], 0)} | "
                         f"{r['tv_u_V']:.0f} | {r['wall_time_s']:.3g} |")
        else:
            lines.append(f"| {r['label']} | **{r['error_type']}** at t = {_fmt(r['error_time_s'], 3)} s "
                         f"| | | | | | {r['wall_time_s']:.3g} |")
    lines += [f"| {label} | *not run: a slow demonstration, `ibvt-ctrl report paper "
              f"--slow-demos` runs it* | | | | | | |" for label in skipped]
    return "\n".join(lines)


def _verdicts(rows) -> list:
    target_x, target_y = TARGET_MAX_ERROR_PX["adaptive-eso"]
    out = []
    # The baseline run of each engine and period, to compare each proposed run with.
    baseline = {(r["engine"], r["period_ms"]): r for r in rows
                if r["controller"] == "backstepping" and r["ok"]}
    for r in rows:
        if r["controller"] != "adaptive-eso":
            continue
        if not r["ok"]:
            out.append(f"- {r['label']}: **fails** ({r['error_type']} at t = "
                       f"{_fmt(r['error_time_s'], 3)} s): {r['error']}")
            continue
        meets = r["max_x_px"] <= target_x and r["max_y_px"] <= target_y
        ref = baseline.get((r["engine"], r["period_ms"])) or baseline.get(("sampled", 10.0))
        ratio = f"; baseline/proposed x ratio {ref['max_x_px'] / r['max_x_px']:.1f}" if ref else ""
        why = ""
        if not meets:
            why = (" — misses the target: the boundary layer that keeps this loop chatter-free "
                   "at this rate (or with a 10 ms command filter) acts as a finite gain, and the "
                   "error it leaves is set by that gain" if r["max_u_ss_V"] < 50 else
                   " — misses the target: the loop chatters (steady-state voltage "
                   f"{r['max_u_ss_V']:.0f} V), so the error is set by the chattering")
        out.append(f"- {r['label']}: {r['max_x_px']:.2f} px x, {r['max_y_px']:.3f} px y → "
                   f"{'**meets**' if meets else '**does not meet**'} the target "
                   f"(≤ {target_x} px x, ≤ {target_y} px y){ratio}{why}.")
    return out


def run_order(variants) -> list:
    """The order to run ``variants`` in (indices): the python-control runs first, then the
    others, each group in its listed order. A parallel report compiles the simulation
    loops in another worker meanwhile; the sampled runs among them in the table had made
    this worker compile them too (22 s of a cold report's CPU, measured 2026-12-16)."""
    return sorted(range(len(variants)), key=lambda i: variants[i].engine != "python-control")


# compiled_start=False: the study starts with its python-control runs (run_order)
@register_study("paper", "§IV reproduction: proposed adaptive-ESO controller vs standard backstepping",
                compiled_start=False)
def run_paper_study(quick: bool = False, progress=None, slow_demos: bool = False) -> StudyOutput:
    base = paper_scenario(t_final=5.0) if quick else paper_scenario()
    listed = reproduction_variants(quick)
    variants = [v for v in listed if slow_demos or not v.slow]
    skipped = [v.label for v in listed if v not in variants]
    periods = (10,) if quick else (1, 2, 5, 10, 20)
    total = len(variants) + (2 if quick else 4) + 2 + 4 * len(periods)
    done = [0]

    def run(v, sc):
        rec = run_variant(v, sc)
        done[0] += 1
        if progress is not None:
            progress(done[0], total)
        return rec

    done_by_index = {i: run(variants[i], base) for i in run_order(variants)}
    recs = [done_by_index[i] for i in range(len(variants))]
    rows = [r.row() for r in recs]
    by_key = {r.variant.key: r for r in recs}

    # How d̄ enters eq. 14: both readings, sampled 10 ms.
    reading = []
    for dr in (("voltage",) if quick else ("torque-rate", "voltage")):
        for ctrl in ("backstepping", "adaptive-eso"):
            rec = run(Variant(f"{ctrl} · d̄ read as {dr}", ctrl, "sampled",
                              scenario=dict(d_reading=dr), key=f"{ctrl}/d-read-as-{dr}"), base)
            reading.append(rec.row() | {"d_reading": dr})

    # The 512 × 512 field of view, which the paper's simulation does not limit.
    fov = [run(Variant(f"{ctrl} · sampled 10 ms · field-of-view check on", ctrl,
                       "sampled", scenario=dict(fov_check=True), key=f"{ctrl}/fov-check"),
               base).row()
           for ctrl in ("backstepping", "adaptive-eso")]

    sweep, sweep_series = [], {}     # rows; (label, rows) of each series, by variant key
    for v in period_sweep_variants(periods):
        row = run(v, base).row() | {"variant": v.label}
        sweep.append(row)
        sweep_series.setdefault(v.key, (v.label, []))[1].append(row)

    # Engine agreement on the same controller settings.
    agree = []
    for ctrl, continuous_key, sampled_key in (
            ("backstepping", "backstepping/python-control", "backstepping/sampled-10ms"),
            ("adaptive-eso", "proposed/python-control", "proposed/sampled-10ms")):
        a, b = by_key.get(continuous_key), by_key.get(sampled_key)
        if a is None or b is None or not (a.ok and b.ok):
            continue
        n = min(len(a.result.t), len(b.result.t))
        d = np.abs(a.result.e1_px[:n] - b.result.e1_px[:n])
        mask = a.result.t[:n] >= base.steady_state_start
        agree.append({"controller": ctrl, "max_diff_px_all": d.max(0).tolist(),
                      "max_diff_px_ss": d[mask].max(0).tolist()})

    figures = {}
    baseline_continuous = by_key["backstepping/python-control"]
    baseline_sampled = by_key["backstepping/sampled-10ms"]
    proposed_continuous = by_key.get("proposed/python-control")       # not in quick mode
    proposed_sampled = by_key["proposed/sampled-10ms"]
    proposed_fast = by_key.get("proposed/sampled-2ms")                 # not in quick mode
    proposed = [r.result for r in (proposed_continuous, proposed_sampled, proposed_fast)
                if r is not None and r.ok]
    baseline = [r.result for r in (baseline_continuous, baseline_sampled) if r.ok]
    figures["fig3_image_plane_proposed"] = image_plane_figure(
        proposed, "Fig. 3: projection on the image plane, proposed controller")
    figures["fig4_image_plane_backstepping"] = image_plane_figure(
        baseline, "Fig. 4: projection on the image plane, standard backstepping")
    figures["fig5_tracking_errors"] = tracking_error_figure(
        baseline[:1] + proposed, "Fig. 5: tracking errors of both methods",
        paper_max={"proposed": PAPER_MAX_ERROR_PX["adaptive-eso"],
                   "backstepping": PAPER_MAX_ERROR_PX["backstepping"]})
    figures["voltages"] = voltage_figure(baseline[:1] + proposed[:2],
                                         "Motor voltages (no limit, as in the paper)")
    animated = [r.result for r in (baseline_sampled, proposed_sampled) if r.ok]
    animations = ({"image_plane": image_plane_animation(
        animated, "§IV image plane", n_frames=12 if quick else 80)} if animated else {})
    figures["period_sweep"] = period_sweep_figure(
        list(sweep_series.values()), "Steady-state error against camera period (sampled engine)")

    paper_baseline_x, paper_baseline_y = PAPER_MAX_ERROR_PX["backstepping"]
    paper_proposed_x, paper_proposed_y = PAPER_MAX_ERROR_PX["adaptive-eso"]
    sweep_lines = ["| variant | period [ms] | max \\|e_x\\| [px] | max \\|e_y\\| [px] | max \\|u\\| t≥5 s [V] | outcome |",
                   "|---|---|---|---|---|---|"]
    for r in sweep:
        if r["ok"]:
            sweep_lines.append(f"| {r['variant']} | {r['period_ms']:g} | {r['max_x_px']:.2f} | "
                               f"{r['max_y_px']:.3f} | {r['max_u_ss_V']:.1f} | ok |")
        else:
            sweep_lines.append(f"| {r['variant']} | {r['period_ms']:g} | | | | "
                               f"**{r['error_type']}** at t = {_fmt(r['error_time_s'], 2)} s |")
    reading_lines = ["| controller | d̄ read as | max \\|e_x\\| [px] | max \\|e_y\\| [px] |", "|---|---|---|---|"]
    for r in reading:
        reading_lines.append(f"| {r['controller']} | {r['d_reading']} | "
                             + (f"{r['max_x_px']:.2f} | {r['max_y_px']:.3f} |" if r["ok"]
                                else f"**{r['error_type']}** | |"))
    fov_lines = [f"- {r['label']}: " + ("stays in the image." if r["ok"] else
                 f"**{r['error_type']}** — {r['error']}") for r in fov]
    agree_lines = [f"- {a['controller']}: python-control vs sampled 10 ms differ by at most "
                   f"{a['max_diff_px_all'][0]:.2f} / {a['max_diff_px_all'][1]:.2f} px (x / y) over "
                   f"the run, {a['max_diff_px_ss'][0]:.2f} / {a['max_diff_px_ss'][1]:.2f} px for "
                   f"t ≥ {base.steady_state_start:g} s." for a in agree]
    wall = {r["label"]: r["wall_time_s"] for r in rows}

    md = f"""
Scenario: the paper's §IV ({base.t_final:g} s{' — quick mode, shortened' if quick else ''};
steady state t ≥ {base.steady_state_start:g} s), parameters of docs/design.md §3–4, d̄ read as a
torque-rate disturbance (d = d̄, see below), adaptation gain W = 3e-5·I, command-filter time
constant 10 ms (continuous engine), backward differences (sampled engine), current-form ESOs.
Numbers produced by `ibvt-ctrl report paper{' --quick' if quick else ''}` on this run.

Paper (§IV): standard backstepping **{paper_baseline_x} px** (x), **{paper_baseline_y} px** (y); proposed **{paper_proposed_x} px** (x),
**{paper_proposed_y} px** (y). Target here: proposed ≤ {TARGET_MAX_ERROR_PX['adaptive-eso'][0]} px x and
≤ {TARGET_MAX_ERROR_PX['adaptive-eso'][1]} px y, baseline at least 10 times worse in x.

## Maximum steady-state errors

{_table(rows, skipped)}

{chr(10).join(_verdicts(rows))}

![Fig. 3](fig3_image_plane_proposed.png)
![Fig. 4](fig4_image_plane_backstepping.png)
![Fig. 5](fig5_tracking_errors.png)
![animation: image plane, baseline and proposed at 10 ms](image_plane.gif)
![voltages](voltages.png)

## Engines

{chr(10).join(agree_lines) if agree_lines else '- (not compared in quick mode)'}

Wall time of each run is in the table (python-control: `ct.input_output_response` on the
interconnected continuous loop, LSODA for the baseline and RK45 for the proposed controller,
relative tolerance 1e-6 for the baseline and 1e-5 for the proposed controller, whose run is
the report's longest: 9e-5 px from a 1e-6 run over 5 s, a third fewer right-hand sides;
sampled: the controller at the camera period with a ZOH and RK4 plant steps of at most 1 ms).

## How d̄ enters eq. 14

{chr(10).join(reading_lines)}
{"(Quick mode: only the voltage reading here; the torque-rate reading is the table above.)" if quick else ""}

Read as the torque-rate disturbance d itself, the standard backstepping error matches the
paper's 49 px; read as a voltage disturbance (d = −K2·d̄, 86 times larger) it does not. Neither
reading gives the paper's 2.32 px in y for the baseline: with this model the y error caused by
θ is about 1/200 of the x error whatever h is (both scale with 1/Z), while the paper's ratio
is 1/21.

## Field of view

The paper's simulation has no image boundary. With the 512 × 512 image enforced:

{chr(10).join(fov_lines)}

The reproduction runs above therefore use an unbounded image plane, as the paper does.

## Camera period

{chr(10).join(sweep_lines)}

![period sweep](period_sweep.png)

With the paper's design as printed (voltage law 41 with the motor's R τ cancellation computed
for continuous time) the sampled loop fails at the coarser periods: the motor's electrical
pole (R = 135 /s) is faster than a 100 Hz camera, so a held voltage produces only
(1 − e^(−RTs))/(RTs) of the commanded torque change and the torque ESO turns the shortfall
into a growing disturbance estimate. Scaling the torque-rate command by
κ = RTs/(1 − e^(−RTs)) (1.82 at 10 ms; `ControllerOptions(motor_zoh_compensation=True)`, the
default, κ → 1 as Ts → 0) removes that. What remains is the boundary layer: near s_d it acts as a
gain of about (λ/Z)²δ̂/ϵ on e_x, which a sampled loop must keep below roughly 1/Ts, so the
smallest chatter-free layer, and with it the steady-state error, grows in proportion to the
period.
"""
    metrics = {
        "scenario": {"t_final_s": base.t_final, "steady_state_from_s": base.steady_state_start,
                     "d_reading": base.d_reading, "quick": quick},
        "paper_max_error_px": {k: {"x": v[0], "y": v[1]} for k, v in PAPER_MAX_ERROR_PX.items()},
        "target_max_error_px": {"adaptive-eso": {"x": TARGET_MAX_ERROR_PX["adaptive-eso"][0],
                                                 "y": TARGET_MAX_ERROR_PX["adaptive-eso"][1]}},
        "runs": rows, "d_reading": reading, "field_of_view": fov, "period_sweep": sweep,
        "engine_agreement": agree, "slow_demos_not_run": skipped,
    }
    headline = (f"baseline {_fmt(baseline_sampled.row().get('max_x_px'))} px x (paper 49.01); "
                f"proposed at 10 ms {_fmt(proposed_sampled.row().get('max_x_px'))} px x "
                f"(paper 2.08)")
    return StudyOutput(title="§IV reproduction: proposed adaptive-ESO controller vs standard "
                             "backstepping", markdown=md, metrics=metrics, figures=figures,
                       timing={"run_wall_time_s": wall}, headline=headline,
                       animations=animations)

