"""Figures of the MuJoCo study: the project's plant against MuJoCo's physics, on floors of
several frictions. Every function returns a :class:`matplotlib.figure.Figure` built without
pyplot."""
from __future__ import annotations

from matplotlib.figure import Figure

__all__ = ["physics_comparison_figure"]


def physics_comparison_figure(results: dict, title: str) -> Figure:
    """Image error, left-wheel slip and left-motor voltage of runs on several physics.

    Parameters
    ----------
    results : dict
        ``{label: SimulationResult}``; a result without ``slip1`` (the project's plant)
        has no slip curve.
    """
    fig = Figure(figsize=(11, 7.5), layout="constrained")
    ax_e, ax_y, ax_s, ax_u = fig.subplots(4, 1, sharex=True)
    for k, (label, res) in enumerate(results.items()):
        c = f"C{k}"
        ax_e.plot(res.t, res["e1_x_px"], color=c, lw=1, label=label)
        ax_y.plot(res.t, res["e1_y_px"], color=c, lw=1, label=label)
        if "slip1" in res.signals:
            ax_s.plot(res.t, res["slip1"], color=c, lw=1, label=label)
        ax_u.plot(res.t, res["u1"], color=c, lw=0.8, label=label)
    ax_e.set_ylabel("e_x [px]")
    ax_y.set_ylabel("e_y [px]")
    for ax in (ax_e, ax_y):
        ax.set_yscale("symlog", linthresh=1.0)
    ax_s.set_ylabel("left wheel slip rϖ1 − v [m/s]")
    ax_u.set_ylabel("u1 [V]")
    ax_u.set_xlabel("t [s]")
    for ax in (ax_e, ax_y, ax_s, ax_u):
        ax.grid(True, alpha=0.3)
    ax_e.legend(fontsize=8, ncol=2)
    fig.suptitle(title)
    return fig
