"""The target detector: threshold, connected components, intensity-weighted moments.

From an 8-bit frame: the background level (the median) and its noise (half the 16–84 %
spread) from the histogram of a 1/16 subsample; a threshold between the background and the brightest pixel;
the connected components of the pixels above it (OpenCV, on the bounding box of those
pixels only); the target's component (the largest, or the nearest to the prior point
within a gate); its intensity-weighted centroid over the component grown by a pixel (the
anti-aliased edge); then undistortion and the sphere correction (the ellipse centre to the
image of the sphere's centre). The target is lost, with a reason, rather than reported
with a biased point: no blob, too small, at the border, occluded (its area below
``min_visible_fraction`` of the area expected at the depth of its row). docs/vision.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import CameraParams, depth_of_row
from ..validation import positive_number
from .geometry import (
    distort,
    distortion_area_factor,
    sphere_centre_from_centroid,
    sphere_image,
    undistort,
)
from .options import DetectorOptions, _in_range

__all__ = ["Detection", "Detector"]

_NAN2 = (math.nan, math.nan)


@dataclass(frozen=True)
class Detection:
    """One frame's detection.

    Attributes
    ----------
    found : bool
    point_px : (float, float)
        The target's image point [px], undistorted; ``(nan, nan)`` when not found.
    area_px : float
        Pixels of the target's component above the threshold [px²] (0 with no component).
    visible_fraction : float
        ``area_px`` / the area expected for the target at the depth of its row (nan when
        there is no component or its row is not below the horizon).
    reason : str
        ``""`` when found, else one of :data:`~ibvt_ctrl.vision.options.LOST_REASONS`.
    """

    found: bool
    point_px: tuple[float, float]
    area_px: float
    visible_fraction: float
    reason: str


def _lost(reason: str, area: float = 0.0, fraction: float = math.nan) -> Detection:
    return Detection(False, _NAN2, float(area), float(fraction), reason)


class Detector:
    """Finds the target in a frame (docs/vision.md).

    Parameters
    ----------
    camera : CameraParams
    options : DetectorOptions
    target_radius_m : float
        The target sphere's radius [m] (for the expected area and the sphere correction).
    distortion_k1 : float
        The lens's radial distortion (a calibrated camera: the renderer's ``k1``).
    """

    def __init__(self, camera: CameraParams, options: DetectorOptions = DetectorOptions(),
                 target_radius_m: float = 0.02, distortion_k1: float = 0.0):
        import cv2

        self._cv2 = cv2
        self.camera = camera
        self.options = options
        self.target_radius_m = positive_number("Detector", "target_radius_m", target_radius_m)
        self.distortion_k1 = _in_range("Detector", "distortion_k1", distortion_k1, -0.5, 0.5)
        self.lam_px = float(camera.focal_length_px)
        self.width, self.height = camera.resolution
        self._grow = cv2.getStructuringElement(
            cv2.MORPH_RECT, (2 * options.grow_px + 1, 2 * options.grow_px + 1))

    def _levels(self, img):
        """Background (median) [DN], its noise std [DN] and the brightest pixel [DN]. The
        histogram is taken on every 4th row and column (1/16 of the pixels: the target
        is a small part of the frame, and a full 512×512 histogram costs 0.6 ms)."""
        cv2 = self._cv2
        sub = np.ascontiguousarray(img[::4, ::4])
        hist = cv2.calcHist([sub], [0], None, [256], [0, 256]).ravel()
        cdf = np.cumsum(hist) / hist.sum()
        q16, med, q84 = np.searchsorted(cdf, (0.16, 0.5, 0.84))
        return float(med), 0.5 * float(q84 - q16), float(cv2.minMaxLoc(img)[1])

    def expected_area(self, point_px) -> float:
        """Area [px²] of the whole target in the (distorted) image when its undistorted
        image point is ``point_px`` (depth from the row, ``Z = λh/y``); nan above the
        horizon."""
        p = np.asarray(point_px, dtype=float)
        if not p[1] > 0.0:
            return math.nan
        Z = float(depth_of_row(p[1], self.lam_px, self.camera.height))
        try:
            area = sphere_image(p, Z, self.target_radius_m, self.lam_px)["area"]
        except ValueError:
            return math.nan
        return area * distortion_area_factor(p, self.distortion_k1, self.lam_px)

    def detect(self, image, prior_px=None) -> Detection:
        """The target's sub-pixel image point [px] (undistorted), or lost.

        Parameters
        ----------
        image : ndarray of uint8, (H, W)
            A frame [DN] (:meth:`Renderer.render`).
        prior_px : (float, float) or None
            The last detection [px] (undistorted): the target is then the component
            nearest to it within ``gate_px`` (among distractors). None: the largest.
        """
        cv2 = self._cv2
        o = self.options
        img = np.asarray(image)
        if img.dtype != np.uint8 or img.shape != (self.height, self.width):
            raise ValueError(f"image must be uint8 of shape {(self.height, self.width)}, got "
                             f"{img.dtype} {img.shape}")
        bg, sigma, peak = self._levels(img)
        if peak - bg < max(o.min_contrast_dn, o.noise_sigmas * sigma):
            return _lost("no blob")
        thr = max(bg + o.threshold * (peak - bg), bg + o.noise_sigmas * sigma)
        _, binary = cv2.threshold(img, thr, 255, cv2.THRESH_BINARY)
        bx, by, bw, bh = cv2.boundingRect(binary)       # the foreground's bounding box
        x0, y0 = max(bx - 1, 0), max(by - 1, 0)
        x1, y1 = min(bx + bw + 1, self.width), min(by + bh + 1, self.height)
        n, labels, stats, cents = cv2.connectedComponentsWithStats(
            binary[y0:y1, x0:x1], connectivity=8, ltype=cv2.CV_32S)
        areas = stats[1:, cv2.CC_STAT_AREA].astype(float)
        big = np.flatnonzero(areas >= o.min_area_px) + 1
        if big.size == 0:
            return _lost("too small", areas.max() if areas.size else 0.0)
        c0 = np.array([0.5 * (self.width - 1), 0.5 * (self.height - 1)])
        if prior_px is None:
            label = int(big[np.argmax(areas[big - 1])])
        else:
            prior_d = distort(np.asarray(prior_px, float), self.distortion_k1, self.lam_px)
            pos = cents[big] + np.array([x0, y0]) - c0
            dist = np.hypot(*(pos - prior_d).T)
            if dist.min() > o.gate_px:
                return _lost("outside the gate")
            label = int(big[np.argmin(dist)])
        left, top, w, h, area = (int(v) for v in stats[label])
        left, top = left + x0, top + y0
        b = o.border_px
        if left < b or top < b or left + w > self.width - b or top + h > self.height - b:
            return _lost("at the border", area)
        # intensity-weighted moments over the component grown by grow_px
        g = o.grow_px
        r0, r1 = max(top - g, 0), min(top + h + g, self.height)
        q0, q1 = max(left - g, 0), min(left + w + g, self.width)
        lab = labels[r0 - y0:r1 - y0, q0 - x0:q1 - x0]
        mask = (lab == label).astype(np.uint8)
        if g > 0:
            mask = cv2.dilate(mask, self._grow)
            mask[(lab != label) & (lab != 0)] = 0
        weights = img[r0:r1, q0:q1].astype(np.float32) - np.float32(bg)
        weights[(mask == 0) | (weights < 0)] = 0.0
        m = cv2.moments(weights, binaryImage=False)
        if m["m00"] <= 0.0:
            return _lost("no blob", area)
        c_d = np.array([m["m10"] / m["m00"] + q0, m["m01"] / m["m00"] + r0]) - c0
        c_u = undistort(c_d, self.distortion_k1, self.lam_px)
        if not c_u[1] > 0.0:
            return _lost("above the horizon", area)
        point = c_u
        if o.sphere_correction:
            point = sphere_centre_from_centroid(c_u, self.target_radius_m, self.lam_px,
                                                self.camera.height)
        fraction = area / self.expected_area(point)
        if not fraction >= o.min_visible_fraction:
            return _lost("occluded", area, fraction)
        return Detection(True, (float(point[0]), float(point[1])), float(area),
                         float(fraction), "")
