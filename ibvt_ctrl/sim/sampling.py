"""What every sampled-data engine needs around the loop: its inputs, checks and failures.

:func:`prepare_run` turns a scenario and a sampled controller into the arrays of
:func:`~ibvt_ctrl.sim.loop.sampled_loop` (:class:`RunInputs`): the initial states, the
frame times and RK4 substeps, the exogenous inputs on the half-step grid, and the camera's
draws (frame schedule, noise, outliers) from the scenario's seeded streams.
:func:`failure_exception` turns a failed run's status into the exception the engines
raise; :func:`check_sample` and :func:`check_controller_state` are the checks of a sample
in numpy (the reference engine's, and the failure reconstruction's).
"""
from __future__ import annotations

import collections
import dataclasses
import functools
import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from ..blocks.plant import PLANT_STATES
from ..blocks.world import WORLD_STATES
from ..errors import DivergenceError, SimulationError, SingularInteractionError, TargetLostError
from ..kernels import components, stack
from ..laws.controller import ControllerCore, ControllerOptions, step_failure
from ..model.camera import check_image_point, depth_of_row
from ..model.plant import plant_rhs, plant_vector, world_plant_derivative
from ..model.robot import wheel_to_body
from ..model.world import target_velocity_in_camera
from ..scenario import EXOGENOUS_SIGNALS, Scenario
from ..sensing import CameraConditions, camera_errors_px, camera_streams, frame_schedule
from .budget import check_size, run_size
from .integrators import rk4_stage_point
from .loop import STATUS_NAMES, camera_point, sample_status, usable_point

__all__ = ["DIVERGENCE_IMAGE_FACTOR", "RunInputs", "delta_bound", "measurement", "world_rhs",
           "check_sample", "check_controller_state", "between_samples", "sampled_options",
           "frame_grids", "camera_draws", "inputs_key", "prepare_run", "initial_controller_state", "sampled_signals", "failure_exception",
           "controller_failure", "jit_warm_up", "loop_constants"]

#: With the field-of-view check off, an image point this many image half-widths from the
#: centre counts as diverged.
DIVERGENCE_IMAGE_FACTOR = 100.0


def delta_bound(scenario: Scenario):
    """The true bound δ of the scenario's θ (for the diagnostic V), or None."""
    return None if scenario.theta is None else scenario.theta.bound()


def measurement(xp, scenario: Scenario) -> np.ndarray:
    """Controller measurement vector (``CONTROLLER_INPUTS``) from plant states ``(..., 6)``:
    the image point, the depth ``Z = λh/y`` the camera gives, ϖ, τ and the reference."""
    xp = np.asarray(xp, dtype=float)
    cam = scenario.params.camera
    Z = depth_of_row(xp[..., 1], cam.focal_length, cam.height)
    sd = np.broadcast_to(scenario.sd, xp.shape[:-1] + (2,))
    return np.concatenate([xp[..., 0:2], Z[..., None], xp[..., 2:6], sd], axis=-1)


def world_rhs(x, u, exo, q_dot, p):
    """``d/dt [plant state, pose]`` of a world-frame scenario: θ from the target's world
    velocity ``q_dot`` [m/s] seen from the robot's heading (eq. 2), then eqs. 12–14 and
    the pose kinematics (:func:`~ibvt_ctrl.model.plant.world_plant_derivative`)."""
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    exo = np.asarray(exo, dtype=float)
    q_dot = np.asarray(q_dot, dtype=float)
    if not np.isfinite(x.sum() + u.sum() + exo.sum() + q_dot.sum()):
        raise DivergenceError("plant state or input is not finite",
                              state=np.concatenate([np.ravel(x), np.ravel(u)]),
                              signal="x, y, w1, w2, tau1, tau2, u1, u2")
    check_image_point(x[..., 0:2], p.camera)
    return stack(*world_plant_derivative(components(x), components(u), components(exo),
                                         components(q_dot), plant_vector(p)))


def check_sample(t, x, names, camera, fov) -> None:
    """Raise what a sample state ``x`` violates (:func:`~ibvt_ctrl.sim.loop.sample_status`,
    the decision the loop makes): not finite, beyond the divergence limit, or the target
    lost (y <= 0, or outside the image with the field-of-view check)."""
    half = camera.half_extent
    code = sample_status(np.asarray(x, dtype=float), bool(fov), float(half[0]),
                         float(half[1]), DIVERGENCE_IMAGE_FACTOR)
    if code == 1:
        col = int(np.argmin(np.isfinite(x)))
        raise DivergenceError("state is not finite", t=t, state=x, signal=names[col])
    if code == 2:
        raise DivergenceError(f"image point beyond {DIVERGENCE_IMAGE_FACTOR:g} image "
                              f"half-widths (field-of-view check off)", t=t, state=x,
                              signal="x, y")
    if code == 3:
        px = camera.to_px(x[0:2])
        raise TargetLostError(f"target left the {camera.resolution[0]}×{camera.resolution[1]} "
                              f"image at s = [{px[0]:.1f}, {px[1]:.1f}] px", t=t, state=x,
                              signal="x, y")


