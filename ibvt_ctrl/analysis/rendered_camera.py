"""The controllers through rendered frames (study ``rendered-camera``).

Each run is the ``robot`` scenario seen by the rendered camera
(:attr:`~ibvt_ctrl.sensing.CameraConditions.rendered`, :mod:`ibvt_ctrl.vision`): every
frame rendered from the true state and the target found by the OpenCV detector, under one
of :func:`render_cases` (sensor noise, motion blur, low light, a sweeping occluder,
clutter). The fairness rules are the ``eso-vs-kalman`` study's
(:mod:`ibvt_ctrl.analysis.comparison`): every controller gets the same camera (the same
seed: sensor noise draws, clutter layout, occluder; the images themselves follow each
controller's motion), the same measurement path (the gated one) and the command filter of
:func:`camera_tuning`; the estimators keep their own noise tuning but for robust-eso's
visual observer, slowed to :data:`VISUAL_BANDWIDTH` (the Kalman VSE keeps its default
0.5 px of measurement noise); the start-up is kept apart (errors from the middle of the
run); a failed run ranks worst; paired differences with bootstrap confidence intervals
(:func:`~ibvt_ctrl.analysis.comparison.paired_difference`).
"""
from __future__ import annotations

import dataclasses
from concurrent.futures import Executor
from dataclasses import dataclass, field

import numpy as np

from ..errors import IbvtError
from ..laws.options import ControllerOptions
from ..scenario import Scenario, robot_scenario
from ..sensing import CameraConditions
from ..sim.engines import simulate
from ..vision import DetectorOptions, RenderOptions
from .comparison import CaseRecord, _rms, run_jobs
from .metrics import steady_state_metrics

__all__ = ["RENDERED_CONTROLLERS", "SENSOR", "RenderCase", "RenderedRecord", "render_cases",
           "camera_tuning", "rendered_scenario", "run_render_case", "run_render_cases",
           "DERIVATIVE_FILTER_TC", "VISUAL_BANDWIDTH", "STEADY_FROM_S"]

#: The controllers compared through rendered frames: the paper's ESOs, robust-eso and the
#: Kalman VSE (backstepping needs no estimator and fails with a ±12 V supply).
RENDERED_CONTROLLERS = ("adaptive-eso", "robust-eso", "kalman-vse")

#: The camera tuning (:func:`camera_tuning`): the command filter's time constant [s] in
#: place of the backward differences, and robust-eso's visual observer bandwidth [rad/s].
DERIVATIVE_FILTER_TC = 0.05
VISUAL_BANDWIDTH = 30.0

#: Start of the steady-state window [s]: the start 60 px to the side has settled by then
#: (below 0.25 px for robust-eso and kalman-vse with the ideal camera, measured 2026-12-16).
STEADY_FROM_S = 2.0

#: A real sensor: 5 ms exposure, shot noise and 5 e- of read noise.
SENSOR = dict(exposure_s=0.005, shot_noise=True, read_noise_e=5.0)


@dataclass(frozen=True)
class RenderCase:
    """One rendered-camera condition: how frames are rendered and the target detected.
    ``random``: the frames carry seeded noise (run with several seeds)."""

    key: str
    name: str
    render: RenderOptions = field(default_factory=RenderOptions)
    detector: DetectorOptions = field(default_factory=DetectorOptions)

    @property
    def random(self) -> bool:
        return self.render.noisy

    def conditions(self, seed: int) -> CameraConditions:
        return CameraConditions(rendered=True, render=self.render, detector=self.detector,
                                seed=seed)


def render_cases() -> list:
    """The conditions of the study, the noise-free render first."""
    R = RenderOptions
    return [
        RenderCase("clean", "noise-free render (no blur, no sensor noise)", R()),
        RenderCase("sensor", "5 ms exposure, shot + read noise (5 e-)", R(**SENSOR)),
        RenderCase("blur", "10 ms exposure (blur the length of a frame) + sensor noise",
                   R(**{**SENSOR, "exposure_s": 0.010})),
        RenderCase("low-light", "light 0.1, read noise 10 e- + 5 ms exposure",
                   R(**{**SENSOR, "light": 0.1, "read_noise_e": 10.0})),
        RenderCase("occluder", "a 12 px bar sweeping the image every 2 s + sensor noise",
                   R(**SENSOR, occluder_width_px=12.0, occluder_period_s=2.0)),
        RenderCase("clutter", "20 bright distractor blobs, textured background + sensor "
                   "noise", R(**SENSOR, clutter_blobs=20)),
    ]


