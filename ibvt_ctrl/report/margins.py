"""Study ``margins``: the closed loop linearized at the tracking equilibrium — eigenvalues
against ρ, Γ and σ next to the Lyapunov rate of eq. 46 — and its robustness margins at the
motor voltages and the wheel torques, against ρ and against camera latency; then the
sampled controllers' pixel-noise path, linearized in discrete time
(:mod:`~ibvt_ctrl.report.noise_path`)."""
from __future__ import annotations

import dataclasses
import math

import control as ct
import numpy as np

from ..analysis import linear as lin
from ..analysis import margins as mg
from ..plotting.linear import closed_loop_poles_figure, loop_bode_figure, margins_vs_figure
from ..scenario import still_scenario
from .framework import StudyOutput, register_study
from .noise_path import noise_path_section

__all__ = ["run_margins_study"]

RHOS = (10.0, 22.5, 45.0, 90.0, 180.0)
GAMMAS = (2.0, 4.0, 8.0)
SIGMAS = (0.1, 0.3, 1.0)
LATENCIES_MS = (0.0, 1.0, 2.0, 3.0, 5.0, 10.0)
VOLTAGES = ("u1", "u2")
TORQUES = ("tau1", "tau2")


def _with_gains(sc, **g):
    p = sc.params
    return sc.replace(params=p.replace(gains=dataclasses.replace(p.gains, **g)))


def _f(v, nd=2):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "∞" if v is not None and v > 0 else "—"
    return f"{v:.{nd}f}"


def _lat(v):
    return "> 100 ms (the search limit)" if v == math.inf else f"{v:.2f} ms"


def _damping(p):
    return -p.real / abs(p) if abs(p) > 0 else 1.0


def _pole_summary(poles, gains):
    slow = lin.slowest_pole(poles)
    light = min(poles, key=_damping)
    return {"slowest": [slow.real, slow.imag], "slowest_rate": -slow.real,
            "lambda_min": lin.lyapunov_rate(gains) / 2.0, "zeta": lin.lyapunov_rate(gains),
            "least_damped": [light.real, light.imag], "least_damping": _damping(light),
            "stable": bool(np.all(poles.real < 0))}


#: The keys of a :func:`_margin_set` result that ``mimo_delay`` adds.
_MIMO_KEYS = ("mimo_delay_ms_voltages", "mimo_delay_ms_torques")


def _as_if(m, mimo_delay):
    """A :func:`_margin_set` result ``m`` (with its MIMO delays) as the same call with
    ``mimo_delay`` gives it: the sweeps' rows at the nominal point (ρ = 45 /s, no
    latency) are the nominal loop's, which is not computed again."""
    return dict(m) if mimo_delay else {k: v for k, v in m.items() if k not in _MIMO_KEYS}


def _margin_set(sc, controller, omega, latency=0.0, mimo_delay=True):
    blocks = lin.linear_blocks(sc, controller)
    Lu_ss = mg.loop_transfer(blocks, VOLTAGES, latency=latency)
    stable = mg.closed_loop_is_stable(Lu_ss)
    out = {"stable": stable}
    if not stable:
        return out, blocks
    lat_u = mg.loop_at_a_time(blocks, VOLTAGES, omega=omega, latency=latency)
    lat_t = mg.loop_at_a_time(blocks, TORQUES, ["robot"], omega=omega, latency=latency)
    Lu = mg.balanced_loop_response(blocks, VOLTAGES, omega=omega, latency=latency)
    Lt = mg.balanced_loop_response(blocks, TORQUES, ["robot"], omega=omega, latency=latency)
    out.update({
        "loop_at_a_time": {k: v.as_dict() for k, v in (lat_u | lat_t).items()},
        "disk_voltages": mg.disk_margin(Lu, omega), "disk_torques": mg.disk_margin(Lt, omega),
    })
    if mimo_delay:
        out["mimo_delay_ms_voltages"] = mg.mimo_delay_margin(blocks, VOLTAGES)
        out["mimo_delay_ms_torques"] = mg.mimo_delay_margin(blocks, TORQUES, ["robot"])
    return out, blocks


@register_study("margins", "Linearized closed loop: poles, loop margins, disk margins, delay",
                compiled_start=False)   # linear analysis only
