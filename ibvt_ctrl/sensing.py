"""Camera realism: what the controller's camera delivers, frame by frame.

The paper's simulation has an ideal camera: the exact image point every 10 ms. A
:class:`CameraConditions` (a scenario option, seeded) describes a real one: pixel noise
(Gaussian or heavy-tailed Student-t) and outliers, pixel quantization, a latency of whole
frames, jittered frame times, randomly dropped frames and occlusion intervals. The pure
functions here draw the frame schedule and corrupt the image points; the sampled engine
applies them. Pixels are the natural unit of a camera, so they are used here, at the edge.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from .vision.options import DetectorOptions, RenderOptions

__all__ = ["NOISE_KINDS", "CameraConditions", "FrameSchedule", "camera_streams",
           "frame_schedule", "measured_image_px", "camera_errors_px", "RENDER_KEYS",
           "DETECTOR_KEYS"]

NOISE_KINDS = ("gaussian", "student-t")

#: The options of a rendered camera that a scenario file sets beside ``rendered = true`` in
#: ``[camera_conditions]``: the fields of :class:`~ibvt_ctrl.vision.options.RenderOptions`
#: (its ``seed`` is the camera's) and of :class:`~ibvt_ctrl.vision.options.DetectorOptions`.
RENDER_KEYS = tuple(f.name for f in fields(RenderOptions) if f.name != "seed")
DETECTOR_KEYS = tuple(f.name for f in fields(DetectorOptions))


@dataclass(frozen=True)
class CameraConditions:
    """A non-ideal camera (defaults: the ideal camera of the paper).

    Parameters
    ----------
    noise_px : float
        Scale of the pixel noise on each coordinate [px]: the standard deviation
        (Gaussian) or the scale of a Student-t with ``noise_dof`` degrees of freedom.
    noise : {"gaussian", "student-t"}
    noise_dof : float
        Degrees of freedom of the Student-t noise (> 2 for a finite variance).
    outlier_prob : float
        Probability that a frame's point is an outlier, offset uniformly in
        ``±outlier_px`` on each coordinate, in [0, 1).
    outlier_px : float
        Half-range of an outlier's offset [px].
    quantize : bool
        Round the measured point to whole pixels (what a blob detector without sub-pixel
        refinement reports).
    latency_frames : int
        The image delivered at frame k was captured at frame k − latency (≥ 0); before
        that the camera delivers the first image.
    latency_s : float
        The latency as a time [s] (≥ 0), for a delay that is not a whole number of frames
        (a 5 ms exposure lags the image by 2.5 ms, a quarter of a 10 ms frame): the image
        delivered at frame k is the point at t_k − latency_s, interpolated linearly between
        the two frames around it. Give it or ``latency_frames``, not both; not with
        rendered frames (a frame is rendered at a frame's state).
    jitter : float
        Frame times ``t_k = k·Ts + jitter·Ts·U(−1, 1)`` (first and last frame exact), as a
        fraction of the period, in [0, 0.45].
    drop_prob : float
        Probability that a frame is lost, in [0, 1).
    occlusions : tuple of (float, float)
        Intervals ``[t_start, t_end)`` [s] during which no image is delivered.
    seed : int
        Seed of this camera's random draws (frame schedule, noise, outliers).
    onset_s : float
        Time [s] from which the impairments apply (>= 0; default 0: from the start):
        before it the camera delivers the exact point on time. Noise, outliers, latency,
        jitter and dropped frames switch on at ``onset_s``; quantization and the occlusion
        intervals (explicit times) are unaffected. Start-up and steady-state robustness
        are then measured apart (the eso-vs-kalman study).
    rendered : bool
        Each frame is rendered from the true state and the target detected in it
        (:mod:`ibvt_ctrl.vision`, docs/vision.md); the detector's point goes to the
        controller and a lost detection is a lost frame. The detector's errors replace the
        synthetic ones: ``noise_px``, ``outlier_prob`` and ``quantize`` must be off. The
        frame schedule (latency, jitter, drops, occlusions) still applies; ``onset_s`` does
        not affect the rendering.
    render : RenderOptions
        How frames are rendered (``rendered``); its ``seed`` is set to ``seed``.
    detector : DetectorOptions
        How the target is detected (``rendered``).
    """

    noise_px: float = 0.0
    noise: str = "gaussian"
    noise_dof: float = 3.0
    outlier_prob: float = 0.0
    outlier_px: float = 20.0
    quantize: bool = False
    latency_frames: int = 0
    latency_s: float = 0.0
    jitter: float = 0.0
    drop_prob: float = 0.0
    occlusions: tuple = ()
    seed: int = 0
    onset_s: float = 0.0
    rendered: bool = False
    render: RenderOptions = field(default_factory=RenderOptions)
    detector: DetectorOptions = field(default_factory=DetectorOptions)

    def __post_init__(self):
        o = "CameraConditions"

        def real(name, lo, hi, lo_open=False, hi_open=False):
            v = getattr(self, name)
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise ValueError(f"{o}.{name} = {getattr(self, name)!r} must be a number") from None
            ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and \
                (v < hi if hi_open else v <= hi)
            if not ok:
                lb, rb = ("(" if lo_open else "["), (")" if hi_open else "]")
                raise ValueError(f"{o}.{name} = {getattr(self, name)!r} must be in {lb}{lo}, {hi}{rb}")
            object.__setattr__(self, name, v)

        real("noise_px", 0.0, math.inf, hi_open=True)
        if self.noise not in NOISE_KINDS:
            raise ValueError(f"{o}.noise = {self.noise!r} must be one of {NOISE_KINDS}")
        real("noise_dof", 0.0, math.inf, lo_open=True, hi_open=True)
        real("outlier_prob", 0.0, 1.0, hi_open=True)
        real("outlier_px", 0.0, math.inf, hi_open=True)
        real("jitter", 0.0, 0.45)
        real("drop_prob", 0.0, 1.0, hi_open=True)
        real("onset_s", 0.0, math.inf, hi_open=True)
        if not isinstance(self.quantize, bool):
            raise ValueError(f"{o}.quantize = {self.quantize!r} must be True or False")
        if not isinstance(self.latency_frames, (int, np.integer)) or isinstance(
                self.latency_frames, bool) or self.latency_frames < 0:
            raise ValueError(f"{o}.latency_frames = {self.latency_frames!r} must be an "
                             f"integer >= 0")
        real("latency_s", 0.0, math.inf, hi_open=True)
        if self.latency_s > 0.0 and self.latency_frames > 0:
            raise ValueError(f"{o}: latency_frames = {self.latency_frames} and latency_s = "
                             f"{self.latency_s!r}: give the latency one way, not both")
        if self.latency_s > 0.0 and self.rendered:
            raise ValueError(f"{o}: latency_s = {self.latency_s!r} with rendered = True: a "
                             f"rendered frame is rendered at a frame's state; give "
                             f"latency_frames")
        if (not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool)
                or self.seed < 0):
            raise ValueError(f"{o}.seed = {self.seed!r} must be an integer >= 0")
        occ = []
        for iv in self.occlusions:
            try:
                a, b = (float(v) for v in iv)
            except (TypeError, ValueError):
                raise ValueError(f"{o}.occlusions entry {iv!r} must be a pair "
                                 f"(t_start, t_end) [s]") from None
            if not (math.isfinite(a) and math.isfinite(b) and 0.0 <= a < b):
                raise ValueError(f"{o}.occlusions entry {iv!r} must have 0 <= t_start < t_end")
            occ.append((a, b))
        object.__setattr__(self, "occlusions", tuple(occ))
        if not isinstance(self.rendered, (bool, np.bool_)):
            raise ValueError(f"{o}.rendered = {self.rendered!r} must be True or False")
        object.__setattr__(self, "rendered", bool(self.rendered))
        if not isinstance(self.render, RenderOptions):
            raise ValueError(f"{o}.render = {self.render!r} must be a RenderOptions")
        if not isinstance(self.detector, DetectorOptions):
            raise ValueError(f"{o}.detector = {self.detector!r} must be a DetectorOptions")
        if self.render.seed != self.seed:         # one seed for the whole camera
            from dataclasses import replace

            object.__setattr__(self, "render", replace(self.render, seed=int(self.seed)))
        if self.rendered:
            synthetic = [f"{name} = {getattr(self, name)!r}" for name, off in
                         (("noise_px", 0.0), ("outlier_prob", 0.0), ("quantize", False))
                         if getattr(self, name) != off]
            if synthetic:
                raise ValueError(f"{o}: rendered = True with {', '.join(synthetic)}: a "
                                 f"rendered camera's errors are its detector's; set "
                                 f"noise_px = 0, outlier_prob = 0 and quantize = False (the "
                                 f"sensor noise is RenderOptions.shot_noise/read_noise_e)")

    @property
    def ideal(self) -> bool:
        """True for the paper's ideal camera (exact points, uniform frames, none lost)."""
        return (self.noise_px == 0.0 and self.outlier_prob == 0.0 and not self.quantize
                and self.latency_frames == 0 and self.latency_s == 0.0 and self.jitter == 0.0
                and self.drop_prob == 0.0
                and not self.occlusions and not self.rendered)

    def delay_frames(self, period: float) -> float:
        """The latency in frames of ``period`` [s] (a fraction for ``latency_s``)."""
        if self.latency_s > 0.0:
            return self.latency_s / float(period)
        return float(self.latency_frames)

    def replace(self, **changes) -> "CameraConditions":
        from dataclasses import replace
        return replace(self, **changes)


@dataclass(frozen=True)
class FrameSchedule:
    """When frames arrive and which of them carry a usable image.

    Attributes
    ----------
    t : ndarray (n + 1,)
        Frame times [s], increasing, from 0 to t_final.
    delivered : ndarray of bool (n + 1,)
        False for a dropped or occluded frame.
    source : ndarray of int (n + 1,)
        Index of the frame whose image is delivered (``k − latency``, at least 0).
    """

    t: np.ndarray
    delivered: np.ndarray
    source: np.ndarray

    @property
    def n_lost(self) -> int:
        """Frames without an image (dropped or occluded)."""
        return int(np.count_nonzero(~self.delivered))


def camera_streams(seed: int):
    """Independent generators ``(jitter, drops, noise)`` of one camera seed, so that frame
    k's draws do not depend on the horizon or on which frames were lost."""
    return tuple(np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3))


