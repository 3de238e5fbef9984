"""The batch engine: N sampled-data closed-loop runs at once, vectorized along a leading axis.

Each run is exactly the loop of the ``"sampled"`` engine (:mod:`.engines`): the
controller (:class:`~ibvt_ctrl.laws.controller.ControllerCore`) at the camera period, its
voltages held, the plant (:func:`~ibvt_ctrl.model.plant.plant_rhs`, eqs. 12–14)
integrated by classical RK4 with ``substeps`` steps per period. The batch engine calls
the same model and law functions with arrays of shape ``(N, ...)``, so every equation
still lives in one place; the runs differ in whatever their scenarios differ in: true
plant parameters, the controller's model parameters and gains, initial states,
references, exogenous signals (θ, ε, d̄), field-of-view check and steady-state window.

Parameters that differ between runs are stacked along the leading axis into stand-ins
for :class:`~ibvt_ctrl.params.Parameters` whose attributes broadcast against the
``(N, 2)`` vectors of the laws (scalars become ``(N,)`` where the laws use them with a
per-run scalar and ``(N, 1)`` where they scale a ``(N, 2)`` vector). Parameters shared
by every run are passed as they are. Runs whose controllers differ in the sgn boundary
layer width (a branch, not a number, in eq. 18) are simulated as separate groups and
merged back in order.

A run that fails (a state or signal not finite, the image point beyond the divergence
limit, the target lost) is taken out of the batch at that moment and reported in its
:class:`RunFailure` (time, signal, condition); the other runs go on, unchanged.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Callable, Sequence

import numpy as np

from .. import errors as _errors
from ..errors import SimulationError, SingularInteractionError, TargetLostError
from ..laws.controller import CONTROLLER_OUTPUTS, ControllerCore, ControllerOptions, LawTerms
from ..laws.eso import DiscreteESO
from ..model.camera import in_field_of_view
from ..model.plant import plant_rhs
from ..params import CameraParams, Parameters
from ..scenario import Scenario
from ..kernels import _numba, compiled, numba_available
from ..model.plant import plant_vector
from . import compiled as _compiled
from .integrators import rk4_stage_point, rk4_update
from .engines import (DIVERGENCE_IMAGE_FACTOR, _between_samples, _jit_warm_up, _check_controller_state,
                      _check_sample, _delta_bound, _half_step_inputs, _resolve_backend,
                      _sampled_setup, _sampled_signals, _world_rhs, compiled_backend_reason,
                      compiled_failure, measurement, register_engine)
from ..blocks.plant import PLANT_STATES
from ..blocks.world import WORLD_STATES
from .result import SimulationResult, window_metrics

__all__ = ["BATCH_METRICS", "KEEP_MODES", "RUN_STATUSES", "RunFailure", "BatchResult",
           "simulate_batch"]

#: What a batch keeps: per-run metrics only, or metrics and (decimated) traces.
KEEP_MODES = ("metrics", "traces")

#: Status of a run: finished, diverged (a signal not finite or beyond its limit), or the
#: target lost (left the image, or reached the horizon y <= 0).
RUN_STATUSES = ("ok", "diverged", "target_lost")

#: Per-run metrics, the definitions of :func:`~ibvt_ctrl.analysis.metrics.steady_state_metrics`
#: flattened: image error [px] over the steady-state window, voltages [V].
BATCH_METRICS = ("max_abs_error_px_x", "max_abs_error_px_y", "rms_error_px_x",
                 "rms_error_px_y", "max_abs_voltage_V", "max_abs_voltage_ss_V",
                 "voltage_total_variation_V", "steady_state_from_s")

_PARALLEL_LOCK = threading.Lock()

#: Default memory budget [bytes] of the block of exogenous samples held at a time.
DEFAULT_CHUNK_BYTES = 64 * 2**20


# --------------------------------------------------------------------------- failures
@dataclass(frozen=True)
class RunFailure:
    """Why and when one run of a batch stopped.

    Attributes
    ----------
    status : {"diverged", "target_lost"}
    error_type : str
        Name of the :mod:`ibvt_ctrl.errors` exception the sampled engine raises for it.
    condition : str
        The violated condition, in words.
    t : float
        Time [s] (the sample, or the RK4 substep start for a failure between samples).
    signal : str or None
        The signal that violated the condition.
    state : ndarray
        The run's plant (or controller) state at ``t``.
    """

    status: str
    error_type: str
    condition: str
    t: float
    signal: str | None
    state: np.ndarray = field(repr=False)

    @classmethod
    def from_exception(cls, exc: SimulationError) -> "RunFailure":
        lost = isinstance(exc, (TargetLostError, SingularInteractionError))
        return cls("target_lost" if lost else "diverged", type(exc).__name__, exc.condition,
                   exc.t, exc.signal, exc.state)

    def to_exception(self) -> SimulationError:
        """The exception the ``"sampled"`` engine would raise for this run."""
        cls = getattr(_errors, self.error_type, SimulationError)
        return cls(self.condition, t=self.t, state=self.state, signal=self.signal)

    def __str__(self) -> str:
        return str(self.to_exception())


# --------------------------------------------------------------------------- result
@dataclass(frozen=True)
class BatchResult:
    """Metrics, statuses and (optionally) traces of N closed-loop runs.

    Attributes
    ----------
    scenarios : tuple of Scenario
        The runs, in order.
    controller : str
    status : ndarray of str, shape (N,)
        One of :data:`RUN_STATUSES` per run.
    failures : tuple of (RunFailure or None)
        Why each failed run stopped; None for the runs that finished.
    metrics : dict of str to ndarray (N,)
        :data:`BATCH_METRICS`; NaN for a failed run (its ``status`` says why).
    t : ndarray (n_t,) or None
        Recorded sample times [s] (every ``decimate``-th sample) with ``keep="traces"``.
    states : ndarray (n_t, N, 6 or 9) or None
        Plant (and pose) states at ``t``; NaN after a run's failure.
    outputs : ndarray (n_t, N, len(CONTROLLER_OUTPUTS)) or None
        Controller outputs at ``t``; NaN after a run's failure.
    wall_time_s : float
        Wall-clock time of the simulation [s].
    info : dict
        Period, substeps, decimation, number of groups.
    """

    scenarios: tuple
    controller: str
    status: np.ndarray
    failures: tuple
    metrics: dict
    t: np.ndarray | None = None
    states: np.ndarray | None = None
    outputs: np.ndarray | None = None
    wall_time_s: float = 0.0
    info: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.scenarios)

    @property
    def ok(self) -> np.ndarray:
        """True for the runs that finished, shape (N,)."""
        return self.status == "ok"

    @property
    def fail_time_s(self) -> np.ndarray:
        """Failure time [s] per run; NaN for the runs with ``status == "ok"``."""
        return np.array([np.nan if f is None else f.t for f in self.failures])

    @property
    def fail_signal(self) -> tuple:
        """The signal that failed, per run (None for the runs that finished)."""
        return tuple(None if f is None else f.signal for f in self.failures)

    def run_metrics(self, i: int) -> dict:
        """Metrics of run ``i`` in the layout of
        :func:`~ibvt_ctrl.analysis.metrics.steady_state_metrics` (the keys it shares)."""
        self._check_index(i)
        if self.failures[i] is not None:
            raise self.failures[i].to_exception()
        m = {k: float(v[i]) for k, v in self.metrics.items()}
        return {"max_abs_error_px": {"x": m["max_abs_error_px_x"], "y": m["max_abs_error_px_y"]},
                "rms_error_px": {"x": m["rms_error_px_x"], "y": m["rms_error_px_y"]},
                "max_abs_voltage_V": m["max_abs_voltage_V"],
                "max_abs_voltage_ss_V": m["max_abs_voltage_ss_V"],
                "voltage_total_variation_V": m["voltage_total_variation_V"],
                "steady_state_from_s": m["steady_state_from_s"]}

    def run(self, i: int, *, upto_failure: bool = False) -> SimulationResult:
        """Run ``i`` as a :class:`SimulationResult` (needs ``keep="traces"``).

        Parameters
        ----------
        i : int
        upto_failure : bool
            For a failed run, return the samples recorded before the failure instead of
            raising its exception.

        Raises
        ------
        SimulationError
            Run ``i`` failed (and ``upto_failure`` is false): the exception the
            ``"sampled"`` engine raises for it.
        """
        self._check_index(i)
        if self.states is None:
            raise ValueError("this batch kept metrics only (keep='metrics'); simulate with "
                             "keep='traces' to get the runs' time histories")
        fail = self.failures[i]
        if fail is not None and not upto_failure:
            raise fail.to_exception()
        states, outs, t = self.states[:, i], self.outputs[:, i], self.t
        if fail is not None:  # the samples before the failure (NaN from there on)
            recorded = np.all(np.isfinite(states), axis=1) & np.all(np.isfinite(outs), axis=1)
            n_ok = int(np.argmin(recorded)) if not recorded.all() else len(t)
            states, outs, t = states[:n_ok], outs[:n_ok], t[:n_ok]
        sc = self.scenarios[i]
        signals = _sampled_signals(t, states, outs, sc)
        # The ideal camera (the only one a batch runs): the controller saw the true point.
        s_px = sc.params.camera.to_px(states[:, 0:2])
        signals["x_meas_px"], signals["y_meas_px"] = s_px[:, 0], s_px[:, 1]
        signals["image_ok"] = np.ones(len(t))
        return SimulationResult(t=t, signals=signals, scenario=sc,
                                controller=self.controller, engine="batch",
                                wall_time_s=self.wall_time_s / len(self), info=dict(self.info))

    def _check_index(self, i):
        if not (-len(self) <= i < len(self)):
            raise IndexError(f"run index {i} is out of range for a batch of {len(self)} runs")

    @classmethod
    def concatenate(cls, parts: Sequence["BatchResult"], order=None) -> "BatchResult":
        """One result from the results of several batches (same controller, horizon,
        period and keep mode), runs in the order of ``parts``; ``order[j]`` is the
        position in the merged result of the j-th run of the concatenation."""
        parts = list(parts)
        if not parts:
            raise ValueError("parts is empty; give at least one BatchResult")
        first = parts[0]
        for k, p in enumerate(parts[1:], 1):
            if p.controller != first.controller:
                raise ValueError(f"parts[{k}].controller = {p.controller!r} differs from "
                                 f"parts[0].controller = {first.controller!r}")
            if (p.states is None) != (first.states is None):
                raise ValueError(f"parts[{k}] and parts[0] differ in keep mode (traces)")
        n = sum(len(p) for p in parts)
        perm = np.arange(n) if order is None else np.asarray(order)
        inv = np.empty(n, dtype=int)
        inv[perm] = np.arange(n)

        def cat(arrays, axis=0):
            return np.concatenate(arrays, axis=axis).take(inv, axis=axis)

        scen = [s for p in parts for s in p.scenarios]
        fails = [f for p in parts for f in p.failures]
        traces = first.states is not None
        info = dict(first.info, n_parts=len(parts),
                    part_wall_times_s=[p.wall_time_s for p in parts])
        return cls(scenarios=tuple(scen[j] for j in inv), controller=first.controller,
                   status=cat([p.status for p in parts]),
                   failures=tuple(fails[j] for j in inv),
                   metrics={k: cat([p.metrics[k] for p in parts]) for k in BATCH_METRICS},
                   t=first.t, states=cat([p.states for p in parts], 1) if traces else None,
                   outputs=cat([p.outputs for p in parts], 1) if traces else None,
                   wall_time_s=sum(p.wall_time_s for p in parts), info=info)


# --------------------------------------------------------------------------- stacking
def _same(a, b) -> bool:
    if a is b:
        return True
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)
                and a.shape == b.shape and bool(np.array_equal(a, b)))
    try:
        return bool(a == b)
    except (TypeError, ValueError):
        return False


def _all_same(values) -> bool:
    return all(_same(v, values[0]) for v in values[1:])


def _per_run(values, column: bool = False):
    """Per-run values along a leading axis: ``(N,)`` (``(N, 1)`` with ``column``) for
    scalars, ``(N, ...)`` for arrays; the common value itself where every run has the
    same one (shared values broadcast, and keep the unbatched fast paths)."""
    if _all_same(values):
        return values[0]
    arr = np.stack([np.asarray(v, dtype=float) for v in values])
    return arr[:, None] if column and arr.ndim == 1 else arr


class _CameraStack:
    """Per-run :class:`CameraParams`: λ, h as (N,); pixel pitch (N, 1); half extent (N, 2)."""

    to_px = CameraParams.to_px
    from_px = CameraParams.from_px
    depth = CameraParams.depth
    focal_length_px = CameraParams.focal_length_px

    def __init__(self, cams):
        self.focal_length = _per_run([c.focal_length for c in cams])
        self.height = _per_run([c.height for c in cams])
        self.pixel_pitch = _per_run([c.pixel_pitch for c in cams], column=True)
        self.half_extent = _per_run([c.half_extent for c in cams])
        self.resolution = cams[0].resolution  # used in messages only


class _RobotStack:
    """Per-run :class:`RobotParams`: matrices (N, 2, 2), scalars (N,)."""

    def __init__(self, robots):
        self.M_matrix = _per_run([r.M_matrix for r in robots])
        self.B_matrix = _per_run([r.B_matrix for r in robots])
        self.J_bar_matrix = _per_run([r.J_bar_matrix for r in robots])
        self.coriolis_coeff = _per_run([r.coriolis_coeff for r in robots])
        self.wheel_radius = _per_run([r.wheel_radius for r in robots])
        self.half_width = _per_run([r.half_width for r in robots])


class _MotorStack:
    """Per-run :class:`MotorParams`: diagonals (N, 2)."""

    def __init__(self, motors):
        self.R, self.K1, self.K2 = (_per_run([m.diagonals[k] for m in motors]) for k in range(3))
        self.diagonals = (self.R, self.K1, self.K2)


class _GainStack:
    """Per-run :class:`GainParams`: matrices (N, 2, 2), scalars (N, 1); the sgn boundary
    layer must be common (it selects sgn or tanh in eq. 18)."""

    def __init__(self, gains):
        widths = {g.sgn_boundary_layer for g in gains}
        if len(widths) != 1:
            raise ValueError(f"runs of one group must share gains.sgn_boundary_layer; got "
                             f"{sorted(widths)}")
        self.sgn_boundary_layer = widths.pop()
        self._matrices = {n: _per_run([g.matrix(n) for g in gains])
                          for n in ("Gamma1", "Gamma2", "Gamma3", "W")}
        for name in ("sigma", "rho1", "rho2", "derivative_filter_tc"):
            setattr(self, name, _per_run([getattr(g, name) for g in gains], column=True))

    def matrix(self, name: str) -> np.ndarray:
        return self._matrices[name]


_STACKS = {"camera": _CameraStack, "robot": _RobotStack, "motor": _MotorStack,
           "gains": _GainStack}


def _stack_parameters(params: Sequence[Parameters]):
    """One Parameters-like object for N runs: the shared object itself where every run
    has the same one, a stack where they differ."""
    if _all_same(params):
        return params[0]
    parts = {}
    for name, stack in _STACKS.items():
        objs = [getattr(p, name) for p in params]
        parts[name] = objs[0] if _all_same(objs) else stack(objs)
    return SimpleNamespace(**parts)


class _ESOStack:
    """Per-run :class:`DiscreteESO` (same form and period): gains (N, 1); ``Ad``, ``Bd``
    as (2, 2, N, 1) so that ``Ad[i, j]`` is a per-run column. Its ``correct`` and
    ``predict`` are DiscreteESO's own."""

    correct = DiscreteESO.correct
    predict = DiscreteESO.predict

    def __init__(self, esos):
        self.form = esos[0].form
        self.period = esos[0].period
        col = lambda name: np.array([getattr(e, name) for e in esos])[:, None]
        self.rho, self.l1, self.l2 = col("rho"), col("l1"), col("l2")
        self.Ad = np.stack([e.Ad for e in esos], axis=-1)[..., None]
        self.Bd = np.stack([e.Bd for e in esos], axis=-1)[..., None]


