"""The camera's frame, rendered from the true target point (numpy + OpenCV, one core).

A frame is formed in electrons, in float32, then read out as 8-bit digital numbers
(255 DN = the full well, rounded and saturated): the background (plain, or a static
seeded texture with distractor discs), the target sphere drawn exactly (the section of its
tangent cone by the image plane, through the lens distortion) and anti-aliased by
supersampling its region of interest only, blurred along its image path during the
exposure, the dark occluder bar, then the shot and read noise (one Gaussian draw per
pixel, ``cv2.randn``). docs/vision.md gives the model and its units.
"""
from __future__ import annotations

import math

import numpy as np

from ..params import CameraParams
from .geometry import distort, sphere_image, undistort
from .options import RenderOptions

__all__ = ["Renderer", "frame_seed", "blur_kernel", "occluder_columns"]


def frame_seed(seed: int, k: int) -> int:
    """The 31-bit seed of frame ``k``'s noise, a hash of ``(seed, k)`` only
    (:class:`numpy.random.SeedSequence`)."""
    state = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(k) & 0xFFFFFFFF])
    return int(state.generate_state(1)[0] & 0x7FFFFFFF)


def blur_kernel(v_px) -> tuple[np.ndarray, int]:
    """The normalised kernel (float32, odd square) of a uniform motion along the segment
    ``[-v/2, v/2]`` [px] (``v = s_dot·T``), and its half size: midpoint samples every
    quarter pixel splatted bilinearly, so its centroid is exactly the centre."""
    vx, vy = float(v_px[0]), float(v_px[1])
    length = math.hypot(vx, vy)
    half = int(math.ceil(0.5 * length)) + 1
    size = 2 * half + 1
    kern = np.zeros((size, size), dtype=np.float64)
    n = max(2, int(math.ceil(4.0 * length)))
    f = (np.arange(n) + 0.5) / n - 0.5
    px, py = half + f * vx, half + f * vy
    j0, i0 = np.floor(px).astype(int), np.floor(py).astype(int)
    fx, fy = px - j0, py - i0
    np.add.at(kern, (i0, j0), (1 - fx) * (1 - fy))
    np.add.at(kern, (i0, j0 + 1), fx * (1 - fy))
    np.add.at(kern, (i0 + 1, j0), (1 - fx) * fy)
    np.add.at(kern, (i0 + 1, j0 + 1), fx * fy)
    return (kern / kern.sum()).astype(np.float32), half


def occluder_columns(width_px: float, period_s: float, t: float, n_cols: int):
    """Coverage (float32, per column) of the sweeping bar at time ``t`` [s] and the first
    column it covers, or ``None`` when it is outside the image. The bar's centre moves
    from ``-(W + w)/2`` to ``(W + w)/2`` [px] every ``period_s``, entering at ``t = 0``."""
    if width_px <= 0.0:
        return None
    phase = (t / period_s) % 1.0
    xc = -0.5 * (n_cols + width_px) + (n_cols + width_px) * phase
    lo, hi = xc - 0.5 * width_px, xc + 0.5 * width_px
    c0 = 0.5 * (n_cols - 1)
    j0 = max(0, int(math.floor(lo + c0 + 0.5)))
    j1 = min(n_cols - 1, int(math.ceil(hi + c0 - 0.5)))
    if j1 < j0:
        return None
    x = np.arange(j0, j1 + 1) - c0
    cover = np.clip(np.minimum(x + 0.5, hi) - np.maximum(x - 0.5, lo), 0.0, 1.0)
    return cover.astype(np.float32), j0