def check_controller_state(t, xc, state_names) -> None:
    """Raise :class:`DivergenceError` if the controller state ``xc`` (n,) is not finite."""
    if not np.all(np.isfinite(xc)):
        col = int(np.argmin(np.isfinite(xc)))
        raise DivergenceError("controller state is not finite", t=t, state=xc,
                              signal=state_names[col])


def between_samples(exc: SimulationError, t0: float, x) -> SimulationError:
    """The error ``exc`` that a Runge–Kutta stage raised, restated at the substep start
    ``t0`` [s] and state ``x``."""
    return type(exc)(exc.condition + " (between samples)", t=t0, state=x, signal=exc.signal)


def controller_failure(exc, t, state) -> SimulationError:
    """What the controller raised at ``t`` [s] (a SimulationError, or numpy's
    LinAlgError for a singular J), as the failure of the run at plant state ``state``."""
    if isinstance(exc, SimulationError):
        return type(exc)(exc.condition, t=t, state=state, signal=exc.signal)
    return SingularInteractionError(f"controller: {exc} (J = T J̄ singular)", t=t,
                                    state=state, signal="x, y")


def sampled_options(scenario: Scenario, options: ControllerOptions, substeps, max_substep):
    """Controller options at the camera period and the RK4 substeps per period.

    Returns
    -------
    opts : ControllerOptions
        ``options`` with ``period = scenario.dt``.
    n_sub : int
        Substeps per period: ``substeps``, or ``ceil(dt / max_substep)``.
    """
    Ts = scenario.dt
    if options.period is not None and abs(options.period - Ts) > 1e-12 * Ts:
        raise ValueError(f"options.period = {options.period!r} differs from the scenario's "
                         f"camera period dt = {Ts!r}; change scenario.dt")
    opts = dataclasses.replace(options, period=Ts)
    if substeps is not None:
        n_sub = int(substeps)
    else:
        n_sub = max(1, int(math.ceil(Ts / max_substep - 1e-9)))
    if n_sub < 1:
        raise ValueError(f"substeps = {substeps!r} must be >= 1")
    return opts, n_sub


def frame_grids(t_frames, max_substep, substeps):
    """Per frame interval of non-uniform frames: the number of RK4 substeps, and the
    offsets into one concatenated half-step time grid (so the exogenous signals are
    evaluated in one call)."""
    dts = np.diff(t_frames)
    if substeps is not None:
        n_sub = np.full(dts.size, int(substeps))
    else:
        n_sub = np.maximum(1, np.ceil(dts / max_substep - 1e-9).astype(int))
    points = 2 * n_sub + 1
    offsets = np.concatenate([[0], np.cumsum(points)])
    # interval k's points t_k + j·Δt_k/(2 m_k), j = 0 … 2 m_k, all intervals at once
    j = np.arange(offsets[-1]) - np.repeat(offsets[:-1], points)
    grid = np.repeat(t_frames[:-1], points) + j * np.repeat(dts / (2 * n_sub), points)
    return n_sub, offsets, grid


#: The exogenous inputs of the last few runs, single or batched, by :func:`inputs_key`: the
#: runs that compare controllers on one scenario and camera seed, and the batches of a
#: study that run many plants on one scenario, share them (a 600 s run's take 77 MB and
#: 0.1 s to compute). At most :data:`_RECENT_INPUTS_SIZE` entries and
#: :data:`_RECENT_INPUTS_MAX_BYTES` in all, the least recently used dropped first. Read
#: only: the loops never write them.
_RECENT_INPUTS: collections.OrderedDict = collections.OrderedDict()
_RECENT_INPUTS_SIZE = 8
_RECENT_INPUTS_MAX_BYTES = 256 * 2**20
#: Single runs of the sampled engine release the GIL and may run in a thread pool.
_RECENT_INPUTS_LOCK = threading.Lock()


def _entry_bytes(entry) -> int:
    return sum(a.nbytes for a in entry)


def _recent_inputs(key):
    """The memoized inputs of ``key`` (None if not held), marked most recently used."""
    with _RECENT_INPUTS_LOCK:
        entry = _RECENT_INPUTS.get(key)
        if entry is not None:
            _RECENT_INPUTS.move_to_end(key)
    return entry


