"""Figures of the simulation-based robustness studies (mismatch Monte Carlo, voltage
limits, Lyapunov bound). Each function returns a matplotlib ``Figure`` (no pyplot)."""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

__all__ = ["mismatch_figure", "actuator_limits_figure", "lyapunov_figure"]


def mismatch_figure(records_by_level: dict, threshold_px: float, title: str) -> Figure:
    """Steady-state max |e_x| of every Monte Carlo sample, per level and controller.

    Parameters
    ----------
    records_by_level : dict
        ``{level: records of monte_carlo}``.
    threshold_px : float
        Success threshold, drawn as a line.
    """
    fig = Figure(figsize=(8, 4.8), layout="constrained")
    ax = fig.subplots()
    ctrls = sorted({r["summary"].controller for recs in records_by_level.values() for r in recs})
    markers = {"adaptive-eso": "o", "backstepping": "s"}
    top = 1.0
    for recs in records_by_level.values():
        for r in recs:
            if r["summary"].completed:
                top = max(top, max(r["summary"].max_error_px))
    top *= 3.0
    fail_labelled = False
    for i, recs in enumerate(records_by_level.values()):
        for j, c in enumerate(ctrls):
            rs = [r for r in recs if r["summary"].controller == c]
            x0 = i * (len(ctrls) + 1) + j
            ok = [max(r["summary"].max_error_px) for r in rs if r["summary"].completed]
            bad = sum(not r["summary"].completed for r in rs)
            jitter = np.linspace(-0.25, 0.25, max(len(ok), 1))[:len(ok)]
            ax.plot(x0 + jitter, ok, markers.get(c, "o"), mfc="none", color=f"C{j}",
                    label=f"{c}" if i == 0 else None)
            if bad:
                ax.plot([x0], [top], "x", color="r", ms=10,
                        label=None if fail_labelled else "diverged / target lost (count beside)")
                fail_labelled = True
                ax.annotate(f"{bad} failed", (x0, top), textcoords="offset points", xytext=(6, -3),
                            fontsize=8, color="r")
    ax.axhline(threshold_px, color="k", ls="--", lw=1.0, label=f"success threshold {threshold_px:g} px")
    ticks = [i * (len(ctrls) + 1) + (len(ctrls) - 1) / 2 for i in range(len(records_by_level))]
    ax.set_xticks(ticks, [f"±{100 * lv:g} % plant" for lv in records_by_level])
    ax.set_yscale("log")
    ax.set_ylabel("steady-state max(|e_x|, |e_y|) [px]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    return fig


def actuator_limits_figure(runs, title: str) -> Figure:
    """x error and left voltage against time, one column per controller, one curve per
    voltage limit (runs of :func:`~ibvt_ctrl.analysis.robustness.actuator_limit_runs`)."""
    ctrls = list(dict.fromkeys(r["controller"] for r in runs))
    fig = Figure(figsize=(5.5 * len(ctrls), 6.5), layout="constrained")
    axs = np.atleast_2d(fig.subplots(2, len(ctrls), sharex=True))
    if axs.shape[0] != 2:
        axs = axs.T
    for j, c in enumerate(ctrls):
        for k, r in enumerate(x for x in runs if x["controller"] == c):
            lab = "no limit" if r["limit_V"] is None else f"±{r['limit_V']:g} V"
            res = r["result"]
            if res is None:
                axs[0, j].plot([], [], color=f"C{k}", label=f"{lab}: {r['summary'].error_type} at "
                               f"{r['summary'].error_time_s:.2f} s")
                continue
            axs[0, j].plot(res.t, res.e1_px[:, 0], color=f"C{k}", lw=1.0, label=lab)
            axs[1, j].plot(res.t, res["u1"], color=f"C{k}", lw=0.8, label=lab)
        axs[0, j].set_title(c)
        axs[0, j].set_ylabel("e_x [px]")
        axs[0, j].set_yscale("symlog", linthresh=10.0)
        axs[1, j].set_ylabel("u1 [V]")
        axs[1, j].set_yscale("symlog", linthresh=12.0)
        axs[1, j].set_xlabel("t [s]")
        for ax in axs[:, j]:
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7)
    fig.suptitle(title)
    return fig


def lyapunov_figure(res, rows, title: str) -> Figure:
    """V(t) of eq. 42 with the bound of eq. 47 for each T_m row, log scale."""
    fig = Figure(figsize=(8, 4.8), layout="constrained")
    ax = fig.subplots()
    from ..analysis.lyapunov import lyapunov_bound

    ax.semilogy(res.t, res["V"], "k", lw=1.2, label="V(t), eq. 42 (controller output)")
    for k, r in enumerate(rows):
        m = res.t >= r["T_m_s"] - 1e-12
        B = lyapunov_bound(res.t[m], r["V_Tm"], res.t[m][0], r["zeta"], r["mu"])
        ax.semilogy(res.t[m], B, color=f"C{k}", ls="--", lw=1.0,
                    label=f"eq. 47 from T_m = {r['T_m_s']:g} s (μ/ζ = {r['mu_over_zeta']:.3g})")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("V [SI: m², (rad/s)², (N·m)², ...]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(title)
    return fig