class Renderer:
    """Renders what the camera captures (docs/vision.md).

    Parameters
    ----------
    camera : CameraParams
        λ, the pixel pitch and the resolution ``(W, H)``.
    options : RenderOptions
        Target, exposure, noise, light, occluder, clutter, distortion, seed.

    Notes
    -----
    Frames are ``uint8`` arrays ``(H, W)`` [DN], 255 DN = ``full_well_e``. The returned
    array is a buffer the renderer reuses: copy it to keep a frame past the next call.
    """

    def __init__(self, camera: CameraParams, options: RenderOptions = RenderOptions()):
        import cv2

        self._cv2 = cv2
        self.camera = camera
        self.options = options
        self.lam_px = float(camera.focal_length_px)
        self.width, self.height = camera.resolution
        W, H = self.width, self.height
        o = options
        gain = o.full_well_e * o.light                      # electrons at level 1
        self._target_e = np.float32(gain * o.target_level)
        self._bg_e = self._background(o, gain)              # (H, W) float32, static
        self._read_var = np.float32(o.read_noise_e ** 2)
        self._bg_std = None
        if o.noisy:
            var = self._bg_e.copy() if o.shot_noise else np.zeros_like(self._bg_e)
            self._bg_std = np.sqrt(var + self._read_var).astype(np.float32)
        self._frame = np.empty((H, W), dtype=np.float32)
        self._noise = np.empty((H, W), dtype=np.float32)
        self._out = np.empty((H, W), dtype=np.uint8)
        self._scale = 255.0 / o.full_well_e
        self.last_roi = None
        """``(i0, i1, j0, j1)`` of the target's region in the last frame (rows, columns,
        half-open), or ``None`` when the target was outside the image."""

    # ------------------------------------------------------------------ background
    def _background(self, o: RenderOptions, gain: float) -> np.ndarray:
        cv2 = self._cv2
        W, H = self.width, self.height
        bg = np.full((H, W), o.background_level, dtype=np.float32)
        if o.clutter_blobs > 0:
            rng = np.random.default_rng(np.random.SeedSequence([int(o.seed) & 0xFFFFFFFF,
                                                                 0xC1077E]))
            coarse = rng.standard_normal((H // 16 + 2, W // 16 + 2)).astype(np.float32)
            tex = cv2.resize(coarse, (W, H), interpolation=cv2.INTER_CUBIC)
            tex *= o.texture_amplitude / max(float(tex.std()), 1e-6)
            bg = np.clip(bg * (1.0 + tex), 0.0, 1.0).astype(np.float32)
            c0 = np.array([0.5 * (W - 1), 0.5 * (H - 1)])
            for _ in range(o.clutter_blobs):
                centre = rng.uniform([0, 0], [W - 1, H - 1]) - c0
                radius = rng.uniform(2.0, 12.0)
                level = o.target_level * rng.uniform(0.8, 1.0)
                self._disc(bg, centre, radius, level, o.supersample)
        return bg * np.float32(gain)

    def _disc(self, img, centre, radius, level, ss):
        """Draw an anti-aliased disc of ``level`` on ``img`` (in place)."""
        W, H = self.width, self.height
        j0 = max(0, int(math.floor(centre[0] - radius + 0.5 * (W - 1))) - 1)
        j1 = min(W, int(math.ceil(centre[0] + radius + 0.5 * (W - 1))) + 2)
        i0 = max(0, int(math.floor(centre[1] - radius + 0.5 * (H - 1))) - 1)
        i1 = min(H, int(math.ceil(centre[1] + radius + 0.5 * (H - 1))) + 2)
        if j1 <= j0 or i1 <= i0:
            return
        sub = (np.arange(ss) + 0.5) / ss - 0.5
        xs = (np.arange(j0, j1)[:, None] + sub[None, :]).ravel() - 0.5 * (W - 1)
        ys = (np.arange(i0, i1)[:, None] + sub[None, :]).ravel() - 0.5 * (H - 1)
        inside = ((xs[None, :] - centre[0]) ** 2 + (ys[:, None] - centre[1]) ** 2
                  <= radius * radius).astype(np.float32)
        cover = inside.reshape(i1 - i0, ss, j1 - j0, ss).mean(axis=(1, 3))
        roi = img[i0:i1, j0:j1]
        roi += (np.float32(level) - roi) * cover

    # ------------------------------------------------------------------ target
    def target_coverage(self, s_px, Z: float, blur_px=(0.0, 0.0)):
        """The target's coverage (float32, in [0, 1]) of each pixel of its region of
        interest, and the region ``(i0, i1, j0, j1)`` (may extend past the image):
        the sphere whose centre projects to ``s_px`` [px] at depth ``Z`` [m], through the
        distortion, supersampled, then blurred along ``blur_px`` [px] (the image path
        during the exposure, centred on ``s_px``)."""
        cv2 = self._cv2
        o = self.options
        lam = self.lam_px
        W, H = self.width, self.height
        R = o.target_radius_m
        s = np.asarray(s_px, dtype=float)
        ell = sphere_image(s, Z, R, lam)
        k1 = o.distortion_k1
        reach = float(np.hypot(*ell["centre"])) + ell["a"] + 1.0
        mag = 1.0 + 3.0 * abs(k1) * (reach / lam) ** 2
        cd = distort(ell["centre"], k1, lam)
        half = ell["a"] * mag + 1.5
        blur = distort(s + 0.5 * np.asarray(blur_px, float), k1, lam) - \
            distort(s - 0.5 * np.asarray(blur_px, float), k1, lam)
        kern = None
        if math.hypot(*blur) > 0.05:
            kern, kh = blur_kernel(blur)
            half += kh
        c0x, c0y = 0.5 * (W - 1), 0.5 * (H - 1)
        j0 = int(math.floor(cd[0] + c0x - half))
        j1 = int(math.ceil(cd[0] + c0x + half)) + 1
        i0 = int(math.floor(cd[1] + c0y - half))
        i1 = int(math.ceil(cd[1] + c0y + half)) + 1
        ss = o.supersample
        sub = (np.arange(ss) + 0.5) / ss - 0.5
        xs = (np.arange(j0, j1)[:, None] + sub[None, :]).ravel() - c0x
        ys = (np.arange(i0, i1)[:, None] + sub[None, :]).ravel() - c0y
        if k1 != 0.0:
            grid = np.stack(np.broadcast_arrays(xs[None, :], ys[:, None]), axis=-1)
            und = undistort(grid, k1, lam)
            xu, yu = und[..., 0], und[..., 1]
        else:
            xu, yu = xs[None, :], ys[:, None]
        # the ray (x, y, λ) is inside the sphere's tangent cone: (r·ĉ)² >= cos²α |r|², r·ĉ > 0
        c = np.array([s[0], s[1], lam])
        dist = Z * np.linalg.norm(c) / lam
        c /= np.linalg.norm(c)
        cos2 = 1.0 - (R / dist) ** 2
        dot = xu * c[0] + yu * c[1] + lam * c[2]
        inside = (dot * dot >= cos2 * (xu * xu + yu * yu + lam * lam)) & (dot > 0.0)
        fine = inside.astype(np.float32)
        cover = cv2.resize(fine, (j1 - j0, i1 - i0), interpolation=cv2.INTER_AREA) \
            if ss > 1 else fine
        if kern is not None:
            cover = cv2.filter2D(cover, cv2.CV_32F, kern, borderType=cv2.BORDER_CONSTANT)
        return cover, (i0, i1, j0, j1)

    # ------------------------------------------------------------------ frame
    def _noise_of(self, e, i0, i1, j0, j1):
        """The noise [e-] of the signal ``e`` on rows i0:i1, columns j0:j1: this frame's
        unit normal draws there times ``sqrt(shot variance + read variance)``."""
        var = e if self.options.shot_noise else 0.0
        return self._noise[i0:i1, j0:j1] * np.sqrt(var + self._read_var)

    def render(self, s_px, Z: float, s_dot_px=(0.0, 0.0), Z_dot: float = 0.0,
               t: float = 0.0, k: int = 0) -> np.ndarray:
        """The frame the camera captures at time ``t`` [s] (frame index ``k``).

        Parameters
        ----------
        s_px : (float, float)
            Image point of the target (the sphere's centre), undistorted, at the end of the
            exposure [px].
        Z : float
            Its depth at the end of the exposure [m] (> the target radius).
        s_dot_px : (float, float)
            Image velocity during the exposure [px/s]: the target is blurred along
            ``s - s_dot·[T, 0]``, so its centroid is ``s - s_dot·T/2``.
        Z_dot : float
            Depth rate [m/s]: the sphere is drawn at the mid-exposure depth
            ``Z - Z_dot·T/2``.
        t : float
            Time at the end of the exposure [s] (the occluder's position).
        k : int
            Frame index: the noise of frame k depends on ``(seed, k)`` only.

        Returns
        -------
        ndarray of uint8, (H, W)
            The frame [DN]; a reused buffer (copy it to keep it).
        """
        cv2 = self._cv2
        o = self.options
        T = o.exposure_s
        s = np.asarray(s_px, dtype=float)
        v = np.asarray(s_dot_px, dtype=float)
        Z_mid = float(Z) - float(Z_dot) * 0.5 * T
        if not Z_mid > o.target_radius_m:
            raise ValueError(f"depth Z = {Z!r} m (mid-exposure {Z_mid!r} m) must exceed the "
                             f"target radius {o.target_radius_m} m")
        s_mid = s - 0.5 * T * v
        frame = self._frame
        noisy = self._bg_std is not None
        if noisy:                       # frame = background + its noise, in two passes
            noise = self._noise
            cv2.setRNGSeed(frame_seed(o.seed, k))
            cv2.randn(noise, 0.0, 1.0)
            cv2.multiply(noise, self._bg_std, dst=frame)
            cv2.add(frame, self._bg_e, dst=frame)
        else:
            np.copyto(frame, self._bg_e)
        cover, (i0, i1, j0, j1) = self.target_coverage(s_mid, Z_mid, T * v)
        a0, a1 = max(i0, 0), min(i1, self.height)
        b0, b1 = max(j0, 0), min(j1, self.width)
        self.last_roi = None
        if a1 > a0 and b1 > b0:
            self.last_roi = (a0, a1, b0, b1)
            cov = cover[a0 - i0:a1 - i0, b0 - j0:b1 - j0]
            bg = self._bg_e[a0:a1, b0:b1]
            e = bg + (self._target_e - bg) * cov
            frame[a0:a1, b0:b1] = e + self._noise_of(e, a0, a1, b0, b1) if noisy else e
        bar = occluder_columns(o.occluder_width_px, o.occluder_period_s, t, self.width)
        if bar is not None:
            cover_bar, jb = bar
            b0, b1 = jb, jb + cover_bar.size
            if noisy:                   # the signal under the bar, with its own noise
                e = self._bg_e[:, b0:b1] * (1.0 - cover_bar[None, :])
                if self.last_roi is not None:
                    a0, a1, c0, c1 = self.last_roi
                    lo, hi = max(b0, c0), min(b1, c1)
                    if hi > lo:
                        bg = self._bg_e[a0:a1, lo:hi]
                        cov = cover[a0 - i0:a1 - i0, lo - j0:hi - j0]
                        e[a0:a1, lo - b0:hi - b0] = (bg + (self._target_e - bg) * cov) * \
                            (1.0 - cover_bar[None, lo - b0:hi - b0])
                frame[:, b0:b1] = e + self._noise_of(e, 0, self.height, b0, b1)
            else:
                frame[:, b0:b1] *= 1.0 - cover_bar[None, :]
        if noisy:
            cv2.threshold(frame, 0.0, 0.0, cv2.THRESH_TOZERO, dst=frame)
        cv2.convertScaleAbs(frame, dst=self._out, alpha=self._scale)
        return self._out