def _remember_inputs(key, entry) -> None:
    """Hold ``entry`` (if it fits the budget at all), dropping the least recently used."""
    if _entry_bytes(entry) > _RECENT_INPUTS_MAX_BYTES:
        return
    with _RECENT_INPUTS_LOCK:
        _RECENT_INPUTS[key] = entry
        total = sum(_entry_bytes(e) for e in _RECENT_INPUTS.values())
        while len(_RECENT_INPUTS) > _RECENT_INPUTS_SIZE or total > _RECENT_INPUTS_MAX_BYTES:
            _, dropped = _RECENT_INPUTS.popitem(last=False)
            total -= _entry_bytes(dropped)


def loop_constants(scenario: Scenario, core: ControllerCore) -> tuple:
    """The arguments of :func:`~ibvt_ctrl.sim.loop.sampled_loop` that a run holds fixed, in
    its order from ``prm`` to ``world``: plant vector, pixel pitch, the controller's flags
    and vector, s_d, the field-of-view check, the image half extent, the divergence factor,
    world-frame or not. The cached vectors are passed as writable copies: a read-only array
    is another numba type, and the loop was compiled again for the single-run engine than
    for the batch loop (8.6 s of a cold cache, measured 2026-12-16)."""
    flags, cv = (np.array(v) for v in core.kernel_vectors())
    cam = scenario.params.camera
    half = cam.half_extent
    return (np.array(plant_vector(scenario.params)), float(cam.pixel_pitch), flags, cv,
            np.asarray(scenario.sd, dtype=float), bool(scenario.fov_check), float(half[0]),
            float(half[1]), DIVERGENCE_IMAGE_FACTOR, scenario.target is not None)


@functools.lru_cache(maxsize=32)
def camera_draws(cond: CameraConditions, Ts: float, t_final: float, max_substep: float,
                 substeps) -> tuple:
    """One camera's frames and draws: frame times, delivered, source frames, substeps,
    grid offsets, the half-step grid, and the noise and outlier offsets [px] (zero before
    ``cond.onset_s``), all from ``cond.seed`` (:func:`camera_streams`).

    Memoized (the last 32): the runs that compare controllers on one camera seed share
    them instead of drawing them frame by frame again. Callers copy what they change.
    """
    n = int(round(t_final / Ts))
    rng_jitter, rng_drop, rng = camera_streams(cond.seed)
    sched = frame_schedule(cond, Ts, t_final, rng_jitter, rng_drop)
    t, delivered, source = sched.t, sched.delivered, sched.source.astype(np.int64)
    n_subs, offsets, grid = frame_grids(t, max_substep, substeps)
    noise, outlier = camera_errors_px(cond, n + 1, rng)
    before = t < cond.onset_s - 1e-12 * Ts            # exact points before onset_s
    noise[before] = 0.0
    outlier[before] = 0.0
    return (t, delivered, source, n_subs.astype(np.int64), offsets.astype(np.int64), grid,
            noise, outlier)


@dataclass(frozen=True)
class RunInputs:
    """The arrays of one run of :func:`~ibvt_ctrl.sim.loop.sampled_loop` (see there), and
    what the engines report about them."""

    x0: np.ndarray
    xc0: np.ndarray
    t: np.ndarray
    exo_half: np.ndarray
    q_half: np.ndarray
    n_sub: np.ndarray
    offsets: np.ndarray
    elapsed: np.ndarray
    dt_next: np.ndarray
    keep: np.ndarray
    camera_on: bool
    delivered: np.ndarray
    source: np.ndarray
    noise: np.ndarray
    outlier: np.ndarray
    quantize: bool
    latency: float
    grid_key: tuple

    @property
    def frames_lost(self) -> int:
        return int(np.count_nonzero(~self.delivered))


def inputs_key(sc: Scenario, grid_key) -> tuple:
    """Runs with equal keys have the same exogenous inputs on the same half-step grid."""
    return (sc.theta, sc.eps, sc.d_bar, sc.d_reading,
            sc.params.motor if sc.d_reading == "voltage" else None, sc.target, grid_key)