def frame_schedule(cond: CameraConditions, period: float, t_final: float,
                   rng_jitter: np.random.Generator,
                   rng_drop: np.random.Generator | None = None) -> FrameSchedule:
    """Draw the frame times and losses of one run (``camera_streams`` gives the generators;
    one generator for both is accepted). A frame is lost when it is dropped or when the
    image it would deliver was captured during an occlusion."""
    rng_drop = rng_jitter if rng_drop is None else rng_drop
    n = int(round(t_final / period))
    t = np.arange(n + 1) * period
    on = t >= cond.onset_s - 1e-12 * period           # the impairments' frames (onset_s)
    jit = rng_jitter.uniform(-1.0, 1.0, n + 1)
    drop = (rng_drop.uniform(0.0, 1.0, n + 1) < cond.drop_prob) & on
    if cond.jitter > 0.0 and n > 1:
        t[1:-1] += np.where(on[1:-1], cond.jitter * period * jit[1:-1], 0.0)
    whole = int(np.floor(cond.delay_frames(period) + 1e-9))     # (latency_s: its whole frames)
    source = np.where(on, np.maximum(np.arange(n + 1) - whole, 0), np.arange(n + 1))
    t_capture = t[source]
    for a, b in cond.occlusions:
        drop |= (t_capture >= a) & (t_capture < b)
    drop[0] = False                      # the controller starts from a first image
    return FrameSchedule(t=t, delivered=~drop, source=source)


