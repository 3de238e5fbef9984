"""Figures of the §IV reproduction (Figs. 3–5 of the paper) and the period sweep.

Every function returns a :class:`matplotlib.figure.Figure` built without pyplot, so no
window or global state is involved; the report layer saves them.
"""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from ..sim.result import SimulationResult

__all__ = ["image_plane_figure", "tracking_error_figure", "voltage_figure",
           "period_sweep_figure", "summary_figure"]


def image_plane_figure(results, title: str) -> Figure:
    """Trajectory of the target's projection on the image plane (paper Figs. 3, 4).

    Parameters
    ----------
    results : sequence of SimulationResult
        One or more runs of the same scenario, drawn on the same image.
    title : str
    """
    fig = Figure(figsize=(6.4, 6.0), layout="constrained")
    ax = fig.subplots()
    res0 = results[0]
    cam = res0.scenario.params.camera
    w, h = cam.resolution
    ax.add_patch(Rectangle((-w / 2, -h / 2), w, h, fill=False, ls="--", lw=1.0, color="0.5",
                           label=f"{w}×{h} px image"))
    for res in results:
        s = res.s_px
        ax.plot(s[:, 0], s[:, 1], lw=1.0, label=res.label)
    ax.plot(*res0.s_px[0], "o", color="k", ms=6, label=f"s(0) = {np.round(res0.s_px[0]).tolist()} px")
    ax.plot(*res0.scenario.sd_px, "*", color="r", ms=12, label=f"s_d = {list(res0.scenario.sd_px)} px")
    ax.set_xlabel("x [px] (right)")
    ax.set_ylabel("y [px] (down)")
    ax.invert_yaxis()
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title)
    return fig


def tracking_error_figure(results, title: str, t_from: float | None = None,
                          paper_max=None) -> Figure:
    """Tracking errors e1 = s - s_d in pixels against time (paper Fig. 5).

    Parameters
    ----------
    results : sequence of SimulationResult
    title : str
    t_from : float, optional
        Start of the steady-state window [s], shaded.
    paper_max : dict, optional
        ``{label: (max_x_px, max_y_px)}``: the paper's reported maxima, drawn as dotted
        ±bands in the zoomed panels.
    """
    fig = Figure(figsize=(10, 7), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True)
    for res in results:
        e = res.e1_px
        for col in range(2):
            for row in range(2):
                axes[row, col].plot(res.t, e[:, col], lw=0.9, label=res.label)
    t_ss = results[0].scenario.steady_state_start if t_from is None else t_from
    for col, name in enumerate(("x", "y")):
        axes[0, col].set_title(f"e1 {name} (whole run)")
        axes[1, col].set_title(f"e1 {name}, steady state (t ≥ {t_ss:g} s), zoomed")
        mask = results[0].t >= t_ss
        span = max(np.max(np.abs(r.e1_px[r.t >= t_ss, col])) for r in results)
        if paper_max:
            for label, vals in paper_max.items():
                axes[1, col].axhline(vals[col], ls=":", color="k", lw=0.8)
                axes[1, col].axhline(-vals[col], ls=":", color="k", lw=0.8)
                axes[1, col].text(results[0].t[-1], vals[col], f" paper {label}: {vals[col]:g} px",
                                  fontsize=7, va="bottom", ha="right")
                span = max(span, vals[col])
        axes[1, col].set_xlim(t_ss, results[0].t[-1]) if mask.any() else None
        axes[1, col].set_ylim(-1.15 * span, 1.15 * span)
        for row in range(2):
            axes[row, col].set_ylabel(f"e1 {name} [px]")
            axes[row, col].grid(True, alpha=0.3)
            axes[row, col].axvspan(t_ss, results[0].t[-1], color="0.9", zorder=-1)
        axes[1, col].set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    return fig