def prepare_run(scenario: Scenario, core: ControllerCore, n_sub: int, substeps,
                max_substep: float, *, init: bool = True,
                inputs_cache: dict | None = None) -> RunInputs:
    """The loop's inputs for ``scenario`` with the sampled controller ``core``.

    The ideal camera: uniform frames at ``scenario.dt``, ``n_sub`` substeps each. Camera
    conditions: the frame schedule (jitter, drops, occlusions, latency) and the per-frame
    noise and outliers are drawn from the scenario's camera seed (:func:`camera_streams`:
    frame k's draws depend on the seed and k only), and each frame interval gets
    ``substeps`` or ``ceil(Δt/max_substep)`` substeps. ``init=False`` leaves the initial
    controller state at zeros (:func:`initial_controller_state` gives it);
    ``inputs_cache`` (a dict) shares the exogenous inputs between runs (:func:`inputs_key`).
    """
    Ts = scenario.dt
    world = scenario.target is not None
    check_size(run_size(scenario.t_final, Ts, n_sub, 9 if world else 6,
                        len(core.output_names)))        # before anything is allocated
    n = int(round(scenario.t_final / Ts))
    cond = scenario.camera_conditions
    x0 = np.concatenate([scenario.initial_plant_state(), scenario.pose0 if world else []])
    if cond.ideal:
        grid_key = ("uniform", n, n_sub, Ts)
        frames_key = ("frames", grid_key, core.memory_keep(Ts))
        frames = None if inputs_cache is None else inputs_cache.get(frames_key)
        if frames is None:          # the same for every ideal camera of this grid
            frames = (np.arange(n + 1) * Ts, np.full(n, n_sub, dtype=np.int64),
                      (2 * n_sub) * np.arange(n + 1, dtype=np.int64),
                      np.arange(2 * n * n_sub + 1) * (Ts / n_sub / 2), np.full(n + 1, Ts),
                      np.full(n + 1, Ts), np.full(n + 1, core.memory_keep(Ts)),
                      np.ones(n + 1, dtype=np.bool_), np.arange(n + 1, dtype=np.int64),
                      np.zeros((n + 1, 2)))
            if inputs_cache is not None:
                inputs_cache[frames_key] = frames
        (t, n_subs, offsets, grid, elapsed, dt_next, keep, delivered, source,
         noise) = frames
        outlier = noise
    else:
        (t, delivered, source, n_subs, offsets, grid, noise,
         outlier) = (a.copy() for a in camera_draws(cond, Ts, scenario.t_final, max_substep,
                                                    substeps))
        dts = np.diff(t)
        elapsed = np.concatenate([[Ts], dts])
        dt_next = np.concatenate([dts, [Ts]])
        steps, which = np.unique(dt_next, return_inverse=True)   # (one per distinct Δt)
        keep = np.array([core.memory_keep(dt) for dt in steps])[which]
        grid_key = ("frames", t.tobytes(), n_subs.tobytes())
    key = inputs_key(scenario, grid_key)
    cached = None if inputs_cache is None else inputs_cache.get(key)
    if cached is None:
        cached = _recent_inputs(key)
        if cached is None:
            exo_half = scenario.exogenous(grid)
            if world:
                q_half = np.asarray(scenario.target.velocity(grid), dtype=float)
            else:
                q_half = np.zeros((exo_half.shape[0], 2))
            cached = (exo_half, q_half)
            _remember_inputs(key, cached)
        if inputs_cache is not None:      # held for the batch, whatever the memo drops
            inputs_cache[key] = cached
    exo_half, q_half = cached
    run = RunInputs(x0=x0, xc0=np.zeros(core.layout.size), t=t, exo_half=exo_half,
                    q_half=q_half, n_sub=n_subs, offsets=offsets, elapsed=elapsed,
                    dt_next=dt_next, keep=keep, camera_on=not cond.ideal,
                    delivered=delivered, source=source, noise=noise, outlier=outlier,
                    quantize=bool(cond.quantize), latency=cond.delay_frames(Ts),
                    grid_key=grid_key)
    if init:
        run = dataclasses.replace(run, xc0=initial_controller_state(scenario, core, run))
    return run


def initial_controller_state(scenario: Scenario, core: ControllerCore,
                             run: RunInputs) -> np.ndarray:
    """The controller state at t = 0 from the first frame: the exact point, or (camera
    conditions: frame 0 is always delivered) the first image with its noise."""
    x0 = run.x0
    cam = scenario.params.camera
    meas0 = measurement(x0[:6], scenario)
    if run.camera_on:
        mx, my = camera_point(x0[0], x0[1], cam.pixel_pitch, run.noise[0], run.outlier[0],
                              run.quantize)
        if usable_point(mx, my):
            meas0[0:3] = (mx, my, depth_of_row(my, cam.focal_length, cam.height))
    return core.initial_state(meas0)
