"""Study ``mujoco``: the controllers closed on MuJoCo's physics against the project's plant
(``docs/mujoco.md``; the full grid: ``benchmarks/bench_mujoco.py``)."""
from __future__ import annotations

import math

from ..analysis import physics as ph
from ..plotting.mujoco import physics_comparison_figure
from ..sim.mujoco_engine import scene_frames
from .framework import StudyOutput, register_study

__all__ = ["run_mujoco_study", "STARTS", "T_FINAL"]

#: The study's starts (distance [m], x0 [px]) and horizon [s] (the error window from 20 s).
STARTS = ((1.0, 150.0), (3.0, -150.0))
T_FINAL = 30.0


def _f(v, nd=3):
    return "—" if v is None or not math.isfinite(v) else f"{v:.{nd}f}"


def _cell(r):
    if not r["ok"]:
        return "**lost**: " + r["error"].split(":")[0]
    sat = " (saturated: round-off chaotic)" if r["saturated"] else ""
    return f"{_f(r['max_abs_e_x_px'])} / {_f(r['max_abs_e_y_px'])}{sat}"


def _findings(runs: dict) -> list:
    """What the table says, from its numbers."""
    grip, kept, lost = [], {}, {}
    for v in runs.values():
        ref, mj = v["sampled"], v.get(ph.FLOORS[0][0])
        if ref["ok"] and mj and mj["ok"]:
            grip.append(max(abs(ref["max_abs_e_x_px"] - mj["max_abs_e_x_px"]),
                            abs(ref["max_abs_e_y_px"] - mj["max_abs_e_y_px"])))
        for label, _ in ph.FLOORS[1:]:
            if label in v:
                (kept if v[label]["ok"] else lost).setdefault(label, []).append(1)
    out = []
    if grip:
        out.append(f"- **With grip (μ = 2)** MuJoCo and the project's plant give the same "
                   f"steady tracking, within {max(grip):.2g} px: rolling without slip holds up "
                   f"to the contact's compliance.")
    for label, _ in ph.FLOORS[1:]:
        k, n = len(kept.get(label, [])), len(kept.get(label, [])) + len(lost.get(label, []))
        if n:
            out.append(f"- **{label}**: the target kept in {k} of {n} runs.")
    out.append("- The saturated start asks each wheel for about K2·12 V/R / r ≈ 150 N, more "
               "than μ times the ≈ 94 N it carries below μ ≈ 1.6: the wheels spin while the "
               "voltage is at the limit. No controller here models slip; on a slippery floor "
               "at ±12 V they need a traction limit on the commanded torque.")
    return out


@register_study("mujoco", "A second physics: the controllers closed on MuJoCo")
def run_mujoco_study(quick: bool = False) -> StudyOutput:
    ol = ph.open_loop_agreement()
    controllers = ("robust-eso",) if quick else ("robust-eso", "kalman-vse")
    rows, metrics, traces = [], {"open_loop": ol, "runs": {}}, {}
    for controller in controllers:
        for start in STARTS:
            ref = ph.physics_run(controller, start, T_FINAL)
            cells = [_cell(ref)]
            key = f"{controller} {start[0]:g} m {start[1]:+g} px"
            metrics["runs"][key] = {"sampled": {k: v for k, v in ref.items() if k != "result"}}
            floors = ph.FLOORS if controller == "robust-eso" else ph.FLOORS[:1]
            for label, floor in floors:
                r = ph.physics_run(controller, start, T_FINAL, floor)
                slip = (f"; slip p99 {_f(r['slip_p99_m_s'], 3)}, max {_f(r['slip_max_m_s'], 2)} "
                        f"m/s" if r["ok"] else "")
                cells.append(_cell(r) + slip)
                metrics["runs"][key][label] = {k: v for k, v in r.items() if k != "result"}
                if controller == "robust-eso" and start == STARTS[0] and r["ok"]:
                    traces[f"MuJoCo, {label}"] = r["result"]
            if controller == "robust-eso" and start == STARTS[0] and ref["ok"]:
                traces = {"project's plant (sampled engine)": ref["result"], **traces}
            cells += [""] * (len(ph.FLOORS) - len(floors))
            rows.append(f"| {controller} | {start[0]:g} m, {start[1]:+g} px | " + " | ".join(cells)
                        + " |")
    head = ("| controller | start | project's plant | " + " | ".join(f"MuJoCo {lab}"
                                                           for lab, _ in ph.FLOORS) + " |")
    table = [head, "|---|---|" + "---|" * (1 + len(ph.FLOORS))] + rows
    figures = {"physics": physics_comparison_figure(
        traces, f"robust-eso from {STARTS[0][0]:g} m, {STARTS[0][1]:+g} px at ±12 V: the "
                "project's plant and MuJoCo (the runs that kept the target)")}
    gif = None
    mj_run = traces.get(f"MuJoCo, {ph.FLOORS[0][0]}")
    if mj_run is not None:
        gif = scene_frames(mj_run, n_frames=12 if quick else 40)
    md = f"""
The robot generated as a MuJoCo model from the paper's parameters (`docs/mujoco.md`: a free
chassis whose mass, yaw inertia and centre-of-mass offset give the printed M̄ and c with r and
b, two wheels on hinge joints driven only by torques through contact friction, a frictionless
caster, the camera at height h over the target looking along the heading; the motors' eq. 14
integrated beside MuJoCo). The controller is `ib.RuntimeController`, the sampled engine's step.
Numbers from `ibvt-ctrl report mujoco{' --quick' if quick else ''}`.

## Open loop, no slip

u = {ol['u_V']} V for {ol['t_final_s']:g} s on MuJoCo (μ = 2) and on the project's plant
(eqs. 12–14, solve_ivp at 1e-10): wheel speeds within **{100 * ol['wheel_speed_rel_diff']:.2f} %**
after 0.5 s ({ol['wheel_speed_abs_diff_rad_s']:.3f} rad/s at most over the run), position within
**{1e3 * ol['position_diff_m']:.2f} mm**, heading within {1e3 * ol['heading_diff_rad']:.2f} mrad; the
largest slip {1e3 * ol['slip_max_m_s']:.2f} mm/s (the contact's compliance). The acceptance is 2 % and
1 cm.

## Closed loop: the robot scenario at ±12 V

{T_FINAL:g} s runs, an ideal camera (the controllers told so), max |e_x| / |e_y| [px] after 20 s;
"slip" is |rϖ − v| of a wheel over the run, its 99th percentile over the frames and its
largest (a single frame where the ±12 V start's jolt or the bump unloads a wheel).

{chr(10).join(table)}

{chr(10).join(_findings(metrics["runs"]))}

![physics](physics.png)
"""
    if gif is not None:
        md += "\n![the MuJoCo scene](scene.gif)\n"
    lost = [k for k, v in metrics["runs"].items() for lab, r in v.items() if not r.get("ok")]
    out = StudyOutput(title="A second physics: the controllers closed on MuJoCo", markdown=md,
                      metrics=metrics, figures=figures,
                      animations={"scene": gif} if gif is not None else {},
                      headline=(f"no-slip open loop within {100 * ol['wheel_speed_rel_diff']:.2f} % "
                                f"and {1e3 * ol['position_diff_m']:.1f} mm; {len(lost)} closed-loop "
                                f"runs lost (slippery floor)"))
    return out