def voltage_figure(results, title: str) -> Figure:
    """Motor voltages u1, u2 [V] against time."""
    fig = Figure(figsize=(10, 4.5), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    for res in results:
        for k in range(2):
            axes[k].plot(res.t, res[f"u{k + 1}"], lw=0.8, label=res.label)
    for k in range(2):
        axes[k].set_title(f"u{k + 1} ({'left' if k == 0 else 'right'} motor)")
        axes[k].set_xlabel("t [s]")
        axes[k].grid(True, alpha=0.3)
    axes[0].set_ylabel("voltage [V]")
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    return fig


def period_sweep_figure(series, title: str) -> Figure:
    """Steady-state max |e1| against camera period for several controller variants.

    Parameters
    ----------
    series : sequence of (str, sequence of dict)
        One curve per controller variant: its legend label and its runs, each a dict with
        ``period_ms``, ``ok`` (bool), ``max_x_px``, ``max_y_px``; runs that failed are
        drawn as crosses at the top of the axis.
    """
    fig = Figure(figsize=(10, 4.5), layout="constrained")
    axes = fig.subplots(1, 2)
    for label, sel in series:
        for col, key in enumerate(("max_x_px", "max_y_px")):
            ok = [r for r in sel if r["ok"]]
            line, = axes[col].plot([r["period_ms"] for r in ok], [r[key] for r in ok], "o-",
                                   label=label)
            bad = [r for r in sel if not r["ok"]]
            if bad:
                axes[col].plot([r["period_ms"] for r in bad], [np.nan] * len(bad))
                for r in bad:
                    axes[col].annotate("×", (r["period_ms"], 1.0), xycoords=("data", "axes fraction"),
                                       ha="center", va="top", color=line.get_color(), fontsize=14)
    for col, name in enumerate(("x", "y")):
        axes[col].set_xscale("log")
        axes[col].set_yscale("log")
        axes[col].set_xlabel("camera / controller period [ms]")
        axes[col].set_ylabel(f"max |e1 {name}|, t ≥ 5 s [px]")
        axes[col].grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8, title="× = diverged / target lost")
    fig.suptitle(title)
    return fig


def summary_figure(res: SimulationResult) -> Figure:
    """One run at a glance: image-plane trajectory, e1 [px] and motor voltages [V]."""
    fig = Figure(figsize=(12, 4.2), layout="constrained")
    ax_img, ax_e, ax_u = fig.subplots(1, 3)
    s = res.s_px
    cam = res.scenario.params.camera
    w, h = cam.resolution
    ax_img.add_patch(Rectangle((-w / 2, -h / 2), w, h, fill=False, ls="--", color="0.5"))
    ax_img.plot(s[:, 0], s[:, 1], lw=0.9)
    ax_img.plot(*s[0], "ko", label="s(0)")
    ax_img.plot(*res.scenario.sd_px, "r*", ms=10, label="s_d")
    ax_img.invert_yaxis()
    ax_img.set_aspect("equal", adjustable="datalim")
    ax_img.set_xlabel("x [px]")
    ax_img.set_ylabel("y [px]")
    ax_img.legend(fontsize=8)
    ax_img.set_title("image plane")
    e = res.e1_px
    ax_e.plot(res.t, e[:, 0], label="e1 x")
    ax_e.plot(res.t, e[:, 1], label="e1 y")
    ax_e.set_xlabel("t [s]")
    ax_e.set_ylabel("tracking error [px]")
    ax_e.legend(fontsize=8)
    ax_e.grid(True, alpha=0.3)
    ax_e.set_title("tracking error e1 = s - s_d")
    ax_u.plot(res.t, res["u1"], lw=0.8, label="u1 (left)")
    ax_u.plot(res.t, res["u2"], lw=0.8, label="u2 (right)")
    ax_u.set_xlabel("t [s]")
    ax_u.set_ylabel("voltage [V]")
    ax_u.legend(fontsize=8)
    ax_u.grid(True, alpha=0.3)
    ax_u.set_title("motor voltages")
    fig.suptitle(f"{res.controller} on {res.scenario.name!r} ({res.engine} engine)")
    return fig
