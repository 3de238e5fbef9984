"""Closed-loop simulation engines behind :func:`simulate`.

``"python-control"``
    The continuous closed loop (``make_closed_loop``) integrated by
    ``ct.input_output_response`` (scipy ``solve_ivp``): the reference.
``"sampled"``
    Sampled-data: the controller runs at the camera period ``scenario.dt`` (discrete ESOs,
    backward-difference or discretized filter derivatives), its voltages are held (ZOH),
    and the continuous plant is integrated between samples by classical fourth-order
    Runge–Kutta with ``substeps`` equal steps per period (default: steps of at most
    1 ms, i.e. 10 per 10 ms sample; the motor pole R = 135 /s then has h·R ≤ 0.14).
    ``backend="compiled"`` runs the loop compiled by numba (:mod:`.compiled`, the same
    kernels), ``"numpy"`` the loop below; ``"auto"`` (default) compiles where it can: the
    ideal camera and a controller other than ``"kalman-vse"``.

Further engines register with :func:`register_engine` (the batch engine does).
"""
from __future__ import annotations

import dataclasses
import math
import time

import control as ct
import numpy as np

from ..blocks.controllers import make_closed_loop, make_controller
from ..blocks.plant import PLANT_STATES, make_plant
from ..blocks.world import WORLD_STATES, make_world_plant
from ..errors import DivergenceError, SimulationError, TargetLostError
from ..laws.controller import CONTROLLER_OUTPUTS, ControllerCore, ControllerOptions
from ..kernels import compiled, components, numba_available, stack
from ..model.camera import check_image_point, depth_of_row
from ..model.plant import plant_rhs, plant_vector, world_plant_derivative
from ..model.robot import wheel_to_body
from ..model.world import target_velocity_in_camera
from ..scenario import EXOGENOUS_SIGNALS, Scenario
from ..sensing import camera_streams, frame_schedule, measured_image_px
from . import compiled as _compiled
from .integrators import rk4_stage_point, rk4_update
from .checks import check_trajectory
from .result import SimulationResult

__all__ = ["ENGINES", "BACKENDS", "register_engine", "simulate", "measurement",
           "compiled_backend_reason"]

#: Backends of the sampled and batch engines.
BACKENDS = ("auto", "compiled", "numpy")

ENGINES: dict = {}


def register_engine(name: str, fn) -> None:
    """Make ``fn(scenario, controller, options, **kwargs) -> SimulationResult`` available
    as ``simulate(..., engine=name)``."""
    ENGINES[name] = fn


def _delta_bound(scenario: Scenario):
    return None if scenario.theta is None else scenario.theta.bound()


def measurement(xp, scenario: Scenario) -> np.ndarray:
    """Controller measurement vector (``CONTROLLER_INPUTS``) from plant states ``(..., 6)``:
    the image point, the depth ``Z = λh/y`` the camera gives, ϖ, τ and the reference."""
    xp = np.asarray(xp, dtype=float)
    cam = scenario.params.camera
    Z = depth_of_row(xp[..., 1], cam.focal_length, cam.height)
    sd = np.broadcast_to(scenario.sd, xp.shape[:-1] + (2,))
    return np.concatenate([xp[..., 0:2], Z[..., None], xp[..., 2:6], sd], axis=-1)


