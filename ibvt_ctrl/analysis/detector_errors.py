"""Detector error sweeps: render, detect, compare with the true image point (docs/vision.md).

Each sweep renders frames of the target at random sub-pixel positions (seeded) over one
varied quantity — depth, image speed (exposure on), light level — detects it, and
returns the error samples ``detected − true`` [px] with their statistics
(:func:`error_statistics`): bias and standard deviation per axis, excess kurtosis and a
normality test (``scipy.stats.normaltest``), tail quantiles of the error's magnitude,
the correlation of the error with the image velocity, and the fraction found. Pure
functions: no plotting, no files.
"""
from __future__ import annotations

import numpy as np
from scipy import stats

from ..params import CameraParams
from ..vision import Detector, DetectorOptions, Renderer, RenderOptions

__all__ = ["error_samples", "error_statistics", "depth_sweep", "speed_sweep", "light_sweep"]

TAIL_QUANTILES = (0.5, 0.9, 0.99)


def error_samples(camera: CameraParams, render: RenderOptions, detector: DetectorOptions,
                  points_px, depths_m, velocities_px=None) -> dict:
    """Render and detect one frame per row of ``points_px`` (n, 2) [px] at ``depths_m``
    (n,) [m] moving at ``velocities_px`` (n, 2) [px/s] (default still); frame ``k`` is
    row ``k`` (its noise seeded by ``(render.seed, k)``).

    Returns
    -------
    dict
        ``error`` (n, 2) [px] detected − true (nan where lost), ``found`` (n,) bool,
        ``reason`` (n,) str, ``visible_fraction`` (n,), ``velocity`` (n, 2) [px/s].
    """
    pts = np.asarray(points_px, dtype=float)
    Z = np.broadcast_to(np.asarray(depths_m, dtype=float), pts.shape[:1])
    vel = np.zeros_like(pts) if velocities_px is None else np.asarray(velocities_px, float)
    renderer = Renderer(camera, render)
    det = Detector(camera, detector, target_radius_m=render.target_radius_m,
                   distortion_k1=render.distortion_k1)
    n = pts.shape[0]
    error = np.full((n, 2), np.nan)
    found = np.zeros(n, dtype=bool)
    reason = np.empty(n, dtype=object)
    fraction = np.full(n, np.nan)
    for k in range(n):
        d = det.detect(renderer.render(pts[k], Z[k], vel[k], t=0.0, k=k))
        found[k], reason[k], fraction[k] = d.found, d.reason, d.visible_fraction
        if d.found:
            error[k] = np.subtract(d.point_px, pts[k])
    return {"error": error, "found": found, "reason": reason.astype(str),
            "visible_fraction": fraction, "velocity": vel}


def error_statistics(error, velocity=None) -> dict:
    """Statistics of error samples (n, 2) [px] (rows with nan, lost frames, left out).

    Returns
    -------
    dict
        ``n`` used samples; ``found_fraction``; ``bias`` (2,) and ``std`` (2,) [px];
        ``kurtosis`` (2,) (excess, Fisher: 0 for a Gaussian); ``normal_p`` (2,) p-values of
        D'Agostino–Pearson's test (nan below 20 samples); ``quantiles`` {q: |e| [px]} at
        :data:`TAIL_QUANTILES`; ``max`` [px]; ``velocity_corr`` (2,) Pearson correlation of
        each error axis with the image velocity along it (nan without velocity or when
        either is constant).
    """
    e = np.asarray(error, dtype=float)
    ok = np.all(np.isfinite(e), axis=1)
    x = e[ok]
    n = int(x.shape[0])
    nan2 = np.full(2, np.nan)
    out = {"n": n, "found_fraction": float(ok.mean()) if ok.size else np.nan}
    if n == 0:
        out.update(bias=nan2, std=nan2, kurtosis=nan2, normal_p=nan2,
                   quantiles={q: np.nan for q in TAIL_QUANTILES}, max=np.nan,
                   velocity_corr=nan2)
        return out
    mag = np.hypot(x[:, 0], x[:, 1])
    out["bias"] = x.mean(axis=0)
    out["std"] = x.std(axis=0, ddof=1) if n > 1 else nan2
    out["kurtosis"] = stats.kurtosis(x, axis=0, fisher=True) if n > 3 else nan2
    out["normal_p"] = stats.normaltest(x, axis=0).pvalue if n >= 20 else nan2
    out["quantiles"] = {q: float(np.quantile(mag, q)) for q in TAIL_QUANTILES}
    out["max"] = float(mag.max())
    corr = nan2.copy()
    if velocity is not None:
        v = np.asarray(velocity, dtype=float)[ok]
        for i in range(2):
            if n > 2 and np.ptp(v[:, i]) > 0 and np.ptp(x[:, i]) > 0:
                corr[i] = stats.pearsonr(v[:, i], x[:, i]).statistic
    out["velocity_corr"] = corr
    return out