def _stack_controller(name: str, params: Sequence[Parameters], bounds, options, cache=None):
    """One ControllerCore for N runs: built per distinct (model parameters, δ bound) and
    its per-run attributes stacked along the leading axis. ``cache`` (a dict) keeps the
    per-distinct cores between calls."""
    cache = {} if cache is None else cache
    keys = [(p, None if b is None else tuple(np.asarray(b, dtype=float)))
            for p, b in zip(params, bounds)]
    reps, index = _distinct(keys)
    for i in reps:
        if keys[i] not in cache:
            cache[keys[i]] = ControllerCore(name, params[i], options, delta_bound=bounds[i])
    cores = [cache[keys[i]] for i in reps]
    if len(cores) == 1:
        return cores[0]
    stacked = ControllerCore(name, params[0], options, delta_bound=bounds[0])
    for attr in list(vars(stacked)):
        values = [vars(c)[attr] for c in cores]
        if _all_same(values):
            continue
        if attr == "params":
            setattr(stacked, attr, _stack_parameters(list(params)))
        elif all(isinstance(v, DiscreteESO) for v in values):
            setattr(stacked, attr, _ESOStack([values[j] for j in index]))
        elif all(isinstance(v, np.ndarray) for v in values):
            setattr(stacked, attr, np.stack(values)[index])
        elif all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            setattr(stacked, attr, np.asarray(values, dtype=float)[index][:, None])
        else:
            raise TypeError(f"cannot stack ControllerCore.{attr} across runs: "
                            f"{sorted({type(v).__name__ for v in values})}")
    return stacked


