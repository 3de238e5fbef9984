"""Study ``eso-poles``: the ESO of eqs. 25 / 34 on its own — poles, discretization limits,
transfer functions, the noise trade-off and the ramp error."""
from __future__ import annotations

import numpy as np

from ..analysis import eso_poles as ep
from ..params import paper_parameters
from ..plotting.linear import eso_bode_figure, eso_discrete_poles_figure, eso_noise_figure
from .framework import StudyOutput, register_study

__all__ = ["run_eso_poles_study", "RHOS"]

#: ESO poles of the study [rad/s] (the paper's 45 and factors 1/4 ... 4).
RHOS = (10.0, 22.5, 45.0, 90.0, 180.0)


@register_study("eso-poles", "ESO poles: discretization, transfer functions, noise and ramp errors")
def run_eso_poles_study(quick: bool = False) -> StudyOutput:
    rho_paper = paper_parameters().gains.rho1
    periods_ms = np.arange(1, 21)
    poles = {}
    for rho in RHOS:
        for form in ("euler", "zoh"):
            poles[(form, rho)] = np.array([np.real(ep.discrete_poles(rho, T * 1e-3, form)[0])
                                           for T in periods_ms])
    table_periods = (1, 2, 5, 10, 20)
    pole_rows = []
    for rho in RHOS:
        for T in table_periods:
            ze = float(np.real(ep.discrete_poles(rho, T * 1e-3, "euler")[0]))
            zz = float(np.real(ep.discrete_poles(rho, T * 1e-3, "zoh")[0]))
            zc = float(np.real(ep.discrete_poles(rho, T * 1e-3, "current")[0]))
            pole_rows.append({"rho": rho, "Ts_ms": T, "rho_Ts": rho * T * 1e-3, "euler": ze,
                              "zoh": zz, "current": zc,
                              "euler_damping": ep.equivalent_damping(ze),
                              "euler_stable": abs(ze) < 1.0})
    limits = {rho: ep.euler_limits(rho) for rho in RHOS}
    cont = {rho: np.sort(np.real(ep.continuous_poles(rho))).tolist() for rho in RHOS}

    omega = np.logspace(0, 4, 600)
    responses = {}
    for rho in RHOS:
        hd = ep.disturbance_tf(rho)(1j * omega)
        hn = ep.noise_tf(rho)(1j * omega)
        responses[rho] = (np.asarray(hd).reshape(-1), np.asarray(hn).reshape(-1))

    duration = 50.0 if quick else 200.0
    Ts = 0.01
    noise_rows = []
    for k, rho in enumerate(RHOS):
        nv = ep.noise_variance(rho)
        sim = ep.simulated_noise_variance(rho, duration=duration, seed=k)
        disc = ep.discrete_noise_variance(rho, Ts, "current")
        noise_rows.append({"rho": rho, "analytic_q1": nv["analytic"], "lyapunov_q1": nv["lyapunov"],
                           "sim_ratio": sim["ratio"], "sim_var": sim["simulated"],
                           "sim_analytic": sim["analytic"],
                           "sampled_10ms_ratio": disc / (Ts * rho**3 / 4.0)})
    slope = 2.0
    ramp_rows = [{"rho": rho, "analytic": ep.ramp_error(rho, slope),
                  "simulated": ep.simulated_ramp_error(rho, slope)} for rho in RHOS]

    figures = {
        "discrete_poles": eso_discrete_poles_figure(
            periods_ms, RHOS, poles, "ESO error pole against the period: forward Euler vs ZOH-exact"),
        "bode": eso_bode_figure(omega, responses, "ESO transfer functions (eq. 25 / 34)"),
        "noise_and_ramp": eso_noise_figure(
            np.array(RHOS), [r["sim_analytic"] for r in noise_rows],
            [r["sim_var"] for r in noise_rows],
            [r["sim_analytic"] * r["sampled_10ms_ratio"] for r in noise_rows],
            [r["analytic"] for r in ramp_rows], [r["simulated"] for r in ramp_rows],
            "ESO noise and ramp errors",
            "sampled ESO, 'current' form, 10 ms (exact, for the same q = σ²Ts)"),
    }

    lim_lines = ["| ρ [rad/s] | Euler monotone (ρTs ≤ 1) up to Ts [ms] | Euler damping ≥ 0.5 up to [ms] | Euler stable (ρTs < 2) up to [ms] |",
                 "|---|---|---|---|"]
    for rho in RHOS:
        L = limits[rho]
        lim_lines.append(f"| {rho:g} | {L['monotone']['Ts_ms']:.1f} | {L['damping_0.5']['Ts_ms']:.1f} "
                         f"| {L['stable']['Ts_ms']:.1f} |")
    pole_lines = ["| ρ [rad/s] | Ts [ms] | ρTs | Euler 1-ρTs | ZOH-exact e^(-ρTs) | current form | Euler equiv. damping |",
                  "|---|---|---|---|---|---|---|"]
    for r in pole_rows:
        pole_lines.append(f"| {r['rho']:g} | {r['Ts_ms']} | {r['rho_Ts']:.3f} | {r['euler']:+.3f}"
                          f"{'' if r['euler_stable'] else ' **unstable**'} | {r['zoh']:.3f} | "
                          f"{r['current']:.3f} | {r['euler_damping']:.2f} |")
    noise_lines = ["| ρ [rad/s] | var(ε̂) for q = 1: ρ³/4 | Lyapunov | simulated / analytic | sampled 10 ms (current form) / analytic |",
                   "|---|---|---|---|---|"]
    for r in noise_rows:
        noise_lines.append(f"| {r['rho']:g} | {r['analytic_q1']:.4g} | {r['lyapunov_q1']:.4g} | "
                           f"{r['sim_ratio']:.3f} | {r['sampled_10ms_ratio']:.3f} |")
    ramp_lines = ["| ρ [rad/s] | 2a/ρ | simulated | relative difference |", "|---|---|---|---|"]
    for r in ramp_rows:
        ramp_lines.append(f"| {r['rho']:g} | {r['analytic']:.5f} | {r['simulated']:.5f} | "
                          f"{abs(r['simulated'] / r['analytic'] - 1):.1e} |")
    L45 = limits[rho_paper]
    r180 = noise_rows[-1]
    md = f"""
The two ESOs (eq. 25 for ε, eq. 34 for d) are the same linear observer per channel:
ẋ1 = F + x2 with y = x1 measured, error matrix [[-2ρ, 1], [-ρ², 0]] with the double pole
**-ρ** (ρ = {', '.join(f'{r:g}' for r in RHOS)} /s give the continuous error poles
{'; '.join(f'{cont[r][0]:g}, {cont[r][1]:g}' for r in RHOS)} /s). Measured output y = x1 + n gives

x̂2 = ρ²/(s+ρ)² · x2 + ρ²s/(s+ρ)² · n.

Numbers produced by `ibvt-ctrl report eso-poles{' --quick' if quick else ''}`.

## Discretization at the camera period

Forward Euler puts the double pole at 1 - ρTs; the ZOH-exact discretization (and the
project's default "current" predictor–corrector form) at e^(-ρTs), stable for every Ts.
Euler stops being monotone at ρTs = 1 (the pole passes z = 0 and the error rings with
alternating sign), its equivalent damping ratio falls below 0.5 at ρTs = 1.16 and it is
unstable from ρTs = 2:

{chr(10).join(lim_lines)}

For the paper's ρ = {rho_paper:g} /s forward Euler is safe up to {L45['monotone']['Ts_ms']:.1f} ms
(monotone) and stable up to {L45['stable']['Ts_ms']:.1f} ms, so at 10 ms the choice of
discretization does not decide stability; at ρ = 180 /s Euler is already unstable at 12 ms.

{chr(10).join(pole_lines)}

![discrete poles](discrete_poles.png)

## Transfer functions

The disturbance reaches its estimate through a critically damped low-pass of bandwidth
≈ 0.64ρ (−3 dB); measurement noise reaches it through the band-pass ρ²s/(s+ρ)², which
differentiates below ρ and peaks at ω = ρ with gain ρ/2 [1/s] (22.5 /s for ρ = 45): noise in
the measured e2 or e3 near the ESO bandwidth reaches the estimate amplified by ρ/2.

![Bode](bode.png)

## Noise trade-off

With white measurement noise of two-sided intensity q, var(ε̂) = q ρ³/4 (the H2 norm of
ρ²s/(s+ρ)²): quadrupling ρ from 45 to 180 /s multiplies the estimate's variance by 64.
Simulation: the ZOH-exact ESO at 0.2 ms steps with held white noise (σn = 1e-3, q = σn²·0.2 ms),
{duration:g} s per ρ, seeded.

{chr(10).join(noise_lines)}

The simulated variances match ρ³/4 within sampling error (the ratio column). The sampled ESO at
the 10 ms camera period (the controller's "current" form, exact discrete variance for the same
q = σ²Ts) follows the law while ρTs is small and falls below it as ρTs grows
({r180['sampled_10ms_ratio']:.2f} of it at ρ = 180 /s): sampling limits the noise bandwidth.

## Ramp-tracking error

For a ramp disturbance x2 = a·t the estimation error settles at 2a/ρ (final-value theorem on
1 − ρ²/(s+ρ)² = s(s+2ρ)/(s+ρ)²). Simulated with the project's `eso_rhs` (eq. 25) for a = {slope:g}
(units/s), solve_ivp rtol 1e-10, 20/ρ seconds:

{chr(10).join(ramp_lines)}

So ρ trades the lag on a changing disturbance (∝ 1/ρ) against noise on the estimate (∝ ρ³).

![noise and ramp](noise_and_ramp.png)
"""
    metrics = {"rhos": list(RHOS), "continuous_poles": {str(k): v for k, v in cont.items()},
               "discrete_poles": pole_rows,
               "euler_limits": {str(k): v for k, v in limits.items()},
               "noise": noise_rows, "ramp": ramp_rows, "ramp_slope": slope,
               "noise_sim_duration_s": duration, "quick": quick}
    headline = (f"forward-Euler ESO at ρ = {rho_paper:g} /s unstable beyond Ts = "
                f"{L45['stable']['Ts_ms']:.1f} ms; ε̂ noise variance ∝ ρ³ confirmed")
    return StudyOutput(title="ESO poles: discretization, transfer functions, noise and ramp errors",
                       markdown=md, metrics=metrics, figures=figures, headline=headline)