def simulate(scenario: Scenario, controller: str = "adaptive-eso", engine: str = "sampled",
             *, options: ControllerOptions | None = None, **engine_kwargs) -> SimulationResult:
    """Simulate ``controller`` on ``scenario`` with ``engine``.

    Parameters
    ----------
    scenario : Scenario
        Plant parameters (``scenario.params``), the controller's model
        (``scenario.controller_params``), initial state, reference and exogenous signals.
    controller : {"adaptive-eso", "backstepping", "kalman-vse"}
    engine : {"python-control", "sampled", "batch", ...}
        See :data:`ENGINES`; ``"batch"`` (:mod:`.batch`) is the sampled loop as a batch
        of one, for many runs see :func:`~ibvt_ctrl.sim.batch.simulate_batch`.
    options : ControllerOptions, optional
        Derivative estimate, ESO form, voltage limit. The sampled engines set the period
        to ``scenario.dt``; the python-control engine uses a continuous controller.
    **engine_kwargs
        Passed to the engine: ``method``, ``rtol``, ``atol``, ``input_step``,
        ``max_step`` (python-control); ``substeps``, ``max_substep`` and
        ``backend`` (sampled, batch): ``"auto"`` (default: compiled by numba where it can,
        see :func:`compiled_backend_reason`), ``"compiled"`` or ``"numpy"``.

    Returns
    -------
    SimulationResult

    Raises
    ------
    TargetLostError, SingularInteractionError, DivergenceError
        When the target leaves the image or a signal diverges: when and which.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine = {engine!r} is not one of {sorted(ENGINES)}")
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario = {scenario!r} must be a Scenario")
    return ENGINES[engine](scenario, controller, options or ControllerOptions(), **engine_kwargs)


# --------------------------------------------------------------------------- python-control
def _simulate_python_control(scenario: Scenario, controller: str, options: ControllerOptions,
                             *, method: str = "LSODA", rtol: float = 1e-6, atol: float = 1e-9,
                             input_step: float = 1e-3, max_step: float | None = None):
    if options.period is not None:
        raise ValueError(f"the python-control engine runs a continuous controller; got "
                         f"options.period = {options.period!r} (use engine='sampled')")
    p = scenario.params
    if scenario.target is None:
        plant = make_plant(p, fov_check=scenario.fov_check)
        plant_states = PLANT_STATES
    else:
        plant = make_world_plant(p, scenario.target, fov_check=scenario.fov_check)
        plant_states = PLANT_STATES + WORLD_STATES
    ctrl = make_controller(controller, scenario.controller_params, options,
                           delta_bound=_delta_bound(scenario))
    loop = make_closed_loop(plant, ctrl)
    t_out = scenario.time_grid()
    t_in = np.linspace(0.0, scenario.t_final, int(math.ceil(scenario.t_final / input_step)) + 1)
    U = scenario.loop_inputs(loop.input_labels, t_in)
    xp0 = scenario.initial_plant_state()
    xc0 = ctrl.core.initial_state(measurement(xp0, scenario))
    x0 = np.concatenate([xp0, scenario.pose0 if scenario.target is not None else [], xc0])
    kwargs = dict(rtol=rtol, atol=atol)
    if max_step is not None:
        kwargs["max_step"] = max_step
    start = time.perf_counter()
    try:
        resp = ct.input_output_response(loop, t_in, U, x0, evaluation_times=t_out,
                                        solve_ivp_method=method, solve_ivp_kwargs=kwargs)
    except SimulationError:
        raise
    except RuntimeError as exc:
        raise DivergenceError(f"integrator failed: {exc}") from None
    wall = time.perf_counter() - start
    n_plant = len(plant_states)
    check_trajectory(resp.time, resp.states[:n_plant].T, plant_states, p.camera,
                     fov=scenario.fov_check)
    signals = {name: resp.outputs[k] for k, name in enumerate(loop.output_labels)}
    exo_out = scenario.exogenous(resp.time)
    for k, name in enumerate(EXOGENOUS_SIGNALS):
        signals.setdefault(name, exo_out[:, k])
    return SimulationResult(t=resp.time, signals=signals, scenario=scenario,
                            controller=controller, engine="python-control", wall_time_s=wall,
                            info=dict(method=method, rtol=rtol, atol=atol,
                                      nfev=int(getattr(resp, "nfev", -1) or -1)))


# --------------------------------------------------------------------------- sampled
def _world_rhs(x, u, exo, q_dot, p):
    """``d/dt [plant state, pose]`` of a world-frame scenario: θ from the target's world
    velocity ``q_dot`` [m/s] seen from the robot's heading (eq. 2), then eqs. 12–14 and
    the pose kinematics (:func:`~ibvt_ctrl.model.plant.world_plant_derivative`). Shared
    by the sampled and batch engines."""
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


def _sampled_rhs(scenario: Scenario, world: bool):
    """Right-hand side of the plant (and pose, for a world scenario) for the sampled loop."""
    p = scenario.params
    if not world:
        return lambda t, x, u, exo: plant_rhs(x, u, exo, p)
    target = scenario.target

    def rhs(t, x, u, exo):
        return _world_rhs(x, u, exo, target.velocity(t), p)

    return rhs


#: With the field-of-view check off, an image point this many image half-widths from the
#: centre counts as diverged.
DIVERGENCE_IMAGE_FACTOR = 100.0


def _check_sample(t, x, names, camera, fov):
    """Raise what a sample state ``x`` violates (:func:`.compiled.sample_status`, the
    decision the compiled loop makes too): not finite, beyond the divergence limit, or
    the target lost (y <= 0, or outside the image with the field-of-view check)."""
    half = camera.half_extent
    code = _compiled.sample_status(np.asarray(x, dtype=float), bool(fov), float(half[0]),
                                   float(half[1]), DIVERGENCE_IMAGE_FACTOR)
    if code == 0:
        return
    if code == 1:
        col = int(np.argmin(np.isfinite(x)))
        raise DivergenceError("state is not finite", t=t, state=x, signal=names[col])
    s = x[0:2]
    if code == 2:
        raise DivergenceError(f"image point beyond {DIVERGENCE_IMAGE_FACTOR:g} image "
                              f"half-widths (field-of-view check off)", t=t, state=x,
                              signal="x, y")
    if code == 3:
        px = camera.to_px(s)
        raise TargetLostError(f"target left the {camera.resolution[0]}×{camera.resolution[1]} "
                              f"image at s = [{px[0]:.1f}, {px[1]:.1f}] px", t=t, state=x,
                              signal="x, y")


def _frame_grids(t_frames, max_substep, substeps):
    """Per frame interval: the number of RK4 substeps, and the offsets into one
    concatenated half-step time grid (so the exogenous signals are evaluated in one call)."""
    dts = np.diff(t_frames)
    if substeps is not None:
        n_sub = np.full(dts.size, int(substeps))
    else:
        n_sub = np.maximum(1, np.ceil(dts / max_substep - 1e-9).astype(int))
    offsets = np.concatenate([[0], np.cumsum(2 * n_sub + 1)])
    grid = np.empty(offsets[-1])
    for k, (t0, dt, m) in enumerate(zip(t_frames[:-1], dts, n_sub)):
        grid[offsets[k]:offsets[k + 1]] = t0 + np.arange(2 * m + 1) * (dt / (2 * m))
    return n_sub, offsets, grid


def _check_controller_state(t, xc, state_names) -> None:
    """Raise :class:`DivergenceError` if the controller state ``xc`` (n,) is not finite."""
    if not np.all(np.isfinite(xc)):
        col = int(np.argmin(np.isfinite(xc)))
        raise DivergenceError("controller state is not finite", t=t, state=xc,
                              signal=state_names[col])


def _between_samples(exc: SimulationError, t0: float, x) -> SimulationError:
    """The error ``exc`` that a Runge–Kutta stage raised, restated at the substep start
    ``t0`` [s] and state ``x``."""
    return type(exc)(exc.condition + " (between samples)", t=t0, state=x, signal=exc.signal)


def _sampled_setup(scenario: Scenario, options: ControllerOptions, substeps, max_substep):
    """Controller options at the camera period and the number of RK4 substeps per period.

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
    n_sub = int(substeps) if substeps is not None else max(1, int(math.ceil(Ts / max_substep - 1e-9)))
    if n_sub < 1:
        raise ValueError(f"substeps = {substeps!r} must be >= 1")
    return opts, n_sub