# --------------------------------------------------------------------------- exogenous
def _distinct(keys):
    """Indices of the distinct keys (first occurrence order) and each item's group."""
    first, index = {}, np.empty(len(keys), dtype=int)
    for i, key in enumerate(keys):
        index[i] = first.setdefault(key, len(first))
    reps = [0] * len(first)
    for i in range(len(keys) - 1, -1, -1):
        reps[index[i]] = i
    return reps, index


def _exo_key(sc: Scenario):
    return (sc.theta, sc.eps, sc.d_bar, sc.d_reading,
            sc.params.motor if sc.d_reading == "voltage" else None)


# --------------------------------------------------------------------------- the loop
def _rk4(f, x, u, stage_inputs, h):
    """One classical RK4 step of ``ẋ = f(x, u, inputs)`` with u held; ``stage_inputs`` at
    the start, middle and end of the step (the same arithmetic as the sampled engine)."""
    a, m, b = stage_inputs
    k1 = f(x, u, a)
    k2 = f(rk4_stage_point(x, k1, h / 2), u, m)
    k3 = f(rk4_stage_point(x, k2, h / 2), u, m)
    k4 = f(rk4_stage_point(x, k3, h), u, b)
    return rk4_update(x, k1, k2, k3, k4, h)


class _Group:
    """The runs of one group still being simulated, and everything stacked for them."""

    def __init__(self, scenarios, controller, opts):
        self.scenarios = scenarios
        self.controller = controller
        self.opts = opts
        self.world = scenarios[0].target is not None
        self.active = np.arange(len(scenarios))
        self.bounds = [_delta_bound(sc) for sc in scenarios]
        self.fov = np.array([sc.fov_check for sc in scenarios])
        self.t_ss = np.array([sc.steady_state_start for sc in scenarios])
        self.sd_px = np.array([sc.sd_px for sc in scenarios])
        self.core_cache = {}
        self.rebuild()

    def rebuild(self):
        runs = [self.scenarios[i] for i in self.active]
        self.plant = _stack_parameters([sc.params for sc in runs])
        self.core = _stack_controller(self.controller, [sc.controller_params for sc in runs],
                                      [self.bounds[i] for i in self.active], self.opts,
                                      self.core_cache)
        cam = self.plant.camera
        self.meas_src = SimpleNamespace(params=SimpleNamespace(camera=cam),
                                        sd=np.stack([sc.sd for sc in runs]))
        half = np.stack([sc.params.camera.half_extent for sc in runs])
        self.half_extent, self.fov_a = half, self.fov[self.active]
        self.t_ss_a, self.sd_px_a = self.t_ss[self.active], self.sd_px[self.active]

    def rhs(self, plant):
        if self.world:
            return lambda x, u, inp: _world_rhs(x, u, inp[0], inp[1], plant)
        return lambda x, u, inp: plant_rhs(x, u, inp[0], plant)

    def measurement(self, x):
        return measurement(x[:, :6], self.meas_src)


