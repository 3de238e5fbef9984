"""Options of the rendered camera and of the target detector (no OpenCV here).

Every field is a scalar (a TOML table maps onto each dataclass field by field) and every
option of :class:`RenderOptions` is off by default: the default renderer draws the
noise-free, unblurred, undistorted target on a plain background. Pixels are used where a
camera uses them (``_px`` in the name), electrons for the sensor (``_e``), seconds for
time (``_s``), metres for the target (``_m``); levels are fractions of the full well.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..validation import nonnegative_number, positive_number, real_number

__all__ = ["RenderOptions", "DetectorOptions", "LOST_REASONS"]

LOST_REASONS = ("no blob", "too small", "at the border", "occluded", "outside the gate",
                "above the horizon")
"""The values :attr:`Detection.reason` takes when the target is lost (``""`` when found)."""


def _in_range(owner, name, value, lo, hi, lo_open=False, hi_open=False) -> float:
    v = real_number(owner, name, value)
    ok = (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    if not ok:
        lb, rb = ("(" if lo_open else "["), (")" if hi_open else "]")
        raise ValueError(f"{owner}.{name} = {v!r} must be in {lb}{lo}, {hi}{rb}")
    return v


def _integer(owner, name, value, lo=None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{owner}.{name} = {value!r} must be an integer")
    if lo is not None and value < lo:
        raise ValueError(f"{owner}.{name} = {value!r} must be an integer >= {lo}")
    return int(value)


def _flag(owner, name, value) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{owner}.{name} = {value!r} must be True or False")
    return bool(value)


@dataclass(frozen=True)
class RenderOptions:
    """How :class:`~ibvt_ctrl.vision.render.Renderer` forms a frame (docs/vision.md).

    Parameters
    ----------
    target_radius_m : float
        Radius of the target, a bright sphere centred on the target point [m] (> 0).
    exposure_s : float
        Exposure time [s] (>= 0): the frame integrates ``[t - exposure_s, t]``, so a moving
        target is blurred along its image path and its centroid lags the end-of-exposure
        point by ``s_dot·exposure_s/2``. 0: no blur.
    shot_noise : bool
        Photon noise, drawn as a Gaussian of variance equal to the signal [e-].
    full_well_e : float
        Electrons at full brightness (> 0); 255 DN. Sets the shot-noise level.
    read_noise_e : float
        Standard deviation of the Gaussian read noise [e-] (>= 0); 0: none.
    light : float
        Scene illumination factor in (0, 1]: every signal (target and background) is
        scaled by it, the gain is not (low light: a darker, noisier image).
    occluder_width_px : float
        Width of a dark vertical bar that sweeps across the image from left to right [px]
        (>= 0); 0: none.
    occluder_period_s : float
        Time for the bar to cross the image once [s] (> 0); it enters at ``t = 0``.
    clutter_blobs : int
        Number of bright distractor discs on a textured background (>= 0); 0: a plain
        background. The background and the discs are static and depend on ``seed`` only.
    distortion_k1 : float
        Radial distortion ``x_d = x_u (1 + k1 r²)``, ``r = |x_u|/λ`` (normalised), in
        [-0.5, 0.5] (monotonic over the image).
    seed : int
        Seed of every random part: frame k's noise depends on ``(seed, k)`` only.
    target_level : float
        Brightness of the target as a fraction of the full well at ``light = 1``, in
        (``background_level``, 1].
    background_level : float
        Brightness of the plain background, fraction of the full well, in [0, 1).
    supersample : int
        Sub-samples per pixel and axis in the target's region of interest (anti-aliasing),
        in [1, 16].
    texture_amplitude : float
        Relative amplitude (standard deviation) of the clutter background texture, in
        [0, 1].
    """

    target_radius_m: float = 0.02
    exposure_s: float = 0.0
    shot_noise: bool = False
    full_well_e: float = 4000.0
    read_noise_e: float = 0.0
    light: float = 1.0
    occluder_width_px: float = 0.0
    occluder_period_s: float = 4.0
    clutter_blobs: int = 0
    distortion_k1: float = 0.0
    seed: int = 0
    target_level: float = 0.9
    background_level: float = 0.1
    supersample: int = 4
    texture_amplitude: float = 0.3

    def __post_init__(self):
        o = "RenderOptions"
        s = object.__setattr__
        s(self, "target_radius_m", positive_number(o, "target_radius_m", self.target_radius_m))
        s(self, "exposure_s", nonnegative_number(o, "exposure_s", self.exposure_s))
        s(self, "shot_noise", _flag(o, "shot_noise", self.shot_noise))
        s(self, "full_well_e", positive_number(o, "full_well_e", self.full_well_e))
        s(self, "read_noise_e", nonnegative_number(o, "read_noise_e", self.read_noise_e))
        s(self, "light", _in_range(o, "light", self.light, 0.0, 1.0, lo_open=True))
        s(self, "occluder_width_px",
          nonnegative_number(o, "occluder_width_px", self.occluder_width_px))
        s(self, "occluder_period_s",
          positive_number(o, "occluder_period_s", self.occluder_period_s))
        s(self, "clutter_blobs", _integer(o, "clutter_blobs", self.clutter_blobs, lo=0))
        s(self, "distortion_k1", _in_range(o, "distortion_k1", self.distortion_k1, -0.5, 0.5))
        s(self, "seed", _integer(o, "seed", self.seed))
        s(self, "background_level",
          _in_range(o, "background_level", self.background_level, 0.0, 1.0, hi_open=True))
        s(self, "target_level", _in_range(o, "target_level", self.target_level,
                                          self.background_level, 1.0, lo_open=True))
        s(self, "supersample", _integer(o, "supersample", self.supersample, lo=1))
        if self.supersample > 16:
            raise ValueError(f"{o}.supersample = {self.supersample!r} must be in [1, 16]")
        s(self, "texture_amplitude",
          _in_range(o, "texture_amplitude", self.texture_amplitude, 0.0, 1.0))

    @property
    def noisy(self) -> bool:
        """True when a frame carries random noise (shot or read noise)."""
        return self.shot_noise or self.read_noise_e > 0.0


@dataclass(frozen=True)
class DetectorOptions:
    """How :class:`~ibvt_ctrl.vision.detect.Detector` finds the target (docs/vision.md).

    Parameters
    ----------
    min_visible_fraction : float
        Below this detected / expected area the target is lost (``"occluded"``) rather
        than reported with a biased point, in [0, 1].
    threshold : float
        The binarisation level as a fraction of the way from the background (the image's
        median) to the brightest pixel, in (0, 1).
    noise_sigmas : float
        The threshold is at least this many background noise standard deviations
        (estimated from the histogram) above the background (>= 0).
    min_contrast_dn : float
        Brightest pixel minus background below this [DN]: ``"no blob"`` (> 0).
    min_area_px : float
        A component smaller than this [px²] is noise, not the target (>= 1).
    gate_px : float
        With a prior point, the target is the component nearest to it within this radius
        [px] (> 0); none within it: ``"outside the gate"``.
    border_px : int
        A component within this many pixels of the image edge is ``"at the border"``
        (>= 0): partly outside the image, its centroid is biased.
    grow_px : int
        The moments are taken over the component grown by this many pixels (the
        anti-aliased edge below the threshold), other components excluded (>= 0).
    sphere_correction : bool
        Map the centroid of the sphere's image (an ellipse, centred slightly outward of
        the image of the sphere's centre) to the image of the centre, using the known
        radius and the depth of the row.
    """

    min_visible_fraction: float = 0.6
    threshold: float = 0.5
    noise_sigmas: float = 5.0
    min_contrast_dn: float = 10.0
    min_area_px: float = 3.0
    gate_px: float = 40.0
    border_px: int = 1
    grow_px: int = 1
    sphere_correction: bool = True

    def __post_init__(self):
        o = "DetectorOptions"
        s = object.__setattr__
        s(self, "min_visible_fraction",
          _in_range(o, "min_visible_fraction", self.min_visible_fraction, 0.0, 1.0))
        s(self, "threshold", _in_range(o, "threshold", self.threshold, 0.0, 1.0,
                                       lo_open=True, hi_open=True))
        s(self, "noise_sigmas", nonnegative_number(o, "noise_sigmas", self.noise_sigmas))
        s(self, "min_contrast_dn", positive_number(o, "min_contrast_dn", self.min_contrast_dn))
        s(self, "min_area_px", _in_range(o, "min_area_px", self.min_area_px, 1.0, math.inf,
                                         hi_open=True))
        s(self, "gate_px", positive_number(o, "gate_px", self.gate_px))
        s(self, "border_px", _integer(o, "border_px", self.border_px, lo=0))
        s(self, "grow_px", _integer(o, "grow_px", self.grow_px, lo=0))
        s(self, "sphere_correction", _flag(o, "sphere_correction", self.sphere_correction))