def _camera_draws(cond: CameraConditions, shape, rng: np.random.Generator):
    """The variates of one draw for points of ``shape`` (…, 2), in the order they are
    drawn: the unit noise (…, 2), the outlier lottery (…) and the unit outlier offsets
    (…, 2). A fixed number of variates per point, so a seed gives the same noise
    whatever the options."""
    if cond.noise == "gaussian":
        base = rng.standard_normal(shape)
    else:
        base = rng.standard_t(cond.noise_dof, shape)
    return base, rng.uniform(0.0, 1.0, shape[:-1]), rng.uniform(-1.0, 1.0, shape)


def _scaled_errors(cond: CameraConditions, base, lottery, offset):
    """The pixel noise and the outlier offsets [px] of the variates of
    :func:`_camera_draws` (element by element: any stack of draws gives the same)."""
    is_out = lottery < cond.outlier_prob
    return cond.noise_px * base, np.where(is_out[..., None], offset * cond.outlier_px, 0.0)


def _camera_errors(cond: CameraConditions, shape, rng: np.random.Generator):
    """One draw of the pixel noise and the outlier offsets [px] for points of ``shape``
    (…, 2) (:func:`_camera_draws`, :func:`_scaled_errors`)."""
    return _scaled_errors(cond, *_camera_draws(cond, shape, rng))


def measured_image_px(s_px, cond: CameraConditions, rng: np.random.Generator) -> np.ndarray:
    """The image points ``s_px`` (…, 2) [px] as this camera reports them: plus noise and
    outliers, then quantized. Draws a fixed number of variates per point, so a seed gives
    the same noise whatever the options."""
    s_px = np.asarray(s_px, dtype=float)
    noise, outlier = _camera_errors(cond, s_px.shape, rng)
    out = s_px + noise + outlier
    if cond.quantize:
        out = np.round(out)
    return out


def camera_errors_px(cond: CameraConditions, n_frames: int, rng: np.random.Generator):
    """The pixel noise and outlier offsets [px] of frames ``0 … n_frames - 1``, drawn
    frame by frame as :func:`measured_image_px` draws them for one point (so a run's
    errors are those of the same seed frame by frame).

    Returns
    -------
    noise, outlier : ndarray (n_frames, 2)
        ``measured = round?((s_px + noise) + outlier)``.
    """
    base = np.empty((n_frames, 2))
    lottery = np.empty(n_frames)
    offset = np.empty((n_frames, 2))
    for k in range(n_frames):       # the draws frame by frame, the arithmetic at once
        base[k], lottery[k], offset[k] = _camera_draws(cond, (2,), rng)
    return _scaled_errors(cond, base, lottery, offset)
