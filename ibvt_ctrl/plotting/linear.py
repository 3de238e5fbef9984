"""Figures of the linear analyses: ESO poles and transfer functions, closed-loop poles,
margins. Every function returns a :class:`matplotlib.figure.Figure` built without pyplot.
"""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

__all__ = [
    "eso_discrete_poles_figure",
    "eso_bode_figure",
    "eso_noise_figure",
    "closed_loop_poles_figure",
    "margins_vs_figure",
    "loop_bode_figure",
    "noise_gain_figure",
]


def eso_discrete_poles_figure(periods_ms, rhos, poles: dict, title: str) -> Figure:
    """Discrete ESO error pole against the camera period, forward Euler and ZOH-exact.

    Parameters
    ----------
    periods_ms : array_like
        Periods [ms].
    rhos : sequence of float
        ESO poles ρ [rad/s].
    poles : dict
        ``{(form, rho): array of the (double, real) pole per period}``.
    """
    fig = Figure(figsize=(7.5, 4.8), layout="constrained")
    ax = fig.subplots()
    colors = dict(zip(rhos, ["C0", "C1", "C2", "C3", "C4", "C5", "C6"]))
    for (form, rho), z in poles.items():
        ax.plot(periods_ms, np.real(z), ls="-" if form == "zoh" else "--", marker=".",
                color=colors[rho], label=f"ρ = {rho:g} /s, {'ZOH-exact e^(-ρTs)' if form == 'zoh' else 'Euler 1 - ρTs'}")
    ax.axhline(-1.0, color="r", lw=1.0, label="stability limit z = -1")
    ax.axhline(0.0, color="0.4", lw=0.8, ls=":", label="z = 0 (Euler: ρTs = 1, below: ringing)")
    ax.set_xlabel("camera / controller period Ts [ms]")
    ax.set_ylabel("discrete error pole z (double, real)")
    ax.set_ylim(-2.7, 1.05)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="lower left")
    ax.set_title(title)
    return fig


def eso_bode_figure(omega, responses: dict, title: str) -> Figure:
    """Bode magnitude and phase of disturbance→estimate and noise→estimate.

    Parameters
    ----------
    omega : array_like
        Frequencies [rad/s].
    responses : dict
        ``{rho: (H_disturbance(jω), H_noise(jω))}`` complex arrays.
    """
    fig = Figure(figsize=(10, 6.2), layout="constrained")
    axs = fig.subplots(2, 2, sharex=True)
    for rho, (hd, hn) in responses.items():
        for col, h in enumerate((hd, hn)):
            axs[0, col].semilogx(omega, 20 * np.log10(np.abs(h)), label=f"ρ = {rho:g} /s")
            axs[1, col].semilogx(omega, np.degrees(np.unwrap(np.angle(h))), label=f"ρ = {rho:g} /s")
    axs[0, 0].set_title("disturbance → estimate  ρ²/(s+ρ)²")
    axs[0, 1].set_title("measurement noise → estimate  ρ²s/(s+ρ)²")
    axs[0, 0].set_ylabel("magnitude [dB]")
    axs[0, 1].set_ylabel("magnitude [dB re 1/s]")
    for ax in axs[1]:
        ax.set_xlabel("frequency ω [rad/s]")
        ax.set_ylabel("phase [deg]")
    axs[0, 0].set_ylim(-60, 5)
    for ax in axs.flat:
        ax.grid(True, which="both", alpha=0.3)
    axs[0, 1].legend(fontsize=8)
    fig.suptitle(title)
    return fig


def eso_noise_figure(rhos, analytic, simulated, discrete, ramp_analytic, ramp_sim,
                     title: str, discrete_label: str) -> Figure:
    """Left: variance of the disturbance estimate against ρ (analytic qρ³/4, simulated,
    sampled ESO). Right: ramp-tracking error against ρ (2a/ρ, simulated)."""
    fig = Figure(figsize=(10, 4.4), layout="constrained")
    a, b = fig.subplots(1, 2)
    a.loglog(rhos, analytic, "k-", label="analytic q ρ³/4")
    a.loglog(rhos, simulated, "o", label="simulated (ZOH-exact ESO, white noise)")
    a.loglog(rhos, discrete, "s", mfc="none", label=discrete_label)
    a.set_xlabel("ESO pole ρ [rad/s]")
    a.set_ylabel("variance of ε̂ [(unit/s)²]")
    a.set_title("noise on the estimate grows as ρ³")
    a.grid(True, which="both", alpha=0.3)
    a.legend(fontsize=8)
    b.loglog(rhos, ramp_analytic, "k-", label="analytic 2a/ρ")
    b.loglog(rhos, ramp_sim, "o", label="simulated (continuous ESO, eq. 25)")
    b.set_xlabel("ESO pole ρ [rad/s]")
    b.set_ylabel("steady error x2 - x̂2 for x2 = a t [unit]")
    b.set_title("ramp-tracking error falls as 1/ρ")
    b.grid(True, which="both", alpha=0.3)
    b.legend(fontsize=8)
    fig.suptitle(title)
    return fig