def _sampled_signals(t, states, outs, scenario: Scenario, output_names=CONTROLLER_OUTPUTS) -> dict:
    """Named signals of a sampled run from its sample-time plant (and pose) states
    ``(len(t), 6 or 9)`` and controller outputs ``(len(t), len(output_names))``:
    the states, Z, v, ω, the controller outputs and the exogenous inputs at ``t``."""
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
    return signals


def compiled_backend_reason(scenario: Scenario, controller: str) -> str | None:
    """Why ``scenario`` with ``controller`` cannot run compiled (None: it can)."""
    if not numba_available():
        return "numba is not installed (or IBVT_CTRL_NO_NUMBA=1)"
    if controller == "kalman-vse":
        return "the kalman-vse controller's filter (filterpy) is not compiled"
    if not scenario.camera_conditions.ideal:
        return "camera conditions other than the ideal camera run in numpy"
    return None


def _resolve_backend(backend: str, reasons) -> bool:
    """True to run compiled. ``reasons``: why not, per run (None where it can)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r} must be one of {BACKENDS}")
    why = next((r for r in reasons if r is not None), None)
    if backend == "compiled" and why is not None:
        raise ValueError(f"backend = 'compiled' is not available: {why}; use "
                         f"backend='numpy' or 'auto'")
    return backend != "numpy" and why is None


def _half_step_inputs(scenario: Scenario, n: int, n_sub: int):
    """Exogenous inputs (and, world-frame, the target's velocity) on the uniform RK4
    half-step grid of ``n`` frames with ``n_sub`` substeps."""
    grid = np.arange(2 * n * n_sub + 1) * (scenario.dt / n_sub / 2)
    exo = scenario.exogenous(grid)
    if scenario.target is None:
        return exo, np.zeros((1, 2))
    return exo, np.asarray(scenario.target.velocity(grid), dtype=float)


def compiled_failure(code: int, k: int, j: int, x, xc, u, scenario: Scenario, core,
                     n_sub: int, exo_half, q_half) -> Exception:
    """The exception the numpy sampled engine raises for a compiled run that stopped
    with status ``code`` at frame ``k``, substep ``j`` (:data:`.compiled.STATUS_NAMES`):
    the failing check re-run in numpy on the state the compiled loop reported. A
    :class:`SimulationError`, or numpy's ``LinAlgError`` for a singular J (code 6, as the
    numpy controller raises it); should the numpy check not fail (the two differ in the
    last bits), a :class:`DivergenceError` named after the status."""
    Ts = scenario.dt
    tk = k * Ts
    world = scenario.target is not None
    names = PLANT_STATES + (WORLD_STATES if world else ())
    x = np.asarray(x, dtype=float)[:len(names)]
    try:
        if code in (1, 2, 3):
            _check_sample(tk, x, names, scenario.params.camera, scenario.fov_check)
        elif code == 4:
            _check_controller_state(tk, xc, core.state_names)
        elif code == 6:   # the controller's J is singular: what its numpy evaluation raises
            try:
                core.evaluate(np.asarray(xc, dtype=float), measurement(x[:6], scenario))
            except np.linalg.LinAlgError as exc:
                return exc
        elif code == 5:
            h = Ts / n_sub
            t0 = tk + j * h
            p = scenario.params
            i = 2 * n_sub * k + 2 * j
            q = (lambda m: q_half[i + m]) if world else (lambda m: None)
            f = ((lambda y, m: _world_rhs(y, u, exo_half[i + m], q(m), p)) if world
                 else (lambda y, m: plant_rhs(y, u, exo_half[i + m], p)))
            try:
                with np.errstate(over="ignore", invalid="ignore"):
                    k1 = f(x, 0)
                    k2 = f(rk4_stage_point(x, k1, h / 2), 1)
                    k3 = f(rk4_stage_point(x, k2, h / 2), 1)
                    f(rk4_stage_point(x, k3, h), 2)
            except SimulationError as exc:
                return _between_samples(exc, t0, x)
            return DivergenceError(_compiled.STATUS_NAMES[code], t=t0, state=x,
                                   signal="x, y, w1, w2, tau1, tau2, u1, u2")
    except SimulationError as exc:
        return exc
    return DivergenceError(_compiled.STATUS_NAMES[code], t=tk, state=x)


def _simulate_sampled_compiled(scenario: Scenario, controller: str, core, n_sub: int):
    """The sampled loop compiled (:func:`.compiled.sampled_loop`): sample times, states,
    controller outputs, wall time; raises the numpy engine's exception on a failure."""
    Ts = scenario.dt
    n = int(round(scenario.t_final / Ts))
    world = scenario.target is not None
    x0 = np.concatenate([scenario.initial_plant_state(), scenario.pose0 if world else []])
    xc0 = core.initial_state(measurement(x0[:6], scenario))
    flags, cv = _compiled.controller_vectors(core)
    exo_half, q_half = _half_step_inputs(scenario, n, n_sub)
    q_arg = q_half if world else np.zeros((exo_half.shape[0], 2))
    cam = scenario.params.camera
    half = cam.half_extent
    states = np.empty((n + 1, x0.size))
    outs = np.empty((n + 1, _compiled.N_OUTPUTS))
    fail_x, fail_xc, fail_u = np.zeros(9), np.zeros(xc0.size), np.zeros(2)
    loop = compiled(_compiled.sampled_loop)
    args = (np.array(plant_vector(scenario.params)), flags, cv,
            np.asarray(scenario.sd, dtype=float), bool(scenario.fov_check), float(half[0]),
            float(half[1]), DIVERGENCE_IMAGE_FACTOR, world, states, outs, fail_x, fail_xc,
            fail_u)
    jit = _jit_warm_up(loop, lambda: loop(x0, xc0, exo_half, q_arg, 0, n_sub, Ts, *args))
    start = time.perf_counter()
    code, k, j = loop(x0, xc0, exo_half, q_arg, n, n_sub, Ts, *args)
    wall = time.perf_counter() - start
    if code != 0:
        raise compiled_failure(int(code), int(k), int(j), fail_x, fail_xc, fail_u, scenario,
                               core, n_sub, exo_half, q_half)
    return np.arange(n + 1) * Ts, states, outs, wall, jit