def run_margins_study(quick: bool = False) -> StudyOutput:
    sc = still_scenario()
    omega = np.logspace(-2, 4, 500 if quick else 3000)
    gains = sc.params.gains

    # ---- item 2: operating point, linearization, eigenvalues
    op = lin.operating_point(sc)
    acc = lin.linearization_accuracy(op)
    found = lin.solve_operating_point(op)
    poles = lin.closed_loop_poles(op)
    op_bs = lin.operating_point(sc, "backstepping")
    poles_bs = lin.closed_loop_poles(op_bs)
    op0 = lin.operating_point(sc, delta_hat=(0.0, 0.0))
    poles_d0 = lin.closed_loop_poles(op0)
    sweeps = {"ρ1 = ρ2": [], "Γ1 = Γ2 = Γ3 = γI": [], "σ": []}
    sweep_rows = []
    for label, key, values in (("ρ1 = ρ2", "rho", RHOS), ("Γ1 = Γ2 = Γ3 = γI", "gamma", GAMMAS),
                               ("σ", "sigma", SIGMAS)):
        for v in values:
            if key == "rho":
                s2 = _with_gains(sc, rho1=v, rho2=v)
            elif key == "gamma":
                s2 = _with_gains(sc, Gamma1=v, Gamma2=v, Gamma3=v)
            else:
                s2 = _with_gains(sc, sigma=v)
            pl = lin.closed_loop_poles(lin.operating_point(s2))
            sweeps[label].append((f"{key} = {v:g}", pl))
            sweep_rows.append({"parameter": key, "value": v} | _pole_summary(pl, s2.params.gains))

    # ---- item 3: margins
    nominal, blocks = _margin_set(sc, "adaptive-eso", omega)
    nominal_bs, blocks_bs = _margin_set(sc, "backstepping", omega)
    ct_disk = ct.disk_margins(mg.balanced_realization(mg.loop_transfer(blocks, VOLTAGES)), omega)
    # The image channel: cut x (and y) where the controller reads them.
    image = mg.loop_at_a_time(blocks, ("x", "y"), ["controller"], omega=omega)
    cam_margin = mg.camera_latency_margin(blocks)
    cam_margin_bs = mg.camera_latency_margin(blocks_bs)
    rho_rows = []
    for rho in (RHOS if not quick else (10.0, 180.0)):
        if rho == gains.rho1 == gains.rho2:
            m = _as_if(nominal, not quick)
        else:
            m, _ = _margin_set(_with_gains(sc, rho1=rho, rho2=rho), "adaptive-eso", omega,
                               mimo_delay=not quick)
        rho_rows.append({"rho": rho} | m)
    lat_rows = []
    for lat in (LATENCIES_MS if not quick else (0.0, 5.0)):
        if lat == 0.0:
            m = _as_if(nominal, False)
        else:
            m, _ = _margin_set(sc, "adaptive-eso", omega, latency=lat * 1e-3, mimo_delay=False)
        lat_rows.append({"latency_ms": lat} | m)

    # ---- figures
    lam = lin.lyapunov_rate(gains) / 2.0
    figures = {
        "closed_loop_poles": closed_loop_poles_figure(
            sweeps, lam, "Closed-loop eigenvalues at s = s_d (boundary layer 3e-6 m, δ̂ frozen at [0.5, 3.6] m/s)"),
    }
    Lu1 = mg.balanced_loop_response(blocks, ["u1"], omega=omega)[:, 0, 0]
    Lt1 = mg.balanced_loop_response(blocks, ["tau1"], ["robot"], omega=omega)[:, 0, 0]
    Lu1_bs = mg.balanced_loop_response(blocks_bs, ["u1"], omega=omega)[:, 0, 0]
    figures["loop_bode"] = loop_bode_figure(
        omega, {"adaptive-eso, cut at u1 (u2 closed)": Lu1,
                "adaptive-eso, cut at τ1 into the robot (τ2 closed)": Lt1,
                "backstepping, cut at u1": Lu1_bs},
        "Loop transfers L = -G (negative-feedback convention)")

    def series(rows, fn):
        return [fn(r) if r.get("stable") else None for r in rows]

    def curves(rows, with_mimo):
        c = {"gain": {"u1 loop-at-a-time": series(rows, lambda r: r["loop_at_a_time"]["u1"]["gain_margin_db"]),
                      "τ1 loop-at-a-time": series(rows, lambda r: r["loop_at_a_time"]["tau1"]["gain_margin_db"]),
                      "disk, voltages (MIMO)": series(rows, lambda r: r["disk_voltages"]["gain_margin_db"]),
                      "disk, torques (MIMO)": series(rows, lambda r: r["disk_torques"]["gain_margin_db"])},
             "phase": {"u1 loop-at-a-time": series(rows, lambda r: r["loop_at_a_time"]["u1"]["phase_margin_deg"]),
                       "τ1 loop-at-a-time": series(rows, lambda r: r["loop_at_a_time"]["tau1"]["phase_margin_deg"]),
                       "disk, voltages (MIMO)": series(rows, lambda r: r["disk_voltages"]["phase_margin_deg"]),
                       "disk, torques (MIMO)": series(rows, lambda r: r["disk_torques"]["phase_margin_deg"])},
             "delay": {"u1 loop-at-a-time": series(rows, lambda r: r["loop_at_a_time"]["u1"]["delay_margin_ms"]),
                       "τ1 loop-at-a-time": series(rows, lambda r: r["loop_at_a_time"]["tau1"]["delay_margin_ms"])}}
        if with_mimo:
            c["delay"]["equal delay in u1, u2 (MIMO)"] = series(rows, lambda r: r["mimo_delay_ms_voltages"])
            c["delay"]["equal delay in τ1, τ2 (MIMO)"] = series(rows, lambda r: r["mimo_delay_ms_torques"])
        return c

    figures["margins_vs_rho"] = margins_vs_figure(
        [r["rho"] for r in rho_rows], curves(rho_rows, not quick), "ESO bandwidth ρ1 = ρ2 [rad/s]",
        "ESO bandwidth against margin (continuous controller, T_f = 10 ms)", logx=True)
    figures["margins_vs_latency"] = margins_vs_figure(
        [r["latency_ms"] for r in lat_rows], curves(lat_rows, False), "camera latency on x, y, Z [ms] (Padé 3)",
        "Margins against camera latency (ρ = 45 /s)")

    # ---- markdown
    def pole_list(ps, n=8):
        return ", ".join(f"{p.real:.2f}{p.imag:+.2f}j" if abs(p.imag) > 1e-9 else f"{p.real:.2f}"
                         for p in ps[:n])
    sw_lines = ["| swept | value | slowest pole [1/s] | its decay rate | λmin(Γ) = ζ/2 | ζ = 2λmin(Γ) | least-damped pole | its damping |",
                "|---|---|---|---|---|---|---|---|"]
    for r in sweep_rows:
        sw_lines.append(f"| {r['parameter']} | {r['value']:g} | {r['slowest'][0]:.3f}{r['slowest'][1]:+.2f}j | "
                        f"{r['slowest_rate']:.3f} | {r['lambda_min']:g} | {r['zeta']:g} | "
                        f"{r['least_damped'][0]:.2f}{r['least_damped'][1]:+.2f}j | {r['least_damping']:.3f} |")

    def lat_table(m, label):
        rows = []
        for sig in VOLTAGES + TORQUES:
            x = m["loop_at_a_time"][sig]
            rows.append(f"| {label} | {sig} | {_f(x['gain_margin_db'])} | {_f(x['phase_crossover'], 1)} | "
                        f"{_f(x['phase_margin_deg'], 1)} | {_f(x['gain_crossover'], 1)} | {_f(x['delay_margin_ms'])} | "
                        f"{_f(x['stability_margin'], 3)} |")
        return rows
    m_lines = ["| controller | cut | gain margin [dB] | at ω [rad/s] | phase margin [deg] | at ω [rad/s] | delay margin [ms] | min \\|1+L\\| |",
               "|---|---|---|---|---|---|---|---|"]
    m_lines += lat_table(nominal, "adaptive-eso") + lat_table(nominal_bs, "backstepping")
    d_lines = ["| controller | cut | disk size α | disk gain margin [dB] | disk phase margin [deg] | worst ω [rad/s] | equal-delay margin [ms] |",
               "|---|---|---|---|---|---|---|"]
    for lab, m in (("adaptive-eso", nominal), ("backstepping", nominal_bs)):
        for cut, key, dk in (("u1, u2", "disk_voltages", "mimo_delay_ms_voltages"),
                             ("τ1, τ2 (robot input)", "disk_torques", "mimo_delay_ms_torques")):
            d = m[key]
            d_lines.append(f"| {lab} | {cut} | {d['alpha']:.4f} | ±{_f(d['gain_margin_db'])} | "
                           f"±{_f(d['phase_margin_deg'], 1)} | {d['omega']:.1f} | {_f(m[dk])} |")
    r_lines = ["| ρ [rad/s] | u1: GM [dB] / PM [deg] / DM [ms] | τ1: GM / PM / DM | disk (u) ±dB / ±deg | disk (τ) ±dB / ±deg | equal delay u [ms] |",
               "|---|---|---|---|---|---|"]
    for r in rho_rows:
        if not r["stable"]:
            r_lines.append(f"| {r['rho']:g} | **unstable** | | | | |")
            continue
        a, t = r["loop_at_a_time"]["u1"], r["loop_at_a_time"]["tau1"]
        r_lines.append(f"| {r['rho']:g} | {_f(a['gain_margin_db'])} / {_f(a['phase_margin_deg'], 1)} / {_f(a['delay_margin_ms'])} | "
                       f"{_f(t['gain_margin_db'])} / {_f(t['phase_margin_deg'], 1)} / {_f(t['delay_margin_ms'])} | "
                       f"{_f(r['disk_voltages']['gain_margin_db'])} / {_f(r['disk_voltages']['phase_margin_deg'], 1)} | "
                       f"{_f(r['disk_torques']['gain_margin_db'])} / {_f(r['disk_torques']['phase_margin_deg'], 1)} | "
                       f"{_f(r.get('mimo_delay_ms_voltages'))} |")
    l_lines = ["| camera latency [ms] | closed loop | u1: GM [dB] / PM [deg] | disk (u) ±dB / ±deg |", "|---|---|---|---|"]
    first_unstable = None
    for r in lat_rows:
        if not r["stable"]:
            first_unstable = first_unstable if first_unstable is not None else r["latency_ms"]
            l_lines.append(f"| {r['latency_ms']:g} | **unstable** | | |")
            continue
        a = r["loop_at_a_time"]["u1"]
        l_lines.append(f"| {r['latency_ms']:g} | stable | {_f(a['gain_margin_db'])} / {_f(a['phase_margin_deg'], 1)} | "
                       f"{_f(r['disk_voltages']['gain_margin_db'])} / {_f(r['disk_voltages']['phase_margin_deg'], 1)} |")
    stab = [r for r in rho_rows if r["stable"]]
    rho_note = ""
    if stab:
        dv_r = [(r["rho"], r["disk_voltages"]["gain_margin_db"], r["disk_voltages"]["phase_margin_deg"]) for r in stab]
        best = max(dv_r, key=lambda x: x[1])
        worst = min(dv_r, key=lambda x: x[1])
        rho_note = (f"ESO bandwidth against margin: the MIMO disk margin at the voltages ranges from "
                    f"±{worst[1]:.2f} dB / ±{worst[2]:.1f}° (ρ = {worst[0]:g} /s) to ±{best[1]:.2f} dB / "
                    f"±{best[2]:.1f}° (ρ = {best[0]:g} /s); no ρ in the sweep makes it comfortable "
                    f"(a common target is ±6 dB / ±35°)")
        if not quick:
            dl = [(r["rho"], r["mimo_delay_ms_voltages"]) for r in stab]
            rho_note += ("; the equal-delay margin at the voltages is "
                         + ", ".join(f"{d:.1f} ms at ρ = {rr:g}" for rr, d in dl))
        rho_note += "."
    s0 = _pole_summary(poles, gains)
    slower = [r for r in sweep_rows if r["slowest_rate"] < 0.97 * r["lambda_min"]]
    slow_note = ("But it is not guaranteed: " + "; ".join(
        f"with {r['parameter']} = {r['value']:g} the slowest pole decays at {r['slowest_rate']:.2f} /s, "
        f"below λmin(Γ) = {r['lambda_min']:g} /s" for r in slower)
        + ". Eq. 46 assumes exact ϖ̇_d and τ̇_d; the linearization also contains the 10 ms command "
          "filters and the ESO dynamics the proof leaves out, and there a lightly damped pair becomes "
          "the slowest mode.") if slower else "No swept value gives a pole slower than λmin(Γ)."
    u1 = nominal["loop_at_a_time"]["u1"]
    t1 = nominal["loop_at_a_time"]["tau1"]
    ubs = nominal_bs["loop_at_a_time"]["u1"]
    dv = nominal["disk_voltages"]
    md = f"""
The continuous controller block (`make_controller(name, p)`, no period: first-order command
filters with T_f = {gains.derivative_filter_tc * 1e3:g} ms for ϖ̇_d and τ̇_d) with the boundary layer
tanh(·/ϵ), ϵ = {gains.sgn_boundary_layer:g} m, in place of sgn (eq. 18), on the paper's plant.
**δ̂ is frozen** at [0.5, 3.6] m/s, the bound of the paper's θ (eq. 19 integrates |Φᵀe1|, which
has a kink at e1 = 0 and never decreases, so it is a parameter of the linear model, not a
state). Numbers produced by `ibvt-ctrl report margins{' --quick' if quick else ''}`.

## Operating point and linearization

Operating point: s = s_d = [0, 10] px, ϖ = τ = 0, θ = ε = d = 0, all ESO states and derivative
memories 0, u = 0 — constructed, then verified: **max |ẋ| = {op.residual:.3g}** at that point (an
exact equilibrium). `ct.find_operating_point` started from a guess 5 % off (seeded) converges
{'to it' if found['success'] else 'with failure flag'} (distance {found['distance']:.1e}, residual {found['residual']:.1e}).
Linearized with `ct.linearize` (forward differences, step {lin.LINEARIZATION_EPS:g}:
the SI states are small; eigenvalues change by {acc:.1e} relative between steps 1e-8 and 1e-9).
The same loop assembled from the separately linearized camera, robot, motor and controller
blocks has the same eigenvalues.

Closed-loop eigenvalues, adaptive-eso (18 states), slowest first:
{pole_list(poles, 18)}.

Standard backstepping (plant + 4 filter states): {pole_list(poles_bs, 10)}.
Adaptive-eso with δ̂ frozen at 0 instead: slowest {pole_list(poles_d0, 4)}.

The slowest closed-loop pole, {s0['slowest'][0]:.3f} /s, sits at **λmin(Γ) = {s0['lambda_min']:g} /s**:
the errors decay at λmin(Γ), so V = ½‖e‖² (eq. 42) decays at **ζ = 2λmin(Γ) = {s0['zeta']:g} /s**,
the rate of eq. 46. With the paper's gains the Lyapunov rate is tight at the equilibrium and
ρ barely moves it. {slow_note} The least-damped pair,
{s0['least_damped'][0]:.2f} ± {abs(s0['least_damped'][1]):.2f}j (damping {s0['least_damping']:.3f}), is at the
frequency where the disk margins below are worst.

{chr(10).join(sw_lines)}

![closed-loop poles](closed_loop_poles.png)

## Margins at the motor voltages and at the wheel torques

The loop is cut where u enters the motors (u1, u2) and where τ enters the robot dynamics
(τ1, τ2; the controller keeps its torque measurement). L = −G, G the transfer from the injected
signal to the cut signal with everything else closed: the physical connection u_in = u is then
negative feedback around L, the convention of `ct.stability_margins`; stability of every closed loop is checked from its
eigenvalues. Loop-at-a-time = one channel cut, the other closed. Frequency responses are
`ct.frequency_response` of the state-space L after balancing its realization (an exact
power-of-two diagonal similarity, `analysis.margins.balanced_realization`): on the unbalanced
realization, whose entries span 24 decades, `ct.frequency_response` (slycot TB05AD, no balancing)
returns round-off at low frequency. The tests cross-check the balanced response against one
composed from the blocks' own responses (`docs/analysis.md`, "Numerics of the margins").
Delay margin = PM/ω_gc, smallest over all gain crossovers.

{chr(10).join(m_lines)}

MIMO disk margins (`ct.disk_margins` method, balanced skew 0, μ upper bound from slycot ab13md;
cross-check with `ct.disk_margins` on the balanced state-space loop at the voltages: α = {float(ct_disk[0]):.4f},
±{float(ct_disk[1]):.2f} dB, ±{float(ct_disk[2]):.1f}°) and the largest equal delay in both channels
(Padé order 5, bisection on closed-loop eigenvalues):

{chr(10).join(d_lines)}

**What this shows.** The proposed design has thin margins at the voltages: a gain margin of
{_f(u1['gain_margin_db'])} dB and a phase margin of {_f(u1['phase_margin_deg'], 1)}° per channel, a MIMO disk margin of
±{_f(dv['gain_margin_db'])} dB / ±{_f(dv['phase_margin_deg'], 1)}° near {dv['omega']:.0f} rad/s, and
{_f(nominal['mimo_delay_ms_voltages'])} ms of equal delay in both voltage channels. The voltage
law (41) cancels Rτ and K1ϖ exactly, and |L| at u1 stays within a few dB of 1 from
~{u1['gain_crossover']:.0f} rad/s up to the lightly damped mode at {dv['omega']:.0f} rad/s with its phase near −180°
(Bode plot), so small gain or phase errors in that band move the Nyquist curve across −1.
Standard backstepping shares the cancellation and has a gain margin of {_f(ubs['gain_margin_db'])} dB at u1,
but a delay margin of {_f(ubs['delay_margin_ms'])} ms, because its loop crosses over at
{ubs['gain_crossover']:.1f} rad/s instead of {u1['gain_crossover']:.1f}. At the torques the proposed design has
{_f(t1['gain_margin_db'])} dB / {_f(t1['phase_margin_deg'], 1)}° (voltages: {_f(u1['gain_margin_db'])} dB /
{_f(u1['phase_margin_deg'], 1)}°) but a delay margin of only {_f(t1['delay_margin_ms'])} ms: that loop crosses over
at {t1['gain_crossover']:.0f} rad/s.

## Against the ESO bandwidth

{chr(10).join(r_lines)}

{rho_note}
A negative gain margin (dB) means the loop goes unstable if that channel's gain is *reduced* by that
much (a conditionally stable loop: the phase of L lies near −180° over a wide band below crossover,
see the Bode plot); `ct.stability_margins` reports the margin closest to 0 dB.

![ESO bandwidth against margin](margins_vs_rho.png)

## Against camera latency

A pure delay on x, y, Z as the controller reads them (Padé order 3), ρ = 45 /s:

{chr(10).join(l_lines)}

{'The continuous loop is **unstable from ' + f'{first_unstable:g}' + ' ms** of camera latency on this grid; ' if first_unstable is not None else 'The loop stays stable over the latencies tried; '}
by bisection on the closed-loop eigenvalues it tolerates **{_lat(cam_margin)}** (standard backstepping:
{_lat(cam_margin_bs)}).
The image channel is the sensitive one: cut at x where the controller reads it (y and the
other signals closed), the loop crosses over at {image['x'].gain_crossover:.0f} rad/s with
{image['x'].phase_margin_deg:.1f}° of phase margin, i.e. **{image['x'].delay_margin_ms:.2f} ms** of delay margin
(the y channel: {image['y'].delay_margin_ms:.0f} ms). A sampled controller holding u for Ts adds about Ts/2 of delay
(5 ms at 10 ms), which this continuous design would not tolerate. The 10 ms sampled controller
is a different, discretized law (motor-ZOH compensation κ, backward differences) and does run
stably in simulation, while the paper study shows it diverges at 10 ms without κ. These margins
describe the continuous-time design of §III, not the 10 ms implementation.

![Bode](loop_bode.png)
![margins against latency](margins_vs_latency.png)
"""
    noise_md, noise_metrics, noise_figures = noise_path_section(quick)
    md += noise_md
    figures.update(noise_figures)

    def clean(m):
        return {k: v for k, v in m.items()}
    metrics = {
        "operating_point_residual": op.residual, "find_operating_point_check": found, "linearization_rel_accuracy": acc,
        "delta_hat_frozen": op.delta_hat.tolist(),
        "poles_adaptive": [[p.real, p.imag] for p in poles],
        "poles_backstepping": [[p.real, p.imag] for p in poles_bs],
        "poles_delta0": [[p.real, p.imag] for p in poles_d0],
        "pole_summary": s0, "sweeps": sweep_rows,
        "nominal_adaptive": clean(nominal), "nominal_backstepping": clean(nominal_bs),
        "ct_disk_margins_voltages": [float(x) for x in ct_disk],
        "image_channel_loop_at_a_time": {k: v.as_dict() for k, v in image.items()},
        "camera_latency_margin_ms": {"adaptive-eso": cam_margin, "backstepping": cam_margin_bs},
        "vs_rho": rho_rows, "vs_latency": lat_rows, "quick": quick,
        "noise_path": noise_metrics,
    }
    headline = (f"adaptive-eso at the voltages: GM {u1['gain_margin_db']:.2f} dB, PM "
                f"{u1['phase_margin_deg']:.1f}°; camera latency margin {_f(cam_margin)} ms; "
                f"sampled noise path: robust-eso "
                f"{noise_metrics['rows']['robust-eso']['gains']['rms_gain_u_V'][0]:.1f} V/px, "
                f"linear within {100 * noise_metrics['worst_unsaturated_disagreement']:.0f} % "
                f"of the sampled loop")
    return StudyOutput(title="Linearized closed loop: poles, loop margins, disk margins, delay",
                       markdown=md, metrics=metrics, figures=figures, headline=headline)