def closed_loop_poles_figure(sweeps: dict, lam_min_line: float | None, title: str) -> Figure:
    """Closed-loop eigenvalues in the complex plane, one panel per swept parameter.

    Parameters
    ----------
    sweeps : dict
        ``{parameter label: [(value label, poles array), ...]}``.
    lam_min_line : float, optional
        Draw Re s = -λmin(Γ) (the error decay rate ζ/2 of eq. 46).
    """
    n = len(sweeps)
    fig = Figure(figsize=(4.4 * n, 4.6), layout="constrained")
    axs = np.atleast_1d(fig.subplots(1, n))
    for ax, (param, runs) in zip(axs, sweeps.items()):
        for k, (lab, poles) in enumerate(runs):
            ax.plot(np.real(poles), np.imag(poles), "x" if k % 2 else "+", ms=7, label=lab)
        if lam_min_line is not None:
            ax.axvline(-lam_min_line, color="r", ls="--", lw=1.0,
                       label=f"Re s = -λmin(Γ) = -{lam_min_line:g} (ζ/2)")
        ax.set_xscale("symlog", linthresh=10.0)
        ax.set_xlabel("Re s [1/s] (symlog)")
        ax.set_ylabel("Im s [rad/s]")
        ax.set_title(f"against {param}")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title)
    return fig


def margins_vs_figure(x, rows: dict, xlabel: str, title: str, logx: bool = False) -> Figure:
    """Margins against a swept quantity: three panels (gain margins [dB], phase margins
    [deg], delay margins [ms]).

    Parameters
    ----------
    x : array_like
    rows : dict
        ``{panel: {curve label: values}}`` with panels ``"gain"``, ``"phase"``, ``"delay"``.
    """
    fig = Figure(figsize=(12, 4.2), layout="constrained")
    axs = fig.subplots(1, 3)
    ylabels = {"gain": "gain margin [dB]", "phase": "phase margin [deg]",
               "delay": "delay margin [ms]"}
    for ax, panel in zip(axs, ("gain", "phase", "delay")):
        for lab, vals in rows.get(panel, {}).items():
            v = np.array([np.nan if (val is None or not np.isfinite(val)) else val for val in vals],
                         dtype=float)
            ax.plot(x, v, "o-", label=lab)
        if logx:
            ax.set_xscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabels[panel])
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title)
    return fig


def loop_bode_figure(omega, loops: dict, title: str) -> Figure:
    """Bode plot of SISO loop transfers (magnitude and phase).

    Parameters
    ----------
    loops : dict
        ``{label: L(jω)}`` complex arrays.
    """
    fig = Figure(figsize=(8, 6), layout="constrained")
    a, b = fig.subplots(2, 1, sharex=True)
    for lab, L in loops.items():
        a.semilogx(omega, 20 * np.log10(np.abs(L)), label=lab)
        ph = np.degrees(np.unwrap(np.angle(L)))
        b.semilogx(omega, ph, label=lab)
    a.axhline(0.0, color="k", lw=0.8)
    b.axhline(-180.0, color="k", lw=0.8)
    b.axhline(180.0, color="k", lw=0.8, ls=":")
    a.set_ylabel("|L(jω)| [dB]")
    b.set_ylabel("phase of L [deg]")
    b.set_xlabel("frequency ω [rad/s]")
    a.set_ylim(-60, 80)
    for ax in (a, b):
        ax.grid(True, which="both", alpha=0.3)
    a.legend(fontsize=8)
    a.set_title(title)
    return fig


def noise_gain_figure(sweeps: dict, title: str) -> Figure:
    """RMS noise gains against observer bandwidths: one column per sweep, the image error
    (top, x solid and y dashed) and the voltage u1 (bottom), log x, with the design's value
    marked.

    Parameters
    ----------
    sweeps : dict
        ``{x label: {"title": panel title, "rule": x of the design, "rule_label": its
        legend, "curves": {controller: (x, e1 gains (n, 2), u gains (n,))}}}``; an unstable
        point is NaN.
    """
    from matplotlib.ticker import NullFormatter

    fig = Figure(figsize=(5.6 * len(sweeps), 7.4), layout="constrained")
    axs = fig.subplots(2, len(sweeps), squeeze=False)
    for col, (xlabel, sweep) in enumerate(sweeps.items()):
        top, bottom = axs[0, col], axs[1, col]
        for k, (name, (x, e1, u)) in enumerate(sweep["curves"].items()):
            color = f"C{k}"
            e1 = np.asarray(e1, dtype=float)
            top.plot(x, e1[:, 0], "o-", color=color, label=f"{name}, e_x")
            top.plot(x, e1[:, 1], "s--", color=color, label=f"{name}, e_y")
            bottom.plot(x, u, "o-", color=color, label=f"{name}, u1")
        for ax in (top, bottom):
            ax.axvline(sweep["rule"], color="0.4", lw=0.8, ls=":", label=sweep["rule_label"])
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7)
        bottom.set_yscale("log")
        bottom.yaxis.set_minor_formatter(NullFormatter())
        top.set_ylim(bottom=0.0)
        top.set_ylabel("RMS image error per px of noise [px/px]")
        bottom.set_ylabel("RMS voltage per px of noise [V/px]")
        bottom.set_xlabel(xlabel)
        top.set_title(sweep["title"])
    fig.suptitle(title)
    return fig