def _random_points(rng, depths, x_half_px, lam_px, h_m):
    """Sub-pixel points at the rows of ``depths`` (jittered by a pixel), columns uniform in
    ``±x_half_px``; the depths consistent with the jittered rows."""
    y = lam_px * h_m / depths + rng.uniform(-0.5, 0.5, depths.shape)
    x = rng.uniform(-x_half_px, x_half_px, depths.shape)
    return np.stack([x, y], axis=-1), lam_px * h_m / y


def depth_sweep(depths_m=(0.25, 0.5, 1.0, 2.0, 3.0, 5.0), n: int = 200, seed: int = 0,
                camera: CameraParams = CameraParams(), render: RenderOptions = RenderOptions(),
                detector: DetectorOptions = DetectorOptions(), x_half_px: float = 200.0):
    """Errors at each depth [m] (n frames each, random sub-pixel positions).

    Returns
    -------
    dict
        ``depth`` (m,), ``samples`` [per depth: :func:`error_samples`'s dict] and
        ``stats`` [per depth: :func:`error_statistics`'s dict].
    """
    rng = np.random.default_rng(seed)
    lam = camera.focal_length_px
    out = {"depth": np.asarray(depths_m, float), "samples": [], "stats": []}
    for Z in out["depth"]:
        pts, Zs = _random_points(rng, np.full(n, Z), x_half_px, lam, camera.height)
        s = error_samples(camera, render, detector, pts, Zs)
        out["samples"].append(s)
        out["stats"].append(error_statistics(s["error"]))
    return out


def speed_sweep(speeds_px_s=(0.0, 250.0, 500.0, 1000.0, 2000.0), n: int = 200,
                seed: int = 0, exposure_s: float = 0.005,
                depth_range_m=(1.0, 3.0), camera: CameraParams = CameraParams(),
                render: RenderOptions = RenderOptions(),
                detector: DetectorOptions = DetectorOptions(), x_half_px: float = 200.0):
    """Errors against the end-of-exposure point at each image speed [px/s], exposure on
    (``exposure_s`` replaces ``render.exposure_s``), random directions and depths in
    ``depth_range_m``. The error includes the blur lag ``−s_dot·T/2``; ``velocity_corr``
    measures it.

    Returns
    -------
    dict
        ``speed`` (m,), ``samples``, ``stats`` (per speed, as :func:`depth_sweep`).
    """
    from dataclasses import replace

    rng = np.random.default_rng(seed)
    lam = camera.focal_length_px
    ro = replace(render, exposure_s=exposure_s)
    out = {"speed": np.asarray(speeds_px_s, float), "samples": [], "stats": []}
    for speed in out["speed"]:
        Z = rng.uniform(*depth_range_m, n)
        pts, Zs = _random_points(rng, Z, x_half_px, lam, camera.height)
        ang = rng.uniform(0.0, 2.0 * np.pi, n)
        vel = speed * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        s = error_samples(camera, ro, detector, pts, Zs, vel)
        out["samples"].append(s)
        out["stats"].append(error_statistics(s["error"], vel))
    return out


def light_sweep(lights=(1.0, 0.5, 0.25, 0.1), n: int = 200, seed: int = 0,
                depth_range_m=(1.0, 3.0), camera: CameraParams = CameraParams(),
                render: RenderOptions = RenderOptions(shot_noise=True, read_noise_e=10.0),
                detector: DetectorOptions = DetectorOptions(), x_half_px: float = 200.0):
    """Errors at each light level (``render.light`` replaced; by default with shot and read
    noise on: the noise sweep at full light is ``lights=(1.0,)``), depths uniform in
    ``depth_range_m``.

    Returns
    -------
    dict
        ``light`` (m,), ``samples``, ``stats`` (per light level, as :func:`depth_sweep`).
    """
    from dataclasses import replace

    rng = np.random.default_rng(seed)
    lam = camera.focal_length_px
    out = {"light": np.asarray(lights, float), "samples": [], "stats": []}
    for i, light in enumerate(out["light"]):
        Z = rng.uniform(*depth_range_m, n)
        pts, Zs = _random_points(rng, Z, x_half_px, lam, camera.height)
        ro = replace(render, light=float(light), seed=render.seed + 1000 * i)
        s = error_samples(camera, ro, detector, pts, Zs)
        out["samples"].append(s)
        out["stats"].append(error_statistics(s["error"]))
    return out