def _simulate_group(scenarios, controller, opts, n_sub, keep, decimate, progress,
                    chunk_bytes, failures, metrics, traces, positions):
    """Simulate one group in place: fill ``failures``, ``metrics`` and ``traces`` at the
    batch ``positions`` of its runs."""
    sc0 = scenarios[0]
    Ts = sc0.dt
    n = int(round(sc0.t_final / Ts))
    h = Ts / n_sub
    N = len(scenarios)
    g = _Group(scenarios, controller, opts)
    world = g.world
    names = PLANT_STATES + (WORLD_STATES if world else ())
    x = np.stack([np.concatenate([sc.initial_plant_state(), sc.pose0 if world else []])
                  for sc in scenarios])

    # Exogenous inputs on the half-step grid, one evaluation per distinct signal set.
    exo_reps, exo_idx = _distinct([_exo_key(sc) for sc in scenarios])
    if world:
        tgt_reps, tgt_idx = _distinct([sc.target for sc in scenarios])
    per_run_inputs = world or len(exo_reps) > 1
    width = N if per_run_inputs else 1
    steps_per_chunk = max(1, min(n, int(chunk_bytes // (2 * n_sub * width * 8 * 8))))

    # Streaming metrics (definitions of analysis.metrics.steady_state_metrics).
    acc = {k: np.zeros(N) for k in ("ex", "ey", "sx", "sy", "cnt", "u_all", "u_ss", "tv")}
    u_prev = np.zeros((N, 2))
    prev_in = np.zeros(N, dtype=bool)

    def fail(rows, excs):
        for r, exc in zip(rows, excs):
            failures[positions[g.active[r]]] = RunFailure.from_exception(exc)
        keep_rows = np.ones(len(g.active), dtype=bool)
        keep_rows[list(rows)] = False
        g.active = g.active[keep_rows]
        if len(g.active):
            g.rebuild()
        return keep_rows

    def row_errors(rows_fn, rows):
        """Run ``rows_fn(r)`` for each row; the rows that raise and their exceptions."""
        bad, excs = [], []
        for r in rows:
            try:
                rows_fn(r)
            except (SimulationError, np.linalg.LinAlgError) as exc:
                bad.append(r)
                excs.append(exc)
        return bad, excs

    def chunk_inputs(k0, k1):
        lo, hi = 2 * k0 * n_sub, 2 * k1 * n_sub
        t_half = np.arange(lo, hi + 1) * (h / 2)
        exo = np.stack([scenarios[i].exogenous(t_half) for i in exo_reps], axis=1)
        q = (np.stack([scenarios[i].target.velocity(t_half) for i in tgt_reps], axis=1)
             if world else None)
        return lo, exo, q

    def gather(exo_u, q_u):
        if not per_run_inputs:
            return exo_u[:, 0], None
        exo = exo_u[:, exo_idx[g.active]]
        return exo, (q_u[:, tgt_idx[g.active]] if world else None)

    as_failure = _controller_failure

    def controller_failures(tk, x, row_call):
        """After the stacked controller raised: call ``row_call(core, r)`` with each
        run's own ControllerCore, fail the runs that raise; the rows kept, or None."""
        def one(r):
            run = g.active[r]
            row_call(ControllerCore(controller, scenarios[run].controller_params, opts,
                                    delta_bound=g.bounds[run]), r)
        bad, excs = row_errors(one, range(len(g.active)))
        if not bad:
            return None
        return fail(bad, [as_failure(e, tk, x[r]) for r, e in zip(bad, excs)])

    meas0 = g.measurement(x)
    try:
        xc = g.core.initial_state(meas0)
    except (SimulationError, np.linalg.LinAlgError):
        keep_rows = controller_failures(0.0, x, lambda core, r: core.initial_state(meas0[r]))
        if keep_rows is None:
            raise
        x = x[keep_rows]
        xc = (g.core.initial_state(g.measurement(x)) if len(g.active)
              else np.zeros((0, len(g.core.state_names))))

    report_every = max(1, n // 100)
    start = time.perf_counter()
    k0 = 0
    lo, exo_u, q_u = chunk_inputs(0, min(n, steps_per_chunk))
    exo_c, q_c = gather(exo_u, q_u)
    k_end = min(n, steps_per_chunk)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for k in range(n + 1):
            if not len(g.active):
                break
            tk = k * Ts
            # ---- sample check (vectorized screen; the sampled engine's check classifies)
            s = x[:, 0:2]
            screen = ~np.all(np.isfinite(x), axis=1) | ~(s[:, 1] > 0.0)
            screen |= g.fov_a & ~in_field_of_view(s, SimpleNamespace(half_extent=g.half_extent))
            screen |= ~g.fov_a & np.any(np.abs(s) > DIVERGENCE_IMAGE_FACTOR * g.half_extent, axis=1)
            if screen.any():
                bad, excs = row_errors(
                    lambda r: _check_sample(tk, x[r], names,
                                            scenarios[g.active[r]].params.camera,
                                            bool(g.fov_a[r])),
                    np.flatnonzero(screen))
                if bad:
                    keep_rows = fail(bad, excs)
                    x, xc = x[keep_rows], xc[keep_rows]
                    if per_run_inputs:
                        exo_c, q_c = gather(exo_u, q_u)
                if not len(g.active):
                    break
            # ---- controller
            meas = g.measurement(x)
            try:
                terms = g.core.evaluate(xc, meas)
            except (SimulationError, np.linalg.LinAlgError):
                keep_rows = controller_failures(
                    tk, x, lambda core, r: core.evaluate(xc[r], meas[r]))
                if keep_rows is None:
                    raise
                x, xc, meas = x[keep_rows], xc[keep_rows], meas[keep_rows]
                if per_run_inputs:
                    exo_c, q_c = gather(exo_u, q_u)
                if not len(g.active):
                    break
                terms = g.core.evaluate(xc, meas)
            out = g.core.outputs(xc, terms)
            # ---- record
            a = positions[g.active]
            if traces is not None and k % decimate == 0:
                traces["states"][k // decimate, a] = x
                traces["outputs"][k // decimate, a] = out
            e = g.plant.camera.to_px(x[:, 0:2]) - g.sd_px_a
            u = out[:, 0:2]
            ga = g.active
            absu = np.max(np.abs(u), axis=1)
            acc["u_all"][ga] = np.maximum(acc["u_all"][ga], absu)
            w = tk >= g.t_ss_a - 1e-12
            if w.any():
                wa = ga[w]
                ew = e[w]
                acc["ex"][wa] = np.maximum(acc["ex"][wa], np.abs(ew[:, 0]))
                acc["ey"][wa] = np.maximum(acc["ey"][wa], np.abs(ew[:, 1]))
                acc["sx"][wa] += ew[:, 0] ** 2
                acc["sy"][wa] += ew[:, 1] ** 2
                acc["cnt"][wa] += 1
                acc["u_ss"][wa] = np.maximum(acc["u_ss"][wa], absu[w])
                both = w & prev_in[ga]
                if both.any():
                    ba = ga[both]
                    acc["tv"][ba] += np.sum(np.abs(u[both] - u_prev[ba]), axis=1)
            u_prev[ga] = u
            prev_in[ga] = w
            if k == n:
                break
            # ---- controller state check and update
            bad_c = ~np.all(np.isfinite(xc), axis=1)
            if bad_c.any():
                bad, excs = row_errors(
                    lambda r: _check_controller_state(tk, xc[r], g.core.state_names),
                    np.flatnonzero(bad_c))
                keep_rows = fail(bad, excs)
                x, xc, meas = x[keep_rows], xc[keep_rows], meas[keep_rows]
                terms = LawTerms(*(f[keep_rows] for f in terms))
                if per_run_inputs:
                    exo_c, q_c = gather(exo_u, q_u)
                if not len(g.active):
                    break
            xc = g.core.next_state(xc, meas, terms)
            u = terms.u
            # ---- plant: n_sub RK4 steps with u held
            if progress is not None and k % report_every == 0:
                progress(k, n)
            if k >= k_end:
                k0, k_end = k, min(n, k + steps_per_chunk)
                lo, exo_u, q_u = chunk_inputs(k0, k_end)
                exo_c, q_c = gather(exo_u, q_u)
            base = 2 * k * n_sub - lo
            f = g.rhs(g.plant)
            j = 0
            while j < n_sub:
                i = base + 2 * j
                t0 = tk + j * h
                stage = [(exo_c[i + d], None if q_c is None else q_c[i + d]) for d in (0, 1, 2)]
                try:
                    x = _rk4(f, x, u, stage, h)
                    j += 1
                    continue
                except SimulationError:
                    pass
                # One run left the model's domain between samples: find it, take it out
                # and redo this substep for the others.
                def one(r):
                    sc = scenarios[g.active[r]]
                    st = [(a if not per_run_inputs else a[r:r + 1],
                           None if q is None else q[r:r + 1]) for a, q in stage]
                    _rk4(g.rhs(sc.params), x[r:r + 1], u[r:r + 1], st, h)
                bad, excs = row_errors(one, range(len(g.active)))
                if not bad:
                    raise
                keep_rows = fail(bad, [_between_samples(e, t0, x[r]) for r, e in zip(bad, excs)])
                x, xc, u = x[keep_rows], xc[keep_rows], u[keep_rows]
                if per_run_inputs:
                    exo_c, q_c = gather(exo_u, q_u)
                if not len(g.active):
                    break
                f = g.rhs(g.plant)
            if not len(g.active):
                break
    if progress is not None:
        progress(n, n)
    wall = time.perf_counter() - start
    for r in range(N):
        pos = positions[r]
        if failures[pos] is not None:
            continue
        cnt = acc["cnt"][r]
        metrics["max_abs_error_px_x"][pos] = acc["ex"][r]
        metrics["max_abs_error_px_y"][pos] = acc["ey"][r]
        metrics["rms_error_px_x"][pos] = math.sqrt(acc["sx"][r] / cnt)
        metrics["rms_error_px_y"][pos] = math.sqrt(acc["sy"][r] / cnt)
        metrics["max_abs_voltage_V"][pos] = acc["u_all"][r]
        metrics["max_abs_voltage_ss_V"][pos] = acc["u_ss"][r]
        metrics["voltage_total_variation_V"][pos] = acc["tv"][r]
    return wall


def _controller_failure(exc, t, state) -> SimulationError:
    """What the controller raised at ``t`` [s] (a SimulationError, or numpy's
    LinAlgError for a singular J), as the failure of the run at plant state ``state``."""
    if isinstance(exc, SimulationError):
        return type(exc)(exc.condition, t=t, state=state, signal=exc.signal)
    return SingularInteractionError(f"controller: {exc} (J = T J̄ singular)", t=t,
                                    state=state, signal="x, y")


def _core_key(sc: Scenario):
    """Runs with equal keys share one ControllerCore: the model and the true δ bound."""
    bound = _delta_bound(sc)
    return (sc.controller_params, None if bound is None
            else tuple(np.asarray(bound, dtype=float)))


def _simulate_compiled(runs, controller, opts, n_sub, keep, decimate, progress, chunk_bytes,
                       failures, metrics, traces, threads):
    """All runs by the compiled loop (:func:`.compiled.batch_loop`), in chunks of runs
    that fit ``chunk_bytes``, the runs of a chunk spread over numba's threads. Fills
    ``failures``, ``metrics`` and ``traces`` in place; returns the wall time and the
    one-off compile (or cache load) time [s]."""
    numba = _numba()

    sc0 = runs[0]
    Ts = sc0.dt
    n = int(round(sc0.t_final / Ts))
    N = len(runs)
    world = sc0.target is not None
    nx = 9 if world else 6
    n_half = 2 * n * n_sub + 1
    cores, vectors = {}, {}
    for sc in runs:
        key = _core_key(sc)
        if key not in cores:
            cores[key] = ControllerCore(controller, sc.controller_params, opts,
                                        delta_bound=_delta_bound(sc))
            vectors[key] = _compiled.controller_vectors(cores[key])
    n_c = len(next(iter(cores.values())).state_names)
    trace_bytes = (n + 1) * (nx + _compiled.N_OUTPUTS) * 8
    exo_bytes = n_half * 8 * 8
    per_chunk = int(max(1, min(N, chunk_bytes // (trace_bytes + exo_bytes))))
    t = np.arange(n + 1) * Ts
    # numba's thread pool takes one caller at a time: a batch that finds it busy (another
    # thread of a thread-pool sweep) or is asked for one thread runs its runs in turn.
    parallel = threads != 1 and _PARALLEL_LOCK.acquire(blocking=False)
    wall = jit = 0.0
    old_threads = None
    try:
        loop = compiled(_compiled.batch_loop, parallel=parallel)
        if parallel and threads is not None:
            old_threads = numba.get_num_threads()
            numba.set_num_threads(int(threads))
        for lo in range(0, N, per_chunk):
            chunk = list(range(lo, min(N, lo + per_chunk)))
            R = len(chunk)
            x0 = np.zeros((R, nx))
            xc0 = np.zeros((R, n_c))
            flags = np.zeros((R, len(_compiled.CONTROLLER_FLAGS)), dtype=np.int64)
            cv = np.zeros((R, vectors[next(iter(vectors))][1].size))
            prm = np.zeros((R, 17))
            sd = np.zeros((R, 2))
            fov = np.zeros(R, dtype=np.bool_)
            half = np.zeros((R, 2))
            started = np.ones(R, dtype=bool)
            exo_keys, exo_idx = _distinct([_exo_key(runs[i]) for i in chunk])
            if world:
                tgt_keys, q_idx = _distinct([runs[i].target for i in chunk])
            else:
                tgt_keys, q_idx = [0], np.zeros(R, dtype=np.int64)
            exo_all = np.empty((len(exo_keys), n_half, 6))
            q_all = np.zeros((len(tgt_keys), n_half, 2))
            for a, rep in enumerate(exo_keys):
                exo_all[a], q = _half_step_inputs(runs[chunk[rep]], n, n_sub)
            if world:
                for a, rep in enumerate(tgt_keys):
                    q_all[a] = _half_step_inputs(runs[chunk[rep]], n, n_sub)[1]
            for r, i in enumerate(chunk):
                sc = runs[i]
                key = _core_key(sc)
                x0[r] = np.concatenate([sc.initial_plant_state(), sc.pose0 if world else []])
                try:
                    xc0[r] = cores[key].initial_state(measurement(x0[r, :6], sc))
                except (SimulationError, np.linalg.LinAlgError) as exc:
                    failures[i] = RunFailure.from_exception(_controller_failure(exc, 0.0, x0[r]))
                    started[r] = False
                flags[r], cv[r] = vectors[key]
                prm[r] = plant_vector(sc.params)
                sd[r] = sc.sd
                fov[r] = sc.fov_check
                half[r] = sc.params.camera.half_extent
            states = np.full((R, n + 1, nx), np.nan)
            outs = np.full((R, n + 1, _compiled.N_OUTPUTS), np.nan)
            fail_x, fail_xc, fail_u = np.zeros((R, 9)), np.zeros((R, n_c)), np.zeros((R, 2))
            result = np.zeros((R, 3), dtype=np.int64)
            sel = np.flatnonzero(started)
            start = time.perf_counter()
            if sel.size:
                # (every run started, the usual case: the arrays themselves, no copies)
                sub = ((lambda a: a) if sel.size == R
                       else (lambda a: np.ascontiguousarray(a[sel])))
                st_s, ou_s = sub(states), sub(outs)
                fx_s, fxc_s, fu_s, res_s = sub(fail_x), sub(fail_xc), sub(fail_u), sub(result)
                head = (sub(x0), sub(xc0), exo_all, sub(exo_idx.astype(np.int64)), q_all,
                        sub(np.asarray(q_idx, dtype=np.int64)))
                tail = (n_sub, Ts, sub(prm), sub(flags), sub(cv), sub(sd), sub(fov),
                        sub(half[:, 0]), sub(half[:, 1]), DIVERGENCE_IMAGE_FACTOR, world, st_s,
                        ou_s, fx_s, fxc_s, fu_s, res_s)
                jit += _jit_warm_up(loop, lambda: loop(*head, 0, *tail))
                start = time.perf_counter()
                loop(*head, n, *tail)
                if sel.size != R:
                    states[sel], outs[sel] = st_s, ou_s
                    fail_x[sel], fail_xc[sel], fail_u[sel] = fx_s, fxc_s, fu_s
                    result[sel] = res_s
            wall += time.perf_counter() - start
            ok = started.copy()
            for r, i in enumerate(chunk):
                code, kf, jf = (int(v) for v in result[r])
                if not started[r] or code == 0:
                    continue
                ok[r] = False
                sc = runs[i]
                key = _core_key(sc)
                exo_half, q_half = exo_all[exo_idx[r]], q_all[q_idx[r]]
                exc = compiled_failure(code, kf, jf, fail_x[r], fail_xc[r], fail_u[r], sc,
                                       cores[key], n_sub, exo_half, q_half)
                if not isinstance(exc, SimulationError):   # numpy's LinAlgError
                    exc = _controller_failure(exc, kf * Ts, fail_x[r, :nx])
                failures[i] = RunFailure.from_exception(exc)
            pos = np.asarray(chunk)
            if ok.any():
                okr = np.flatnonzero(ok)
                pitch = np.array([runs[i].params.camera.pixel_pitch for i in pos[okr]])
                sd_px = np.array([runs[i].sd_px for i in pos[okr]])
                e_px = states[okr][:, :, 0:2] / pitch[:, None, None] - sd_px[:, None, :]
                m = window_metrics(t, e_px, outs[okr][:, :, 0:2],
                                   np.array([runs[i].steady_state_start for i in pos[okr]]))
                for name, values in m.items():
                    metrics[name][pos[okr]] = values
            if traces is not None:
                traces["states"][:, pos] = np.swapaxes(states[:, ::decimate], 0, 1)
                traces["outputs"][:, pos] = np.swapaxes(outs[:, ::decimate], 0, 1)
            if progress is not None:
                progress(int(n * (chunk[-1] + 1) // N), n)
    finally:
        if parallel:
            if old_threads is not None:
                numba.set_num_threads(old_threads)
            _PARALLEL_LOCK.release()
    return wall, jit


def _check_batch(scenarios) -> list:
    if isinstance(scenarios, Scenario):
        return [scenarios]
    try:
        runs = list(scenarios)
    except TypeError:
        raise ValueError(f"scenarios = {scenarios!r} must be a Scenario or a sequence of "
                         f"Scenarios") from None
    if not runs:
        raise ValueError("scenarios is empty; give at least one Scenario")
    for i, sc in enumerate(runs):
        if not isinstance(sc, Scenario):
            raise ValueError(f"scenarios[{i}] = {sc!r} must be a Scenario")
        if not sc.camera_conditions.ideal:
            raise ValueError(f"scenarios[{i}].camera_conditions = {sc.camera_conditions!r} is "
                             f"not the ideal camera; the batch engine runs ideal cameras only "
                             f"(use engine='sampled' for noise, latency, jitter, lost frames)")
    first = runs[0]
    for i, sc in enumerate(runs[1:], 1):
        for name in ("t_final", "dt"):
            if getattr(sc, name) != getattr(first, name):
                raise ValueError(f"scenarios[{i}].{name} = {getattr(sc, name)!r} differs from "
                                 f"scenarios[0].{name} = {getattr(first, name)!r}; the runs "
                                 f"of one batch must share t_final, dt and the controller "
                                 f"period")
        if (sc.target is None) != (first.target is None):
            kind = lambda s: "a world-frame target" if s.target is not None else "no target"
            raise ValueError(f"scenarios[{i}].target: {kind(sc)}, but scenarios[0] has "
                             f"{kind(first)}; a batch is all world-frame or all image-space")
    return runs


def simulate_batch(scenarios: Sequence[Scenario] | Scenario, controller: str = "adaptive-eso",
                   *, options: ControllerOptions | None = None, keep: str = "metrics",
                   decimate: int = 1, substeps: int | None = None, max_substep: float = 1e-3,
                   progress: Callable[[int, int], None] | None = None,
                   chunk_bytes: int = DEFAULT_CHUNK_BYTES, backend: str = "auto",
                   threads: int | None = None) -> BatchResult:
    """Simulate N sampled-data closed-loop runs at once (the ``"sampled"`` engine's loop,
    vectorized along a leading axis).

    Parameters
    ----------
    scenarios : Scenario or sequence of Scenario
        One per run. They may differ in anything but ``t_final`` and ``dt`` (which set
        the common time grid and controller period) and in being world-frame or not.
    controller : {"adaptive-eso", "backstepping"}
    options : ControllerOptions, optional
        Common to every run; the period is ``dt`` (as in the ``"sampled"`` engine).
    keep : {"metrics", "traces"}
        ``"metrics"`` (default): per-run metrics and statuses only, memory O(N).
        ``"traces"``: also the states and controller outputs of every ``decimate``-th
        sample, memory ``(n/decimate) · N · 23 · 8`` bytes.
    decimate : int
        Record every ``decimate``-th sample (``keep="traces"``); samples 0, d, 2d, ...
    substeps, max_substep
        RK4 substeps per period, as in the ``"sampled"`` engine (default: steps of at
        most 1 ms).
    progress : callable ``(steps_done, steps_total)``, optional
        Called from time to time with the number of controller periods simulated.
    chunk_bytes : int
        Memory budget [bytes] of the exogenous samples (and, compiled, the full-rate
        traces of the runs of one chunk) held at a time.
    backend : {"auto", "compiled", "numpy"}
        ``"compiled"``: each run by the compiled loop (:mod:`.compiled`, numba), the runs
        spread over threads; ``"numpy"``: the runs vectorized in numpy along a leading
        axis; ``"auto"`` (default): compiled when numba is installed.
    threads : int, optional
        Threads of the compiled backend (default: numba's, one per CPU).

    Returns
    -------
    BatchResult

    Raises
    ------
    ValueError
        Bad input: the message names the field, its value and what is allowed. A run
        that fails does not raise: it is reported in ``status`` and ``failures``.
    """
    runs = _check_batch(scenarios)
    if keep not in KEEP_MODES:
        raise ValueError(f"keep = {keep!r} must be one of {KEEP_MODES}")
    if isinstance(decimate, bool) or not isinstance(decimate, (int, np.integer)) or decimate < 1:
        raise ValueError(f"decimate = {decimate!r} must be an integer >= 1")
    chunk_bytes = int(chunk_bytes)
    if chunk_bytes < 1:
        raise ValueError(f"chunk_bytes = {chunk_bytes!r} must be >= 1")
    options = options or ControllerOptions()
    opts, n_sub = _sampled_setup(runs[0], options, substeps, max_substep)
    probe = ControllerCore(controller, runs[0].controller_params, opts)  # validates the name
    if probe.vse:
        raise ValueError(f"controller = {controller!r}: its Kalman filter (filterpy) runs one "
                         f"run at a time; use engine='sampled' (or run_sweep over processes)")
    N = len(runs)
    Ts = runs[0].dt
    n = int(round(runs[0].t_final / Ts))
    world = runs[0].target is not None
    failures = [None] * N
    metrics = {k: np.full(N, np.nan) for k in BATCH_METRICS}
    metrics["steady_state_from_s"] = np.array([sc.steady_state_start for sc in runs])
    traces = None
    if keep == "traces":
        n_t = n // decimate + 1
        nx = 9 if world else 6
        traces = {"states": np.full((n_t, N, nx), np.nan),
                  "outputs": np.full((n_t, N, len(CONTROLLER_OUTPUTS)), np.nan)}
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int)
                                or threads < 1):
        raise ValueError(f"threads = {threads!r} must be None or an integer >= 1")
    if threads is not None and threads > 1 and numba_available():
        import numba

        if threads > numba.config.NUMBA_NUM_THREADS:
            raise ValueError(f"threads = {threads!r} must be at most "
                             f"{numba.config.NUMBA_NUM_THREADS} (numba's threads on this "
                             f"machine, NUMBA_NUM_THREADS)")
    use_compiled = _resolve_backend(backend, [compiled_backend_reason(runs[0], controller)])
    group_of = np.zeros(N, dtype=int)
    jit = 0.0
    if use_compiled:
        wall, jit = _simulate_compiled(runs, controller, opts, n_sub, keep, decimate, progress,
                                  chunk_bytes, failures, metrics, traces, threads)
    else:
        # Groups: runs whose controllers share the sgn boundary layer (eq. 18 branches on it).
        _, group_of = _distinct([sc.controller_params.gains.sgn_boundary_layer for sc in runs])
        start = time.perf_counter()
        for gid in range(int(group_of.max()) + 1):
            positions = np.flatnonzero(group_of == gid)
            _simulate_group([runs[i] for i in positions], controller, opts, n_sub, keep,
                            decimate, progress, chunk_bytes, failures, metrics, traces,
                            positions)
        wall = time.perf_counter() - start
    status = np.array(["ok" if f is None else f.status for f in failures], dtype="<U11")
    return BatchResult(
        scenarios=tuple(runs), controller=controller, status=status, failures=tuple(failures),
        metrics=metrics,
        t=None if traces is None else np.arange(0, n + 1, decimate) * Ts,
        states=None if traces is None else traces["states"],
        outputs=None if traces is None else traces["outputs"],
        wall_time_s=wall,
        info=dict(period=Ts, substeps=n_sub, decimate=decimate, keep=keep,
                  groups=int(group_of.max()) + 1, eso_form=opts.eso_form,
                  derivative=opts.derivative or "backward",
                  backend="compiled" if use_compiled else "numpy", jit_s=jit))


def _simulate_batch_engine(scenario: Scenario, controller: str, options: ControllerOptions,
                           **kwargs) -> SimulationResult:
    """``simulate(..., engine="batch")``: a batch of one, returned like the others."""
    res = simulate_batch([scenario], controller, options=options, keep="traces", **kwargs)
    if res.failures[0] is not None:
        raise res.failures[0].to_exception()
    one = res.run(0)
    return SimulationResult(t=one.t, signals=one.signals, scenario=scenario,
                            controller=controller, engine="batch",
                            wall_time_s=res.wall_time_s, info=dict(res.info))


register_engine("batch", _simulate_batch_engine)
