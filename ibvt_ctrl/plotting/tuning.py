"""Figures of a tuning (:mod:`ibvt_ctrl.analysis.tuning`): the search's progress, the tuned
gains against their bounds and defaults, and the trade-off between tracking and voltage
noise. Every function returns a :class:`matplotlib.figure.Figure` built without pyplot."""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

__all__ = ["convergence_figure", "gains_figure", "pareto_figure"]


def convergence_figure(scores, baseline: float, title: str) -> Figure:
    """Each evaluation's score and the best so far, with the defaults' score.

    Parameters
    ----------
    scores : array_like
        The objective of each evaluation, in order [px] (penalized ones included).
    baseline : float
        The defaults' objective [px].
    """
    scores = np.asarray(scores, dtype=float)
    fig = Figure(figsize=(7.5, 4.2), layout="constrained")
    ax = fig.subplots()
    k = np.arange(1, scores.size + 1)
    ax.semilogy(k, scores, ".", color="0.6", ms=4, label="evaluation")
    ax.semilogy(k, np.minimum.accumulate(scores), "-", color="C0", lw=2, label="best so far")
    ax.axhline(baseline, color="C3", ls="--", label=f"defaults ({baseline:.3g})")
    ax.set_xlabel("evaluation")
    ax.set_ylabel("objective: p95 max |e| + w·RMS voltage departure [px]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    return fig


def gains_figure(names, units, bounds, default, tuned, title: str) -> Figure:
    """The tuned and default value of each gain on its log-scaled search interval."""
    n = len(names)
    fig = Figure(figsize=(7.5, 0.55 * n + 1.6), layout="constrained")
    ax = fig.subplots()
    lo = np.log(np.array([b[0] for b in bounds]))
    hi = np.log(np.array([b[1] for b in bounds]))
    pos = lambda v: (np.log(np.asarray(v, dtype=float)) - lo) / (hi - lo)   # noqa: E731
    y = np.arange(n)[::-1]
    ax.barh(y, np.ones(n), color="0.92", edgecolor="0.7")
    ax.plot(pos(default), y, "o", color="C3", label="default")
    ax.plot(pos(tuned), y, "D", color="C0", label="tuned")
    for yi, d, t in zip(y, default, tuned):
        ax.annotate(f"{d:.3g} → {t:.3g}", (1.01, yi), va="center", fontsize=8,
                    annotation_clip=False)
    ax.set_yticks(y, [f"{nm} [{u}]" for nm, u in zip(names, units)])
    ax.set_xlim(0, 1)
    ax.set_xlabel("position in the search interval (log scale): 0 = lower bound, 1 = upper")
    ax.legend(fontsize=8, loc="lower left")
    ax.set_title(title)
    return fig


def pareto_figure(points: dict, title: str) -> Figure:
    """Tracking error against voltage noise of tunings at several weights.

    Parameters
    ----------
    points : dict
        ``{label: [(rms voltage departure [V], p95 max |e| [px], annotation), ...]}``.
    """
    fig = Figure(figsize=(7.5, 5.0), layout="constrained")
    ax = fig.subplots()
    for k, (label, pts) in enumerate(points.items()):
        pts = [p for p in pts if np.isfinite(p[0]) and np.isfinite(p[1])]
        if not pts:
            continue
        pts = sorted(pts)
        x, y = [p[0] for p in pts], [p[1] for p in pts]
        ax.plot(x, y, "o-" if label != "defaults" else "s", color=f"C{k}", label=label, ms=6)
        for xi, yi, note in pts:
            if note:
                ax.annotate(note, (xi, yi), textcoords="offset points", xytext=(4, 4),
                            fontsize=7)
    ax.set_xlabel("RMS voltage departure from the ideal camera [V]")
    ax.set_ylabel("p95 of max(|e_x|, |e_y|) after 20 s [px]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    return fig
