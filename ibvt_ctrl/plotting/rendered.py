"""Figures of the rendered-camera study: the detector's errors, and what the robot sees."""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import NullLocator

from .animation import _animation, _freeze_layout

__all__ = ["detector_error_figure", "camera_view_animation"]


def detector_error_figure(depth: dict, speed: dict, light: dict, exposure_s: float,
                          synthetic_px=(0.5, 2.0),
                          title: str = "Detector error on dedicated sweeps") -> Figure:
    """The detector's error against depth, image speed and light: bias and standard
    deviation per axis (speed: the error along the motion and ``|ṡ|·T/2``), next to the
    synthetic noise levels of the ``eso-vs-kalman`` study (``synthetic_px``).

    Parameters
    ----------
    depth, speed, light : dict
        :func:`~ibvt_ctrl.analysis.detector_errors.depth_sweep`, ``speed_sweep`` and
        ``light_sweep`` results.
    exposure_s : float
        The speed sweep's exposure time [s].
    """
    fig = Figure(figsize=(13, 4.4), layout="constrained")
    axes = fig.subplots(1, 3)
    for ax, data, key, xlabel, logx in (
            (axes[0], depth, "depth", "depth Z [m]", True),
            (axes[2], light, "light", "light level (1 = full)", True)):
        x = data[key]
        std = np.array([s["std"] for s in data["stats"]])
        q99 = np.array([s["quantiles"][0.99] for s in data["stats"]])
        ax.plot(x, std[:, 0], "o-", label="std, x")
        ax.plot(x, std[:, 1], "s-", label="std, y")
        ax.plot(x, q99, "^--", color="0.4", label="99 % of |e|")
        for v in synthetic_px:
            ax.axhline(v, color="tab:red", lw=0.8, ls=":")
        ax.text(0.02, synthetic_px[0] * 1.1, "synthetic models (eso-vs-kalman)",
                color="tab:red", fontsize=7, transform=ax.get_yaxis_transform())
        ax.set_xscale("log" if logx else "linear")
        ax.set_xticks(x, [f"{v:g}" for v in x])
        ax.xaxis.set_minor_locator(NullLocator())
        ax.set_yscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("detector error [px]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_title("still target, by depth")
    axes[2].set_title("shot + read noise, by light level")
    ax = axes[1]
    v = speed["speed"]
    lag = []
    for smp in speed["samples"]:
        e, vel = smp["error"], smp["velocity"]
        ok = np.all(np.isfinite(e), axis=1)
        n = np.linalg.norm(vel[ok], axis=1)
        along = np.where(n > 0, np.sum(e[ok] * vel[ok], axis=1) / np.where(n > 0, n, 1.0), 0.0)
        lag.append((np.median(along), np.quantile(along, 0.05), np.quantile(along, 0.95)))
    lag = np.array(lag)
    T = exposure_s
    ax.plot(v, -lag[:, 0], "o-", label="median lag along the motion")
    ax.fill_between(v, -lag[:, 1], -lag[:, 2], alpha=0.2, label="5–95 %")
    ax.plot(v, v * T / 2, "k--", lw=0.8, label=f"|ṡ|·T/2 (T = {1e3 * T:g} ms)")
    ax.set_xlabel("image speed |ṡ| [px/s]")
    ax.set_ylabel("error against the end-of-exposure point [px]")
    ax.set_title("moving target, exposure on: a lag, not noise")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.suptitle(title)
    return fig


def camera_view_animation(images, t, detected_px, true_px, sd_px, title: str,
                          crop_px: int | None = 160):
    """What the robot sees: the rendered frames with the detected point (a lost detection
    marked), the true point and the desired point; a ``crop_px`` square around the
    desired point (None: the whole frame).

    Parameters
    ----------
    images : sequence of ndarray (H, W)
        The frames (uint8 [DN]).
    t : ndarray (n,)
        Their times [s].
    detected_px, true_px : ndarray (n, 2)
        Image points [px] from the principal point, y down (NaN: not detected).
    sd_px : (float, float)
        The desired image point [px].
    """
    images = list(images)
    H, W = images[0].shape
    cx, cy = (W - 1) / 2, (H - 1) / 2
    fig = Figure(figsize=(5.2, 5.4), layout="constrained")
    ax = fig.subplots()
    extent = (-cx - 0.5, W - cx - 0.5, H - cy - 0.5, -cy - 0.5)
    im = ax.imshow(images[0], cmap="gray", vmin=0, vmax=255, extent=extent,
                   interpolation="nearest")
    ax.plot(*sd_px, "r+", ms=14, mew=1.5, label="desired s_d")
    true_dot, = ax.plot([], [], "o", mfc="none", mec="tab:cyan", ms=10, label="true point")
    det_dot, = ax.plot([], [], "x", color="tab:orange", ms=9, mew=2, label="detected")
    if crop_px is not None:
        ax.set_xlim(sd_px[0] - crop_px / 2, sd_px[0] + crop_px / 2)
        ax.set_ylim(sd_px[1] + crop_px / 2, sd_px[1] - crop_px / 2)
    ax.set_xlabel("x [px]")
    ax.set_ylabel("y [px] (down)")
    ax.legend(fontsize=7, loc="upper right")
    stamp = ax.set_title(title)
    fig.colorbar(im, ax=ax, shrink=0.7, label="pixel value [DN]")
    _freeze_layout(fig)

    def update(k):
        im.set_data(images[k])
        true_dot.set_data([true_px[k, 0]], [true_px[k, 1]])
        d = detected_px[k]
        det_dot.set_data([d[0]], [d[1]])
        lost = "" if np.all(np.isfinite(d)) else "  (lost)"
        stamp.set_text(f"{title}  t = {t[k]:5.2f} s{lost}")
        return [im, true_dot, det_dot, stamp]

    return _animation(fig, update, len(images))
