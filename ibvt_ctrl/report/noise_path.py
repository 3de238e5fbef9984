"""The ``margins`` study's section on the pixel-noise path of the sampled controllers
(:mod:`ibvt_ctrl.analysis.noise_gain`): RMS noise gains, their split by path, the latency
margin, the sampled loop's RMS beside them, and the gains against the observer bandwidths."""
from __future__ import annotations

import math

from ..analysis import noise_gain as ng
from ..plotting.linear import noise_gain_figure
from .framework import wait_for_compiled_loops

__all__ = ["AGREEMENT", "noise_path_section"]

#: The agreement the linear noise path must show with the sampled loop where no voltage
#: saturates (the issue's acceptance: 20 %).
AGREEMENT = 0.2


def _r(sim, lin):
    return sim / lin if lin > 0 and math.isfinite(sim) else math.nan


def _pair(v, nd=3):
    return " / ".join(f"{x:.{nd}f}" for x in v)


def _span(rng, nd=3):
    return " / ".join(f"{lo:.{nd}f}–{hi:.{nd}f}" for lo, hi in rng)


def _ratios(sim, gains, sigma):
    lin = [sigma * g for g in gains.rms_gain_e1_px] + [sigma * gains.rms_gain_u_V[0]]
    got = list(sim["e1_px"]) + [sim["u_V"][0]]
    return [_r(s, v) for s, v in zip(got, lin)]


def _lat(v):
    return "—" if not math.isfinite(v) and v != math.inf else (
        "> 300" if v == math.inf else f"{v:.1f}")


def _sat_text(ratios):
    ratios = [r for r in ratios if math.isfinite(r)]
    if not ratios:
        return "not comparable to"
    return f"{min(ratios):.0f} to {max(ratios):.0f} times"


