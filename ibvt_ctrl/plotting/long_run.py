"""Figures of the long-run studies (:mod:`ibvt_ctrl.analysis.long_run`). Each function
returns a matplotlib ``Figure`` (no pyplot)."""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

__all__ = ["long_run_figure", "robot_run_figure"]


def long_run_figure(records, title: str) -> Figure:
    """Per window: worst |e_x| (log), largest δ̂2, largest ‖d̂‖ (log), peak |u| (log), for
    each record of
    :func:`~ibvt_ctrl.analysis.long_run.long_run_runs`, one line per controller and limit
    (a failed run stops where it failed)."""
    fig = Figure(figsize=(9, 10), layout="constrained")
    ax_e, ax_d, ax_z, ax_u = fig.subplots(4, 1, sharex=True)
    styles = {None: "-", 12.0: "--"}
    for k, rec in enumerate(records):
        lab = f"{rec['controller']}, " + ("ideal supply" if rec["limit_V"] is None
                                          else f"±{rec['limit_V']:g} V")
        color = {"backstepping": "C1", "adaptive-eso": "C0", "robust-eso": "C2"}.get(
            rec["controller"], f"C{k}")
        ls = styles.get(rec["limit_V"], ":")
        if not rec["completed"]:
            lab += f" ({rec['error_type']} at {rec['error_time_s']:.1f} s)"
        wins = rec.get("windows")
        if not wins:
            ax_e.plot([], [], ls, color=color, label=lab)
            continue
        t0 = np.array([w["t0_s"] for w in wins])
        ax_e.plot(t0, [w["max_abs_error_px_x"] for w in wins], ls, color=color, label=lab,
                  drawstyle="steps-post")
        ax_u.plot(t0, [w["max_abs_voltage_V"] for w in wins], ls, color=color,
                  drawstyle="steps-post")
        if "delta_hat_max" in wins[0]:
            ax_d.plot(t0, [w["delta_hat_max"][1] for w in wins], ls, color=color,
                      drawstyle="steps-post")
        if "d_hat_norm_max" in wins[0]:
            ax_z.plot(t0, [w["d_hat_norm_max"] for w in wins], ls, color=color,
                      drawstyle="steps-post")
    ax_d.axhline(3.6, color="k", lw=0.8, ls=":", label="true bound of θ2 (3.6 m/s)")
    ax_e.set_yscale("log")
    ax_u.set_yscale("log")
    ax_z.set_yscale("log")
    ax_d.set_yscale("symlog", linthresh=0.1)
    ax_e.set_ylabel("worst |e_x| per window [px]")
    ax_d.set_ylabel("largest δ̂2 per window [m/s]")
    ax_z.set_ylabel("largest ‖d̂‖ per window [N·m/s]")
    ax_u.set_ylabel("peak |u| per window [V]")
    ax_u.set_xlabel("window start t [s]")
    for ax in (ax_e, ax_d, ax_z, ax_u):
        ax.grid(True, which="both", alpha=0.3)
    ax_d.set_ylim(bottom=0.0)
    handles, labels = ax_e.get_legend_handles_labels()
    ax_u.legend(handles, labels, fontsize=7, ncol=2, loc="upper right")
    ax_d.legend(fontsize=7)
    ax_e.set_title(title)
    return fig


def robot_run_figure(res, title: str) -> Figure:
    """One run of the ``robot`` scenario: the image error, the voltages against the limit,
    and δ̂ over time."""
    fig = Figure(figsize=(9, 7), layout="constrained")
    ax_e, ax_u, ax_x = fig.subplots(3, 1, sharex=True)
    e = res.e1_px
    ax_e.plot(res.t, e[:, 0], label="e_x")
    ax_e.plot(res.t, e[:, 1], label="e_y")
    ax_e.set_ylabel("image error [px]")
    ax_e.set_yscale("symlog", linthresh=1.0)
    ax_u.plot(res.t, res["u1"], lw=0.6, label="u1")
    ax_u.plot(res.t, res["u2"], lw=0.6, label="u2")
    lim = res.scenario.options_for_run().voltage_limit
    if lim is not None:
        for v in (-lim, lim):
            ax_u.axhline(v, color="k", ls="--", lw=0.8)
    ax_u.set_ylabel("motor voltage [V]")
    if "delta_hat1" in res.signals:
        ax_x.plot(res.t, res["delta_hat1"], label="δ̂1 [m/s]")
        ax_x.plot(res.t, res["delta_hat2"], label="δ̂2 [m/s]")
    ax_x.set_ylabel("bound estimate δ̂ [m/s]")
    ax_x.set_xlabel("t [s]")
    for ax in (ax_e, ax_u, ax_x):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    ax_e.set_title(title)
    return fig
