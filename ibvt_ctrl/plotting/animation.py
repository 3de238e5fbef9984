"""Animations of a run: the image-plane trajectory and the top view of robot and target.

Each function returns a :class:`matplotlib.animation.FuncAnimation` on a pyplot-free
``Figure``; the report and CLI layers save it (``report.framework.save_gif``).
"""
from __future__ import annotations

import numpy as np
from matplotlib.animation import FuncAnimation
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from ..model.world import camera_axes

__all__ = ["image_plane_animation", "top_view_animation", "frame_indices"]


def _freeze_layout(fig: Figure) -> None:
    """Lay the figure out once; re-running constrained layout on every frame dominates the
    cost of writing an animation."""
    engine = fig.get_layout_engine()
    if engine is not None:
        engine.execute(fig)
        fig.set_layout_engine("none")


def _animation(fig: Figure, update, n_frames: int) -> FuncAnimation:
    """A FuncAnimation that also carries its figure, frame function and frame count as
    public attributes (``figure``, ``frame_update``, ``frame_count``), so that a writer can
    draw each frame once itself (:func:`ibvt_ctrl.report.framework.save_gif`)."""
    anim = FuncAnimation(fig, update, frames=n_frames, blit=False)
    anim.figure, anim.frame_update, anim.frame_count = fig, update, n_frames
    return anim


def frame_indices(t, n_frames: int) -> np.ndarray:
    """Indices of ``n_frames`` samples of ``t`` evenly spaced in time (first and last kept)."""
    if n_frames < 2:
        raise ValueError(f"n_frames = {n_frames!r} must be >= 2")
    t = np.asarray(t, dtype=float)
    return np.unique(np.searchsorted(t, np.linspace(t[0], t[-1], n_frames)).clip(0, t.size - 1))


def image_plane_animation(results, title: str, n_frames: int = 80) -> FuncAnimation:
    """The target's image point moving towards s_d, one trace per run (a growing tail).

    Parameters
    ----------
    results : sequence of SimulationResult
        Runs of the same scenario; the time base of the first sets the frames.
    """
    results = list(results)
    res0 = results[0]
    cam = res0.scenario.params.camera
    w, h = cam.resolution
    fig = Figure(figsize=(5.2, 5.2), layout="constrained")
    ax = fig.subplots()
    ax.add_patch(Rectangle((-w / 2, -h / 2), w, h, fill=False, ls="--", color="0.5",
                           label=f"{w}×{h} px image"))
    ax.plot(*res0.scenario.sd_px, "r*", ms=12, label="s_d")
    lines, dots = [], []
    for res in results:
        line, = ax.plot([], [], lw=1.0, label=res.label)
        dot, = ax.plot([], [], "o", color=line.get_color(), ms=5)
        lines.append(line)
        dots.append(dot)
    all_px = np.concatenate([r.s_px for r in results])
    lim = max(w / 2, np.percentile(np.abs(all_px), 99)) * 1.08
    ax.set_xlim(-lim, lim)
    ax.set_ylim(lim, -lim)          # image y points down
    ax.set_aspect("equal")
    ax.set_xlabel("x [px]")
    ax.set_ylabel("y [px] (down)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    stamp = ax.set_title(title)
    idx = frame_indices(res0.t, n_frames)
    _freeze_layout(fig)

    def update(k):
        t_now = res0.t[idx[k]]
        for res, line, dot in zip(results, lines, dots):
            j = np.searchsorted(res.t, t_now, side="right")
            s = res.s_px[:max(j, 1)]
            line.set_data(s[:, 0], s[:, 1])
            dot.set_data([s[-1, 0]], [s[-1, 1]])
        stamp.set_text(f"{title}  t = {t_now:5.2f} s")
        return lines + dots + [stamp]

    return _animation(fig, update, len(idx))


def top_view_animation(res, title: str, n_frames: int = 80) -> FuncAnimation:
    """Top view of a world-frame run: robot path, heading and camera field of view, and the
    target's path (``res.scenario.target`` must be set)."""
    sc = res.scenario
    if sc.target is None:
        raise ValueError(f"scenario {sc.name!r} has no world-frame target; the top view needs "
                         f"one (e.g. ib.world_line_scenario())")
    cam = sc.params.camera
    robot = np.column_stack([res["px"], res["pz"]])
    psi = res["psi"]
    target = np.asarray(sc.target.position(res.t))
    fig = Figure(figsize=(6, 6), layout="constrained")
    ax = fig.subplots()
    ax.plot(robot[:, 0], robot[:, 1], color="0.8", lw=0.8)
    ax.plot(target[:, 0], target[:, 1], color="0.8", lw=0.8, ls="--")
    r_line, = ax.plot([], [], "tab:blue", lw=1.5, label=f"robot ({res.controller})")
    t_line, = ax.plot([], [], "tab:red", lw=1.5, label="target")
    r_dot, = ax.plot([], [], "s", color="tab:blue", ms=7)
    t_dot, = ax.plot([], [], "o", color="tab:red", ms=7)
    fov_line, = ax.plot([], [], color="tab:blue", lw=0.8, alpha=0.6, label="camera field of view")
    pts = np.vstack([robot, target])
    lo, hi = pts.min(0), pts.max(0)
    pad = 0.15 * max(hi - lo) + 0.5
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("world x [m]")
    ax.set_ylabel("world z [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    stamp = ax.set_title(title)
    half = np.arctan(cam.half_extent / cam.focal_length)   # half-angle of the image
    reach = 1.2 * np.max(np.linalg.norm(target - robot, axis=1))
    idx = frame_indices(res.t, n_frames)
    _freeze_layout(fig)

    def update(k):
        j = idx[k]
        r_line.set_data(robot[:j + 1, 0], robot[:j + 1, 1])
        t_line.set_data(target[:j + 1, 0], target[:j + 1, 1])
        r_dot.set_data([robot[j, 0]], [robot[j, 1]])
        t_dot.set_data([target[j, 0]], [target[j, 1]])
        xc, zc = camera_axes(psi[j])
        left = robot[j] + reach * (np.cos(half) * zc - np.sin(half) * xc)
        right = robot[j] + reach * (np.cos(half) * zc + np.sin(half) * xc)
        fov_line.set_data([left[0], robot[j, 0], right[0]], [left[1], robot[j, 1], right[1]])
        stamp.set_text(f"{title}  t = {res.t[j]:5.2f} s")
        return [r_line, t_line, r_dot, t_dot, fov_line, stamp]

    return _animation(fig, update, len(idx))
