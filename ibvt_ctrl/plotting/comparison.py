"""Figures of the ESO-versus-Kalman study (matplotlib ``Figure`` objects, no pyplot)."""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

__all__ = ["condition_bars_figure", "condition_traces_figure", "estimator_figure"]

_COLORS = {"adaptive-eso": "tab:orange", "robust-eso": "tab:green", "kalman-vse": "tab:blue",
           "backstepping": "tab:gray"}


def condition_bars_figure(summary, cases, controllers, title: str, labels=None,
                          t_from: float = 5.0) -> Figure:
    """Worst-case max steady-state |e_x| and mean voltage chatter per condition and
    controller (grouped bars, log scale); a controller that failed in some run is marked
    with its failure count.

    Parameters
    ----------
    summary : dict
        ``{case: {controller: summary}}`` (:func:`~ibvt_ctrl.analysis.comparison.summarize`).
    cases : sequence
        The keys of ``summary`` to draw, in order.
    controllers : sequence of str
    title : str
    labels : sequence of str, optional
        The conditions' names shown on the axis (default: ``cases``).
    t_from : float
        Start of the steady-state window of the runs [s] (for the axis labels).
    """
    fig = Figure(figsize=(12, 8.5), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    x = np.arange(len(cases))
    width = 0.8 / len(controllers)
    specs = [("worst_max_error_px", f"worst max |e_x|, t ≥ {t_from:g} s [px]", lambda v: v["x"]),
             ("mean_voltage_tv_V", f"mean total variation of u, t ≥ {t_from:g} s [V]",
              lambda v: v)]
    for ax, (key, ylabel, get) in zip(axes, specs):
        top = 1.0
        for j, ctrl in enumerate(controllers):
            vals, fails = [], []
            for case in cases:
                s = summary.get(case, {}).get(ctrl, {})
                vals.append(get(s[key]) if key in s else np.nan)
                fails.append(s.get("failures", 0))
            vals = np.array(vals, dtype=float)
            top = max(top, np.nanmax(vals) if np.isfinite(vals).any() else top)
            pos = x + (j - (len(controllers) - 1) / 2) * width
            ax.bar(pos, vals, width, label=ctrl, color=_COLORS.get(ctrl.split(",")[0]))
            for p_, f_, case in zip(pos, fails, cases):
                if f_:
                    runs = summary[case][ctrl]["runs"]
                    ax.annotate(f"×{f_}/{runs}", (p_, 1.0), xycoords=("data", "axes fraction"),
                                ha="center", va="top",
                                color=_COLORS.get(ctrl.split(",")[0], "k"),
                                fontsize=8, rotation=90)
        ax.set_yscale("log")
        ax.set_ylabel(ylabel)
        ax.grid(True, axis="y", which="both", alpha=0.3)
    axes[0].legend(fontsize=9, title="×k/n: failed (diverged or lost) in k of n runs",
                   loc="lower left", bbox_to_anchor=(0.0, 1.0), ncols=len(controllers),
                   frameon=False)
    axes[1].set_xticks(x, cases if labels is None else labels, rotation=30, ha="right",
                       fontsize=9)
    fig.suptitle(title)
    return fig


def condition_traces_figure(traces, title: str) -> Figure:
    """Tracking error e_x [px] against time for a few conditions.

    Parameters
    ----------
    traces : dict
        ``{condition: {controller: SimulationResult or None}}``; None for a failed run.
    """
    n = len(traces)
    fig = Figure(figsize=(11, 2.9 * n), layout="constrained")
    axes = np.atleast_1d(fig.subplots(n, 1, sharex=True))
    for ax, (case, by_ctrl) in zip(axes, traces.items()):
        lim = 1.0
        for ctrl, res in by_ctrl.items():
            if res is None:
                ax.plot([], [], color=_COLORS.get(ctrl), label=f"{ctrl} (failed)")
                continue
            e = res.e1_px[:, 0]
            late = res.t >= res.scenario.steady_state_start
            lim = max(lim, 1.3 * np.abs(e[late]).max())
            ax.plot(res.t, e, lw=0.8, color=_COLORS.get(ctrl), label=ctrl)
        ax.set_ylim(-lim, lim)
        ax.set_title(case)
        ax.set_ylabel("e1 x [px]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title)
    return fig


def estimator_figure(res_kalman, res_eso, title: str) -> Figure:
    """θ̂ of the Kalman VSE against θ, and ε̂ of both controllers against ε."""
    fig = Figure(figsize=(11, 6.5), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True)
    for k in range(2):
        ax = axes[0, k]
        if res_kalman is not None:
            ax.plot(res_kalman.t, res_kalman[f"theta{k + 1}"], "k", lw=1.2, label=f"θ{k + 1}")
            ax.plot(res_kalman.t, res_kalman[f"theta_hat{k + 1}"], color=_COLORS["kalman-vse"],
                    lw=0.8, label=f"θ̂{k + 1} (Kalman VSE)")
        ax.set_ylabel(f"θ{k + 1} [m/s]")
        _legend_or_note(ax)
        ax.grid(True, alpha=0.3)
        ax = axes[1, k]
        ref = res_kalman if res_kalman is not None else res_eso
        if ref is not None:
            ax.plot(ref.t, ref[f"eps{k + 1}"], "k", lw=1.2, label=f"ε{k + 1}")
            span = 3.0 * max(np.abs(ref[f"eps{k + 1}"]).max(), 1e-3)
            ax.set_ylim(-span, span)     # the first second's transient runs off the axis
        for res, ctrl in ((res_eso, "adaptive-eso"), (res_kalman, "kalman-vse")):
            if res is not None:
                ax.plot(res.t, res[f"eps_hat{k + 1}"], color=_COLORS[ctrl], lw=0.8,
                        label=f"ε̂{k + 1} ({ctrl})")
        ax.set_ylabel(f"ε{k + 1} [rad/s²]")
        ax.set_xlabel("t [s]")
        _legend_or_note(ax)
        ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    return fig


def _legend_or_note(ax):
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no completed run", transform=ax.transAxes, ha="center")