def sampled_signals(t, states, outs, scenario: Scenario, output_names, measured=None) -> dict:
    """Named signals of a sampled run from its sample-time plant (and pose) states
    ``(len(t), 6 or 9)``, controller outputs ``(len(t), len(output_names))`` and what the
    controller was given (``measured``: x, y [px] and the fresh-image flag; default the
    exact point): the states, Z, v, ω, the outputs, the exogenous inputs at ``t``."""
    world = scenario.target is not None
    names = PLANT_STATES + (WORLD_STATES if world else ())
    cam = scenario.params.camera
    signals = {name: states[:, k] for k, name in enumerate(names)}
    signals["Z"] = depth_of_row(signals["y"], cam.focal_length, cam.height)
    eta = wheel_to_body(states[:, 2:4], scenario.params.robot)
    signals["v"], signals["omega"] = eta[:, 0], eta[:, 1]
    signals.update({name: outs[:, k] for k, name in enumerate(output_names)})
    exo_out = scenario.exogenous(t)
    if world:
        theta = target_velocity_in_camera(scenario.target.velocity(t), states[:, 8])
        exo_out[:, 0:2] = theta
    signals.update({name: exo_out[:, k] for k, name in enumerate(EXOGENOUS_SIGNALS)})
    if measured is None:
        s_px = cam.to_px(states[:, 0:2])
        measured = np.column_stack([s_px, np.ones(len(t))])
    signals["x_meas_px"], signals["y_meas_px"] = measured[:, 0], measured[:, 1]
    signals["image_ok"] = measured[:, 2]
    return signals


def failure_exception(code: int, k: int, j: int, fail, run: RunInputs, scenario: Scenario,
                      core: ControllerCore) -> Exception:
    """The exception for a run of the loop that stopped with status ``code`` at frame
    ``k``, substep ``j`` (:data:`~ibvt_ctrl.sim.loop.STATUS_NAMES`), from the states the
    loop recorded in ``fail``: the failing check re-run in numpy. A
    :class:`SimulationError`, or numpy's ``LinAlgError`` for a singular J (as the numpy
    controller raises it); should the numpy check not fail (the two differ in the last
    bits), a :class:`DivergenceError` named after the status."""
    tk = float(run.t[k])
    world = scenario.target is not None
    names = PLANT_STATES + (WORLD_STATES if world else ())
    fail = np.asarray(fail, dtype=float)
    x = fail[:len(names)]
    nc = core.layout.size
    xc = fail[9:9 + nc]
    u = fail[9 + nc:11 + nc]
    held = fail[11 + nc:14 + nc]
    fresh = bool(fail[14 + nc])   # the image flag the step ran with
    try:
        if code in (1, 2, 3):
            check_sample(tk, x, names, scenario.params.camera, scenario.fov_check)
        elif code == 4:
            check_controller_state(tk, xc, core.state_names)
        elif code in (6, 7):
            meas = measurement(x[:6], scenario)
            meas[0:3] = held
            exc = step_failure(core, code, xc, meas, fresh)
            if code == 6 and isinstance(exc, np.linalg.LinAlgError):
                return exc
            if isinstance(exc, SimulationError):
                return controller_failure(exc, tk, x)
            return DivergenceError(STATUS_NAMES[code], t=tk, state=x)
        elif code == 5:
            m = int(run.n_sub[k])
            h = float(run.dt_next[k]) / m
            t0 = tk + j * h
            p = scenario.params
            i = int(run.offsets[k]) + 2 * j
            if world:
                def f(y, d):
                    return world_rhs(y, u, run.exo_half[i + d], run.q_half[i + d], p)
            else:
                def f(y, d):
                    return plant_rhs(y, u, run.exo_half[i + d], p)
            try:
                with np.errstate(over="ignore", invalid="ignore"):
                    k1 = f(x, 0)
                    k2 = f(rk4_stage_point(x, k1, h / 2), 1)
                    k3 = f(rk4_stage_point(x, k2, h / 2), 1)
                    f(rk4_stage_point(x, k3, h), 2)
            except SimulationError as exc:
                return between_samples(exc, t0, x)
            return DivergenceError(STATUS_NAMES[code], t=t0, state=x,
                                   signal="x, y, w1, w2, tau1, tau2, u1, u2")
    except SimulationError as exc:
        return exc
    return DivergenceError(STATUS_NAMES[code], t=tk, state=x)


def jit_warm_up(dispatcher, call) -> float:
    """Time [s] of ``call()`` (a zero-frame run) if ``dispatcher`` has not run yet in this
    process: numba compiles it, or loads it from its cache, on the first call. Keeps that
    one-off cost out of the engines' wall times; 0 when already compiled."""
    if dispatcher.signatures:
        return 0.0
    start = time.perf_counter()
    call()
    return time.perf_counter() - start
