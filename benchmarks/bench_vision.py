"""Benchmark of the rendered camera and the detector (ibvt_ctrl.vision, docs/vision.md).

Per-frame time of each stage at 512 × 512 on one core (OpenCV limited to one thread):
the target's supersampled region of interest, the motion blur, the noise, the clutter
background, the whole render and the detection, by default and with blur + shot noise +
read noise on, at the depths of the robot scenario (1–3 m) and of the paper's stress case
(0.25 m, 5 m). The median over many frames (the target moves by a random sub-pixel step
each frame) is printed as a table. Speed is measured here, never asserted in tests.

Usage::

    python benchmarks/bench_vision.py              # 500 frames per figure
    python benchmarks/bench_vision.py --frames 2000
"""
from __future__ import annotations

import argparse
import time

import numpy as np


def median_ms(fn, frames: int) -> float:
    """Median wall time of ``fn(k)`` over ``frames`` calls [ms] (after 20 warm-up calls)."""
    for k in range(20):
        fn(k)
    times = np.empty(frames)
    for k in range(frames):
        t0 = time.perf_counter()
        fn(k)
        times[k] = time.perf_counter() - t0
    return 1e3 * float(np.median(times))


def stage_times(Z, cam, jitter, v, noisy, frames) -> dict:
    """Median per-frame times [ms] of each stage with the target at depth ``Z`` [m]."""
    from ibvt_ctrl.vision import Detector, Renderer, RenderOptions

    lam = cam.focal_length_px
    args = argparse.Namespace(frames=frames)
    s0 = np.array([40.0, lam * cam.height / Z])

    def point(k, s0=s0):
        return s0 + jitter[k % len(jitter)]

    plain = Renderer(cam)
    full = Renderer(cam, RenderOptions(**noisy))
    clutter = Renderer(cam, RenderOptions(clutter_blobs=20, **noisy))
    det = Detector(cam)
    img_plain = plain.render(point(0), Z).copy()
    img_full = full.render(point(0), Z, v).copy()
    img_clutter = clutter.render(point(0), Z, v).copy()
    t_init = time.perf_counter()
    Renderer(cam, RenderOptions(clutter_blobs=20))
    t_init = 1e3 * (time.perf_counter() - t_init)
    row = {
        "Z [m]": Z,
        "target ROI": median_ms(lambda k: plain.target_coverage(point(k), Z), args.frames),
        "ROI + blur": median_ms(lambda k: plain.target_coverage(point(k), Z, v * 0.005),
                                args.frames),
        "render": median_ms(lambda k: plain.render(point(k), Z, k=k), args.frames),
        "render b+n": median_ms(lambda k: full.render(point(k), Z, v, k=k), args.frames),
        "render b+n+clutter": median_ms(lambda k: clutter.render(point(k), Z, v, k=k),
                                        args.frames),
        "detect": median_ms(lambda k: det.detect(img_plain), args.frames),
        "detect b+n": median_ms(lambda k: det.detect(img_full), args.frames),
        "detect clutter+prior": median_ms(lambda k: det.detect(img_clutter, point(0)),
                                          args.frames),
        "clutter init": t_init,
    }
    row["noise (b+n − render)"] = row["render b+n"] - row["render"] - \
        (row["ROI + blur"] - row["target ROI"])
    row["total b+n"] = row["render b+n"] + row["detect b+n"]
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=500)
    args = ap.parse_args(argv)

    import cv2

    from ibvt_ctrl.params import CameraParams
    cv2.setNumThreads(1)
    cam = CameraParams()
    rng = np.random.default_rng(0)
    jitter = rng.uniform(-0.5, 0.5, (args.frames + 20, 2))
    v = np.array([700.0, 300.0])                      # px/s
    noisy = dict(exposure_s=0.005, shot_noise=True, read_noise_e=10.0)
    rows = []
    for Z in (1.0, 2.0, 3.0, 0.25, 5.0):
        rows.append(stage_times(Z, cam, jitter, v, noisy, args.frames))
    keys = list(rows[0])
    print(f"ibvt_ctrl.vision, 512x512, one core (cv2 {cv2.__version__}), median of "
          f"{args.frames} frames [ms]; b+n = blur (T = 5 ms, 760 px/s) + shot + read noise")
    print(f"{'stage':>22s} | " + " | ".join(f"{r['Z [m]']:>7.2f} m" for r in rows))
    for k in keys[1:]:
        print(f"{k:>22s} | " + " | ".join(f"{r[k]:>9.3f}" for r in rows))


if __name__ == "__main__":
    main()
