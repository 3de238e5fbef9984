"""Closed-loop simulation engines behind :func:`simulate`.

``"python-control"``
    The continuous closed loop (``make_closed_loop``, built on one level by
    ``flat_closed_loop``) integrated by ``ct.input_output_response`` (scipy
    ``solve_ivp``): the reference. The integration method defaults per controller to
    the fastest one measured to meet the tests' accuracy
    (:data:`PYTHON_CONTROL_METHODS`, ``benchmarks/bench_solvers.py``).
``"sampled"``
    Sampled-data: the controller runs at the camera period ``scenario.dt`` (discrete ESOs,
    backward-difference or discretized filter derivatives), its voltages are held (ZOH),
    and the continuous plant is integrated between samples by classical fourth-order
    Runge–Kutta with ``substeps`` equal steps per period (default: steps of at most
    1 ms, i.e. 10 per 10 ms sample; the motor pole R = 135 /s then has h·R ≤ 0.14).
    The loop is :func:`.loop.sampled_loop` (every controller, every camera condition):
    ``backend="compiled"`` runs it compiled by numba, ``"numpy"`` runs the same kernels as
    Python, ``"auto"`` (default) compiles where numba is installed; ``"reference"`` is
    the per-sample numpy engine of :mod:`ibvt_ctrl.sim.reference` (filterpy's Kalman
    filter, the controller's numpy evaluation) that the tests compare the loop against.

Further engines register with :func:`register_engine` (the batch engine does).
"""
from __future__ import annotations

import math
import threading
import time

import control as ct
import numpy as np

from ..blocks.controllers import flat_closed_loop, make_controller
from ..blocks.plant import PLANT_STATES, make_plant
from ..blocks.world import WORLD_STATES, make_world_plant
from ..errors import DivergenceError, SimulationError
from ..kernels import compiled, numba_available
from ..laws.controller import ControllerCore, ControllerOptions
from ..scenario import EXOGENOUS_SIGNALS, Scenario
from .budget import check_size, run_size
from .checks import check_trajectory
from .loop import sampled_loop
from .result import SimulationResult
from .sampling import (
    delta_bound,
    failure_exception,
    jit_warm_up,
    loop_constants,
    measurement,
    prepare_run,
    sampled_options,
    sampled_signals,
)

__all__ = ["ENGINES", "BACKENDS", "PYTHON_CONTROL_METHODS", "PERTURB_ENV", "PARALLEL_LOCK",
           "start_perturbation",
           "register_engine", "simulate",
           "measurement", "compiled_backend_reason", "resolve_backend", "loop_function",
           "run_loop"]

#: Backends of the sampled and batch engines (``"reference"``: the sampled engine only).
BACKENDS = ("auto", "compiled", "numpy", "reference")

ENGINES: dict = {}

#: Default ``solve_ivp`` method of the python-control engine, per controller: the fastest
#: of LSODA, RK45, RK23, DOP853, BDF and Radau (with and without a Jacobian sparsity) that
#: keeps the image error within 0.01 px of a tight-tolerance run (all of them did), on the
#: 20 s paper scenario for backstepping and adaptive-eso and on its first 2 s for
#: robust-eso, where BDF and RK45 tied (measured 2026-12-16 by
#: ``benchmarks/bench_solvers.py``, docs/performance.md).
PYTHON_CONTROL_METHODS = {"backstepping": "LSODA", "adaptive-eso": "RK45",
                          "robust-eso": "RK45"}


#: The test hook of ``docs/reproducibility.md``: set to a small number r, it moves every run's
#: initial image point by r·|s0| (``Scenario.perturbed_start``) in :func:`simulate` and
#: :func:`~ibvt_ctrl.sim.batch.simulate_batch`, so that a test suite can be rerun with its
#: round-off perturbed (``tests/test_perturbed_suite.py``).
PERTURB_ENV = "IBVT_CTRL_PERTURB_START"

#: numba's thread pool takes one caller at a time: a batch (:mod:`~ibvt_ctrl.sim.batch`)
#: or a single run's batch of one (:func:`run_loop`) that finds it held runs without it
#: (in turn, or through the sampled loop's direct call: the same results).
PARALLEL_LOCK = threading.Lock()