def camera_tuning(scenario: Scenario, options: ControllerOptions | None = None):
    """``(scenario, options)`` with the camera tuning every controller gets: the commands'
    derivatives from a first-order filter of :data:`DERIVATIVE_FILTER_TC` instead of
    backward differences (which, taken twice at 10 ms, turn a detector's 0.1 px into volts),
    robust-eso's visual observer at :data:`VISUAL_BANDWIDTH`, and the gated measurement
    path (``eso-vs-kalman``'s fair configuration)."""
    p = scenario.params
    params = p.replace(gains=dataclasses.replace(p.gains, derivative_filter_tc=DERIVATIVE_FILTER_TC))
    base = options or scenario.controller_options or ControllerOptions()
    opts = dataclasses.replace(base, derivative="filter", measurement="gated",
                               robust=dataclasses.replace(base.robust,
                                                          visual_bandwidth=VISUAL_BANDWIDTH))
    sc = scenario.replace(params=params,
                          model_params=None if scenario.model_params is None else
                          scenario.model_params.replace(gains=params.gains))
    return sc, opts


def rendered_scenario(case: RenderCase | None, seed: int, t_final: float = 3.5,
                      distance: float = 2.0, x0_px: float = 60.0) -> Scenario:
    """The robot scenario (target ``distance`` [m] ahead at column ``x0_px``, ±12 V) for
    ``t_final`` [s], errors from :data:`STEADY_FROM_S` (half-way in a shorter run), through the rendered camera of ``case`` with
    camera seed ``seed`` (``case=None``: the ideal camera)."""
    cond = CameraConditions() if case is None else case.conditions(seed)
    return robot_scenario(distance, x0_px, t_final=t_final,
                          steady_state_from=min(STEADY_FROM_S, t_final / 2),
                          camera_conditions=cond)


@dataclass
class RenderedRecord(CaseRecord):
    """A :class:`~ibvt_ctrl.analysis.comparison.CaseRecord` of a rendered run, with what the
    detector did: its error RMS per axis [px] and the frames it lost."""

    detector_rms_px: tuple | None = None
    frames_undetected: int = 0
    lost_reasons: dict = field(default_factory=dict)


def run_render_case(case: RenderCase | None, controller: str, seed: int,
                    t_final: float = 3.5) -> RenderedRecord:
    """One controller on one condition and seed, with the camera tuning
    (:func:`camera_tuning`); ``case=None``: the ideal camera."""
    sc, opts = camera_tuning(rendered_scenario(case, seed, t_final))
    key = "ideal" if case is None else case.key
    try:
        res = simulate(sc, controller, "sampled", options=opts)
    except (IbvtError, ValueError, np.linalg.LinAlgError) as exc:
        # a failed run (ValueError: the renderer's depth check on a diverging run;
        # LinAlgError: a singular interaction matrix) ranks worst; its frames are not kept
        return RenderedRecord(key, controller, seed, False,
                              f"{type(exc).__name__}: {getattr(exc, 'condition', str(exc))}",
                              getattr(exc, "t", None), variant="raw")
    m = steady_state_metrics(res)
    mask = res.t >= sc.steady_state_start
    u = res.stack(("u1", "u2"))[mask]
    rec = RenderedRecord(key, controller, seed, True,
                         max_error_px=(m["max_abs_error_px"]["x"], m["max_abs_error_px"]["y"]),
                         rms_error_px=(m["rms_error_px"]["x"], m["rms_error_px"]["y"]),
                         rms_voltage_V=_rms(u), max_voltage_V=m["max_abs_voltage_V"],
                         voltage_tv_V=m["voltage_total_variation_V"],
                         wall_time_s=res.wall_time_s, variant="raw")
    frames = res.info.get("rendered")
    if frames is not None:
        err = frames.error_px[frames.found]
        rec.detector_rms_px = tuple(float(v) for v in np.sqrt(np.mean(err ** 2, axis=0)))
        rec.frames_undetected = frames.n_lost
        rec.lost_reasons = dict(frames.reasons)
        rec.frames_lost = int(res.info.get("frames_lost", 0))    # the schedule's losses
    return rec


def _run_tuple(args):
    return run_render_case(*args)


def run_render_cases(cases, seeds, t_final: float = 3.5, controllers=RENDERED_CONTROLLERS,
                     executor: Executor | None = None, progress=None, ideal: bool = True,
                     only: dict | None = None) -> list:
    """Every (case, controller, seed): random cases with each seed, the others once; and
    (``ideal``) each controller with the ideal camera, key ``"ideal"``. ``only``: per
    controller, the case keys it runs (default all).

    Parameters
    ----------
    executor : concurrent.futures.Executor, optional
        Default: a process pool with one worker per core.
    progress : callable, optional
        ``progress(done, total)`` after each completed run.

    Returns
    -------
    list of RenderedRecord
        In the order (case, controller, seed).
    """
    only = only or {}
    jobs = [(None, ctrl, 0, t_final) for ctrl in controllers] if ideal else []
    jobs += [(case, ctrl, seed, t_final) for case in cases for ctrl in controllers
             if ctrl not in only or case.key in only[ctrl]
             for seed in (seeds if case.random else seeds[:1])]
    return run_jobs(_run_tuple, jobs, executor, progress)