def _jit_warm_up(dispatcher, call) -> float:
    """Time [s] of ``call()`` (a zero-frame run) if ``dispatcher`` has not run yet in this
    process: numba compiles it, or loads it from its cache, on the first call. Keeps that
    one-off cost out of the engines' wall times; 0 when already compiled."""
    if dispatcher.signatures:
        return 0.0
    start = time.perf_counter()
    call()
    return time.perf_counter() - start


def _simulate_sampled(scenario: Scenario, controller: str, options: ControllerOptions, *,
                      substeps: int | None = None, max_substep: float = 1e-3,
                      backend: str = "auto"):
    Ts = scenario.dt
    opts, n_sub1 = _sampled_setup(scenario, options, substeps, max_substep)
    core = ControllerCore(controller, scenario.controller_params, opts,
                          delta_bound=_delta_bound(scenario))
    if _resolve_backend(backend, [compiled_backend_reason(scenario, controller)]):
        t, states, outs, wall, jit = _simulate_sampled_compiled(scenario, controller, core,
                                                                n_sub1)
        signals = _sampled_signals(t, states, outs, scenario, core.output_names)
        s_px = scenario.params.camera.to_px(states[:, 0:2])
        signals["x_meas_px"], signals["y_meas_px"] = s_px[:, 0], s_px[:, 1]
        signals["image_ok"] = np.ones(len(t))
        info = dict(period=Ts, substeps=n_sub1, derivative=core.derivative_estimate,
                    eso_form=opts.eso_form, camera_ideal=True, frames=len(t), frames_lost=0,
                    frames_rejected=0, backend="compiled", jit_s=jit)
        return SimulationResult(t=t, signals=signals, scenario=scenario,
                                controller=controller, engine="sampled", wall_time_s=wall,
                                info=info)
    world = scenario.target is not None
    rhs = _sampled_rhs(scenario, world)
    names = PLANT_STATES + (WORLD_STATES if world else ())
    n = int(round(scenario.t_final / Ts))
    cam = scenario.params.camera
    cond = scenario.camera_conditions
    ideal = cond.ideal
    if ideal:                      # the paper's camera: uniform frames, exact points
        t_frames = np.arange(n + 1) * Ts
        n_sub = np.full(n, n_sub1)
        offsets = 2 * n_sub1 * np.arange(n + 1)
        exo_half = scenario.exogenous(np.arange(2 * n * n_sub1 + 1) * (Ts / n_sub1 / 2))
        delivered = np.ones(n + 1, dtype=bool)
        source = np.arange(n + 1)
    else:
        rng_jitter, rng_drop, rng = camera_streams(cond.seed)
        sched = frame_schedule(cond, Ts, scenario.t_final, rng_jitter, rng_drop)
        t_frames, delivered, source = sched.t, sched.delivered, sched.source
        n_sub, offsets, grid = _frame_grids(t_frames, max_substep, substeps)
        exo_half = scenario.exogenous(grid)
    x = np.concatenate([scenario.initial_plant_state(), scenario.pose0 if world else []])
    meas0 = measurement(x[:6], scenario)
    states = np.empty((n + 1, x.size))
    image_px = np.empty((n + 1, 2))          # the image point the controller was given
    image_ok = np.zeros(n + 1, dtype=bool)   # ... and whether it was a fresh, usable one
    outs = None
    held = meas0[0:3].copy()                 # last usable image point and depth
    n_rejected = 0
    xc = None
    start = time.perf_counter()
    for k in range(n + 1):
        tk = t_frames[k]
        _check_sample(tk, x, names, cam, scenario.fov_check)
        states[k] = x
        meas = measurement(x[:6], scenario)
        fresh = True
        if not ideal:
            fresh = bool(delivered[k])
            # Noise is drawn for every frame, lost or not: frame k's noise depends on the
            # seed and k only.
            s_px = measured_image_px(cam.to_px(states[source[k], 0:2]), cond, rng)
            if fresh:
                s_m = cam.from_px(s_px)
                if s_m[1] > 0.0 and np.all(np.isfinite(s_m)):
                    held = np.array([s_m[0], s_m[1],
                                     depth_of_row(s_m[1], cam.focal_length, cam.height)])
                else:                        # noise pushed y to or above the horizon
                    fresh = False
                    n_rejected += 1
            meas[0:3] = held                 # a lost frame: the last usable image
        image_px[k] = cam.to_px(meas[0:2])
        image_ok[k] = fresh
        if xc is None:
            xc = core.initial_state(meas)
        elapsed = None if (ideal or k == 0) else tk - t_frames[k - 1]
        terms = core.evaluate(xc, meas, elapsed=elapsed, image=fresh)
        out = core.outputs(xc, terms)
        if outs is None:
            outs = np.empty((n + 1, out.size))
        outs[k] = out
        if k == n:
            break
        _check_controller_state(tk, xc, core.state_names)
        dt_k = Ts if ideal else t_frames[k + 1] - tk   # uniform frames: exactly Ts
        xc = core.next_state(xc, meas, terms, dt=None if ideal else dt_k)
        u = terms.u
        m = int(n_sub[k])
        h = dt_k / m
        base = offsets[k]
        try:
            with np.errstate(over="ignore", invalid="ignore"):  # non-finite is caught below
                for j in range(m):
                    i = base + 2 * j
                    t0 = tk + j * h
                    k1 = rhs(t0, x, u, exo_half[i])
                    k2 = rhs(t0 + h / 2, rk4_stage_point(x, k1, h / 2), u, exo_half[i + 1])
                    k3 = rhs(t0 + h / 2, rk4_stage_point(x, k2, h / 2), u, exo_half[i + 1])
                    k4 = rhs(t0 + h, rk4_stage_point(x, k3, h), u, exo_half[i + 2])
                    x = rk4_update(x, k1, k2, k3, k4, h)
        except SimulationError as exc:  # a stage left the model's domain between samples
            raise _between_samples(exc, t0, x) from None
    wall = time.perf_counter() - start
    t = t_frames
    signals = _sampled_signals(t, states, outs, scenario, core.output_names)
    signals["x_meas_px"], signals["y_meas_px"] = image_px[:, 0], image_px[:, 1]
    signals["image_ok"] = image_ok.astype(float)
    info = dict(period=Ts, substeps=int(n_sub.max()) if n else 0,
                derivative=core.derivative_estimate, eso_form=opts.eso_form,
                camera_ideal=ideal, frames=n + 1,
                frames_lost=int(np.count_nonzero(~delivered)), frames_rejected=n_rejected,
                backend="numpy")
    return SimulationResult(t=t, signals=signals, scenario=scenario, controller=controller,
                            engine="sampled", wall_time_s=wall, info=info)


register_engine("python-control", _simulate_python_control)
register_engine("sampled", _simulate_sampled)