def start_perturbation() -> float:
    """The relative perturbation of :data:`PERTURB_ENV` (0 when it is not set).

    Raises
    ------
    ValueError
        If it is set to something that is not a number below 1e-3 in size.
    """
    import os

    raw = os.environ.get(PERTURB_ENV, "").strip()
    if not raw:
        return 0.0
    try:
        rel = float(raw)
    except ValueError:
        rel = math.nan
    if not (math.isfinite(rel) and abs(rel) < 1e-3):
        raise ValueError(f"{PERTURB_ENV} = {raw!r} must be a number below 1e-3 in size")
    return rel


def register_engine(name: str, fn) -> None:
    """Make ``fn(scenario, controller, options, **kwargs) -> SimulationResult`` available
    as ``simulate(..., engine=name)``."""
    ENGINES[name] = fn


def simulate(scenario: Scenario, controller: str = "adaptive-eso", engine: str = "sampled",
             *, options: ControllerOptions | None = None, **engine_kwargs) -> SimulationResult:
    """Simulate ``controller`` on ``scenario`` with ``engine``.

    Parameters
    ----------
    scenario : Scenario
        Plant parameters (``scenario.params``), the controller's model
        (``scenario.controller_params``), initial state, reference and exogenous signals.
    controller : {"adaptive-eso", "robust-eso", "backstepping", "kalman-vse"}
    engine : {"python-control", "sampled", "batch", ...}
        See :data:`ENGINES`; ``"batch"`` (:mod:`.batch`) is the sampled loop as a batch
        of one, for many runs see :func:`~ibvt_ctrl.sim.batch.simulate_batch`.
    options : ControllerOptions, optional
        Derivative estimate, ESO form, voltage limit, robust-eso's modifications; default
        ``scenario.controller_options`` (:meth:`Scenario.options_for_run`). The sampled
        engines set the period to ``scenario.dt``; the python-control engine uses a
        continuous controller.
    **engine_kwargs
        Passed to the engine: ``method`` (default per controller,
        :data:`PYTHON_CONTROL_METHODS`), ``rtol``, ``atol``, ``input_step``, ``max_step``,
        further ``solve_ivp_kwargs`` and ``progress(t_reached, t_final)``, called as the
        integration advances (python-control); ``substeps``, ``max_substep`` and
        ``backend`` (sampled, batch): ``"auto"`` (default: compiled by numba where it is
        installed, see :func:`compiled_backend_reason`), ``"compiled"``, ``"numpy"`` (the
        same loop run as Python) or, sampled only, ``"reference"`` (:mod:`ibvt_ctrl.sim.reference`).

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
    rel = start_perturbation()
    if rel:
        scenario = scenario.perturbed_start(rel)
    return ENGINES[engine](scenario, controller, scenario.options_for_run(options),
                           **engine_kwargs)


# --------------------------------------------------------------------------- python-control
def _simulate_python_control(scenario: Scenario, controller: str, options: ControllerOptions,
                             *, method: str | None = None, rtol: float = 1e-6,
                             atol: float = 1e-9,
                             input_step: float = 1e-3, max_step: float | None = None,
                             solve_ivp_kwargs: dict | None = None, progress=None):
    if options.period is not None:
        raise ValueError(f"the python-control engine runs a continuous controller; got "
                         f"options.period = {options.period!r} (use engine='sampled')")
    # The output grid at dt, the input grid at input_step, and the loop's states (the
    # plant's and the controller's, at most 9 + 32) and outputs: refused before the work.
    check_size(run_size(scenario.t_final, scenario.dt,
                        max(1, math.ceil(scenario.dt / input_step - 1e-9)), 9 + 32, 32),
               keys="t_final / dt (and dt / input_step)")
    p = scenario.params
    if scenario.target is None:
        plant = make_plant(p, fov_check=scenario.fov_check)
        plant_states = PLANT_STATES
    else:
        plant = make_world_plant(p, scenario.target, fov_check=scenario.fov_check)
        plant_states = PLANT_STATES + WORLD_STATES
    ctrl = make_controller(controller, scenario.controller_params, options,
                           delta_bound=delta_bound(scenario))
    loop = flat_closed_loop(plant, ctrl)
    if method is None:
        method = PYTHON_CONTROL_METHODS.get(controller, "LSODA")
    rhs, calls, reached = loop._rhs, [0], [0.0]
    T = float(scenario.t_final)

    def counted_rhs(t, x, u):
        # the right-hand-side evaluations, for info["nfev"], and the simulated time reached
        # for ``progress(t, t_final)`` (called at every 1/200 of the horizon)
        calls[0] += 1
        if progress is not None and t >= reached[0] + T / 200 and t < T:
            reached[0] = t
            progress(float(t), T)
        return rhs(t, x, u)

    loop._rhs = counted_rhs
    t_out = scenario.time_grid()
    t_in = np.linspace(0.0, scenario.t_final, int(math.ceil(scenario.t_final / input_step)) + 1)
    U = scenario.loop_inputs(loop.input_labels, t_in)
    xp0 = scenario.initial_plant_state()
    xc0 = ctrl.core.initial_state(measurement(xp0, scenario))
    x0 = np.concatenate([xp0, scenario.pose0 if scenario.target is not None else [], xc0])
    kwargs = dict(rtol=rtol, atol=atol, **(solve_ivp_kwargs or {}))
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
    if progress is not None:
        progress(T, T)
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
                                      nfev=calls[0]))


# --------------------------------------------------------------------------- sampled
def compiled_backend_reason() -> str | None:
    """Why the loop cannot run compiled (None: it can)."""
    if not numba_available():
        return "numba is not installed (or IBVT_CTRL_NO_NUMBA=1)"
    return None


def resolve_backend(backend: str, *, reference: bool = False) -> str:
    """The backend to run: ``"compiled"``, ``"numpy"`` or (``reference`` allowed)
    ``"reference"``; ``"auto"`` compiles where numba is installed."""
    allowed = BACKENDS if reference else BACKENDS[:3]
    if backend not in allowed:
        raise ValueError(f"backend = {backend!r} must be one of {allowed}")
    why = compiled_backend_reason()
    if backend == "compiled" and why is not None:
        raise ValueError(f"backend = 'compiled' is not available: {why}; use "
                         f"backend='numpy' or 'auto'")
    if backend == "auto":
        return "numpy" if why is not None else "compiled"
    return backend


def loop_function(fn, backend: str, *, parallel: bool = False):
    """The loop kernel ``fn`` as the backend runs it: compiled by numba, or the Python
    function itself (floating-point warnings off: a failing run is reported by status)."""
    if backend == "compiled":
        return compiled(fn, parallel=parallel)

    def run(*args):
        with np.errstate(all="ignore"):
            return fn(*args)

    run.signatures = True   # nothing to compile (see jit_warm_up)
    return run


def run_loop(loop, run, scenario: Scenario, core: ControllerCore):
    """One run of the loop on :class:`~ibvt_ctrl.sim.sampling.RunInputs` ``run``: the
    states, outputs and measured points, the rejected frames, the wall and compile times.
    Raises the engines' exception for a run that fails."""
    n = run.n_sub.size
    fixed = loop_constants(scenario, core)
    states = np.empty((n + 1, run.x0.size))
    outs = np.empty((n + 1, len(core.output_names)))
    measured = np.empty((n + 1, 3))
    fail = np.zeros(9 + core.layout.size + 6)

    def call(frames):
        return loop(run.x0, run.xc0, run.x0, run.exo_half, run.q_half, run.n_sub[:frames],
                    run.offsets, run.elapsed, run.dt_next, run.keep, run.camera_on,
                    run.delivered, run.source, run.noise, run.outlier, run.quantize,
                    run.latency, *fixed, states, outs, measured, fail)

    one = None
    # (the numpy backend's loop is the Python function itself: no py_func, no numba here)
    if getattr(loop, "py_func", None) is not None and loop is compiled(sampled_loop) \
            and PARALLEL_LOCK.acquire(blocking=False):
        one = _batch_of_one(run, fixed, states, outs, measured, fail)
    go = call if one is None else one
    try:
        jit = jit_warm_up(loop if one is None else one.loop, lambda: go(0))
        start = time.perf_counter()
        code, k, j, rejected = go(n)
        wall = time.perf_counter() - start
    finally:
        if one is not None:
            PARALLEL_LOCK.release()
    if code != 0:
        raise failure_exception(int(code), int(k), int(j), fail, run, scenario, core)
    return states, outs, measured, int(rejected), wall, jit