def noise_path_section(quick: bool = False) -> tuple[str, dict, dict]:
    """Markdown, metrics and figures of the section (``quick``: 3 seeds, not 10)."""
    wait_for_compiled_loops()
    seeds = range(3 if quick else 10)
    res = ng.noise_path_study(seeds=seeds)
    sigma = res["noise_px"]
    lines = ["| controller | told σ [px] | RMS gain e_x / e_y [px/px] | RMS gain u1 [V/px] | "
             "linear at σ: e_x / e_y [px], u1 [V] | sampled, ±12 V: e_x / e_y [px], u1 [V] "
             "(sampled / linear) | frames at ±12 V | sampled, no limit (sampled / linear) | "
             "latency margin [ms] |", "|---|---|---|---|---|---|---|---|---|"]
    worst_ok, metrics_rows, sat_ratios = 0.0, {}, []
    for name, row in res["rows"].items():
        g, gf, sim, free = row["gains"], row["gains_unlimited"], row["sim"], row["sim_unlimited"]
        lin = (sigma * g.rms_gain_e1_px[0], sigma * g.rms_gain_e1_px[1], sigma * g.rms_gain_u_V[0])
        rat, rat_free = _ratios(sim, g, sigma), _ratios(free, gf, sigma)
        if sim["round_off_chaotic"]:
            sat_ratios += [hi / v for (lo, hi), v in zip(sim["e1_px_range"], lin[:2])]
            sat_ratios += [lo / v for (lo, hi), v in zip(sim["e1_px_range"], lin[:2])]
            limited = (f"**saturated** (round-off chaotic, range over seeds): "
                       f"{_span(sim['e1_px_range'])}, {_span(sim['u_V_range'][:1], 2)}")
        else:
            limited = (f"{_pair(sim['e1_px'])}, {sim['u_V'][0]:.3f} "
                       f"({_pair(rat, 2)})")
            worst_ok = max(worst_ok, max(abs(x - 1.0) for x in rat))
        worst_ok = max(worst_ok, max(abs(x - 1.0) for x in rat_free))
        told = f"{sigma:g}" if row["told"] else "not told"
        lines.append(
            f"| {name} | {told} | {_pair(g.rms_gain_e1_px)} | {g.rms_gain_u_V[0]:.2f} | "
            f"{_pair(lin, 4)} | {limited} | {100 * sim['saturated']:.1f} % | "
            f"{_pair(free['e1_px'])}, {free['u_V'][0]:.3f} ({_pair(rat_free, 2)}) | "
            f"{_lat(g.latency_margin_ms)} |")
        metrics_rows[name] = dict(gains=g.as_dict(), gains_unlimited=gf.as_dict(),
                                  sampled_12V=sim, sampled_no_limit=free, told=row["told"],
                                  ratio_12V=rat, ratio_no_limit=rat_free)
    names = list(res["rows"])
    paths = sorted({p for r in res["rows"].values() for p, v in r["gains"].paths_V.items()
                    if v[0] > 1e-9}, key=lambda p: (p.endswith("(direct)"), p))
    p_lines = ["| path of u1 | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for p in paths:
        cells = [res["rows"][n]["gains"].paths_V.get(p, (0.0,))[0] for n in names]
        p_lines.append(f"| {p} | " + " | ".join(f"{c:.2f}" if c > 1e-9 else "—" for c in cells)
                       + " |")
    p_lines.append("| **total** | " + " | ".join(
        f"**{res['rows'][n]['gains'].rms_gain_u_V[0]:.2f}**" for n in names) + " |")

    figures, sweep_note = {}, ""
    if res["sweeps"]:
        figures["noise_gains_vs_bandwidth"] = noise_gain_figure(
            res["sweeps"], f"Noise gains of the sampled loop at s = s_d (discrete "
            f"linearization; told σ = {sigma:g} px)")
        vis = next(iter(res["sweeps"].values()))["curves"]["robust-eso"]
        eso = list(res["sweeps"].values())[1]["curves"]
        fin = [(x, e, u) for x, e, u in zip(*vis) if math.isfinite(u)]
        rob = [u for u in eso["robust-eso"][2] if math.isfinite(u)]
        vis_fold = fin[-1][2] / fin[0][2]
        eso_fold = max(rob) / min(rob)
        if eso_fold < 0.25 * vis_fold:
            verdict = ("So the noise reaches the motors through the visual bandwidth (the "
                       "camera rule's ρ = √(a/σ) is that trade-off) far more than through the "
                       "torque-loop observers.")
        else:
            verdict = ("So both bandwidths carry the noise to the motors: the torque-loop "
                       "observers' ε̂ and ẑ enter the law's model (the analytic derivatives "
                       "take ϖ̇ = B(τ - C̄ϖ) + ε̂), and a noise-aware structure for them "
                       "(the cascade ESO) has something to cut.")
        sweep_note = (
            f"Against the visual observer's bandwidth robust-eso's voltage gain goes from "
            f"{fin[0][2]:.1f} V/px (ρ_x = {fin[0][0]:.0f} rad/s) to {fin[-1][2]:.1f} V/px "
            f"(ρ_x = {fin[-1][0]:.0f} rad/s, ×{vis_fold:.1f}), while its image-error gain stays "
            f"within {min(e[0] for _, e, _ in fin):.2f}–{max(e[0] for _, e, _ in fin):.2f} px/px "
            f"on x. Against the bandwidth ρ1 = ρ2 of the robot and motor ESOs it goes "
            f"{min(rob):.1f}–{max(rob):.1f} V/px (×{eso_fold:.1f}) over "
            f"{eso['robust-eso'][0][0]:g}–{eso['robust-eso'][0][-1]:g} rad/s. " + verdict)
    md = f"""
## The pixel-noise path of the sampled controllers, linearized

The margins above are those of the continuous design. This section linearizes what runs: the
**sampled** controller (one frame of the loop's own step, central differences) with the plant
discretized with its zero-order-held voltages (`ct.sample_system`, "zoh"), the camera between
them as the sampled loop forms it (latency, pixel noise, the depth of the noisy row), all
connected by name with `ct.interconnect` (`ibvt_ctrl.analysis.noise_gain`). The point: the
`robot` scenario's robot and 100 Hz camera with a **still target at s = s_d = (0, 25) px**, no
disturbances. δ̂ is frozen at the mean its runs settle at; the Kalman VSE's P at its steady
state; the gate accepts every frame. White pixel noise of σ px on each axis at the frame
rate; the RMS gains come from the stationary covariance (`ct.dlyap`). robust-eso and
kalman-vse are told σ = {sigma:g} px (their camera rule); the paper's designs are not told.
The sampled loop beside it: {res['seeds']} seeds, {res['t_final']:g} s, RMS over t ≥
{res['t_from']:g} s of the true image error and of u1. The latency margin is the largest
camera latency (whole frames and the interpolated fraction, not told to the controller) with
the discrete loop stable.

{chr(10).join(lines)}

Where no voltage reaches the limit the linear path agrees with the sampled loop to within
**{100 * worst_ok:.1f} %** (the acceptance is {100 * AGREEMENT:g} %). The paper's designs ask
enough voltage at σ = {sigma:g} px that the ±12 V limit clips it: there the loop is not
linear, its numbers are round-off chaotic (given as the range over seeds) and the image error
is {_sat_text(sat_ratios)} the linear one; without the limit they agree again.

The voltage's noise gain split by path (each term of u1 = C_c x_c + D_c m, its RMS gain [V/px];
the terms are correlated, so their squares need not add up to the total's):

{chr(10).join(p_lines)}

{sweep_note}

![noise gains against the observer bandwidths](noise_gains_vs_bandwidth.png)
"""
    metrics = dict(noise_px=sigma, seeds=res["seeds"], t_final=res["t_final"],
                   t_from=res["t_from"], rows=metrics_rows, worst_unsaturated_disagreement=worst_ok,
                   sweeps={k: {"rule": v["rule"], "title": v["title"], "curves": {c: {"x": list(x), "e1": [list(e) for e in e1],
                                                                   "u1": list(u)}
                                                               for c, (x, e1, u) in v["curves"].items()}}
                           for k, v in res["sweeps"].items()})
    return md, metrics, figures