def _batch_of_one(run, fixed, states, outs, measured, fail):
    """``call(frames)`` running the compiled sampled loop on ``run`` as a batch of one
    through the parallel batch loop (:func:`~ibvt_ctrl.sim.loop.batch_loop`), its arrays
    with a leading axis of one and the argument types of the batch engine's call (one
    compiled specialization for both). The same run to the last bit
    (``tests/test_batch.py``), and 30–47 % less time in the loop than the direct call
    (300 s runs, one thread, interleaved with the commit before, 2026-12-24: robust-eso on
    the robot scenario 0.055–0.059 against 0.092 s, adaptive-eso 0.039–0.042 against
    0.076 s, kalman-vse 0.079–0.084 against 0.117 s; ``docs/performance.md``): numba
    compiles a parallel loop's body with no-alias arguments when it finds no aliasing. The
    caller holds :data:`PARALLEL_LOCK`."""
    from .loop import batch_loop

    prm, pitch, flags, cv, sd, fov, half_x, half_y, factor, world = fixed
    one_row = np.zeros(1, dtype=np.int64)

    def row(a, dtype=float):
        return np.ascontiguousarray(np.asarray(a, dtype=dtype)[None])

    head = (row(run.x0), row(run.xc0), row(run.exo_half), one_row, row(run.q_half), one_row)
    n_sub = row(run.n_sub, np.int64)
    body = (row(run.offsets, np.int64), row(run.elapsed), row(run.dt_next), row(run.keep),
            one_row, row(run.camera_on, np.bool_), row(run.delivered, np.bool_),
            row(run.source, np.int64), row(run.noise), row(run.outlier), one_row,
            row(run.quantize, np.bool_), row(run.latency), row(prm), row(pitch),
            row(flags, np.int64), row(cv), row(sd), row(fov, np.bool_), row(half_x),
            row(half_y), factor, world, states[None], outs[None], measured[None],
            fail[None])
    result = np.zeros((1, 4), dtype=np.int64)
    loop = compiled(batch_loop, parallel=True)

    def call(frames):
        loop(*head, np.ascontiguousarray(n_sub[:, :frames]), *body, result)
        return tuple(int(v) for v in result[0])

    call.loop = loop
    return call


def _simulate_sampled(scenario: Scenario, controller: str, options: ControllerOptions, *,
                      substeps: int | None = None, max_substep: float = 1e-3,
                      backend: str = "auto"):
    backend = resolve_backend(backend, reference=True)
    if backend == "reference" and scenario.camera_conditions.rendered:
        raise ValueError("backend = 'reference' runs the synthetic camera only; a rendered "
                         "camera (camera_conditions.rendered) runs on 'compiled' or 'numpy'")
    if backend == "reference":
        from .reference import simulate_reference

        return simulate_reference(scenario, controller, options, substeps=substeps,
                                  max_substep=max_substep)
    opts, n_sub = sampled_options(scenario, options, substeps, max_substep)
    core = ControllerCore(controller, scenario.controller_params, opts,
                          delta_bound=delta_bound(scenario))
    cond = scenario.camera_conditions
    loop = loop_function(sampled_loop, backend)
    frames = None
    if cond.rendered:
        from ..vision import Detector, Renderer
        from .rendered import run_rendered

        cam = scenario.params.camera
        renderer = Renderer(cam, cond.render)
        detector = Detector(cam, cond.detector, target_radius_m=cond.render.target_radius_m,
                            distortion_k1=cond.render.distortion_k1)
        run = prepare_run(scenario, core, n_sub, substeps, max_substep, init=False)
        states, outs, measured, rejected, wall, jit, frames = run_rendered(
            loop, run, scenario, core, renderer, detector)
    else:
        run = prepare_run(scenario, core, n_sub, substeps, max_substep)
        states, outs, measured, rejected, wall, jit = run_loop(loop, run, scenario, core)
    signals = sampled_signals(run.t, states, outs, scenario, core.output_names, measured)
    info = dict(period=scenario.dt, substeps=int(run.n_sub.max()) if run.n_sub.size else 0,
                derivative=core.derivative_estimate, eso_form=opts.eso_form,
                camera_ideal=not run.camera_on, frames=len(run.t),
                frames_lost=run.frames_lost, frames_rejected=rejected, backend=backend,
                jit_s=jit)
    if frames is not None:   # the rendered camera: what it saw and the detector found
        info.update(rendered=frames, frames_undetected=frames.n_lost,
                    render_s=frames.render_s, detect_s=frames.detect_s)
    return SimulationResult(t=run.t, signals=signals, scenario=scenario, controller=controller,
                            engine="sampled", wall_time_s=wall, info=info)


register_engine("python-control", _simulate_python_control)
register_engine("sampled", _simulate_sampled)
