"""The batch engine: N sampled-data closed-loop runs of :func:`~ibvt_ctrl.sim.loop.sampled_loop`.

Each run is exactly a run of the ``"sampled"`` engine (the same loop kernel, its inputs
from :func:`~ibvt_ctrl.sim.sampling.prepare_run`); the batch runs them chunk by chunk
(:func:`~ibvt_ctrl.sim.loop.batch_loop`, numba's threads over the runs of a chunk when
compiled), sharing the exogenous inputs of runs whose signals are the same, and keeps
per-run metrics (and, on request, decimated traces). The runs differ in whatever their
scenarios differ in: true plant parameters, the controller's model and gains, initial
states, references, exogenous signals, camera conditions, field-of-view check and
steady-state window.

A run that fails (a state or signal not finite, the image point beyond the divergence
limit, the target lost) stops there and is reported in its
:class:`~ibvt_ctrl.sim.batch_result.RunFailure` (time, signal, condition); the other runs
go on, unchanged.
"""
from __future__ import annotations

import contextlib
import dataclasses
import time
from typing import Callable, Sequence

import numpy as np

from ..errors import SimulationError
from ..kernels import numba_available, numba_module
from ..laws.controller import ControllerCore, ControllerOptions
from ..model.plant import plant_vector
from ..scenario import Scenario
from .batch_result import BATCH_METRICS, RUN_STATUSES, BatchResult, RunFailure
from .budget import check_size, run_size
from .engines import (
    PARALLEL_LOCK,
    loop_function,
    register_engine,
    resolve_backend,
    start_perturbation,
)
from .loop import batch_loop
from .result import SimulationResult, window_metrics
from .sampling import (
    DIVERGENCE_IMAGE_FACTOR,
    controller_failure,
    delta_bound,
    failure_exception,
    initial_controller_state,
    inputs_key,
    jit_warm_up,
    prepare_run,
    sampled_options,
)

__all__ = ["BATCH_METRICS", "KEEP_MODES", "RUN_STATUSES", "RunFailure", "BatchResult",
           "simulate_batch", "check_batch_scenarios", "DEFAULT_CHUNK_BYTES",
           "MIN_RUNS_PER_THREAD"]

#: What a batch keeps: per-run metrics only, or metrics and (decimated) traces.
KEEP_MODES = ("metrics", "traces")

#: Default memory budget [bytes] of the exogenous samples and traces held at a time.
DEFAULT_CHUNK_BYTES = 64 * 2**20

#: Least runs per numba thread in one chunk of a parallel batch (above the memory budget).
MIN_RUNS_PER_THREAD = 4


def _distinct(keys):
    """Indices of the distinct keys (first occurrence order) and each item's group."""
    first, index = {}, np.empty(len(keys), dtype=np.int64)
    for i, key in enumerate(keys):
        index[i] = first.setdefault(key, len(first))
    return len(first), index


def _one_or_all(values):
    """A setting shared by every run, or the list of each run's (per-run options)."""
    return values[0] if all(v == values[0] for v in values) else list(values)


def _core_key(sc: Scenario, options: ControllerOptions):
    """Runs with equal keys share one ControllerCore: the model, the options and the true
    δ bound."""
    bound = delta_bound(sc)
    return (sc.controller_params, options, None if bound is None
            else tuple(np.asarray(bound, dtype=float)))


def _dynamic_schedule(parallel: bool):
    """numba hands the threads one run at a time (``parallel_chunksize(1)``) instead of an
    equal share each up front: a run takes milliseconds, and a thread whose core is busy
    with other work then takes fewer runs instead of holding up the batch."""
    if not parallel:
        return contextlib.nullcontext()
    return numba_module().parallel_chunksize(1)


def _chunk_buffer(buffers: dict, name: str, rows: int, shape: tuple) -> np.ndarray:
    """``buffers[name][:rows]``, NaN-filled: an array of the batch's chunks, allocated for
    the first (the largest) chunk and reused by the others."""
    buf = buffers.get(name)
    if buf is None or buf.shape[0] < rows or buf.shape[1:] != shape:
        buf = buffers[name] = np.empty((rows,) + shape)
    view = buf[:rows]
    view.fill(np.nan)
    return view


def _simulate_chunk(runs, chunk, run_cores, backend, parallel, n_sub, substeps, max_substep,
                    failures, metrics, traces, decimate, inputs_cache, buffers):
    """Run the scenarios ``runs[i]`` for ``i in chunk`` in one call of the batch loop;
    fill ``failures``, ``metrics`` and ``traces`` at their positions (``buffers``: the
    chunks' reused arrays, :func:`_chunk_buffer`). Returns the wall and the one-off
    compile times [s]."""
    R = len(chunk)
    sc0 = runs[chunk[0]]
    world = sc0.target is not None
    nx = 9 if world else 6
    prepared, started = [], np.ones(R, dtype=bool)
    for r, i in enumerate(chunk):
        sc = runs[i]
        core = run_cores[i]
        run = prepare_run(sc, core, n_sub, substeps, max_substep, init=False,
                          inputs_cache=inputs_cache)
        try:
            xc0 = initial_controller_state(sc, core, run)
        except (SimulationError, np.linalg.LinAlgError) as exc:
            failures[i] = RunFailure.from_exception(controller_failure(exc, 0.0, run.x0))
            started[r] = False
            xc0 = run.xc0
        prepared.append((run, xc0, core))
    n_in, in_idx = _distinct([inputs_key(runs[i], p[0].grid_key)
                              for i, p in zip(chunk, prepared)])
    if n_in == 1:       # every run on the same inputs (the usual case): a view, no copy
        exo_all = np.ascontiguousarray(prepared[0][0].exo_half)[None]
        q_all = np.ascontiguousarray(prepared[0][0].q_half)[None]
    else:
        n_half = max(p[0].exo_half.shape[0] for p in prepared)
        exo_all = np.zeros((n_in, n_half, 6))
        q_all = np.zeros((n_in, n_half, 2))
        filled = np.zeros(n_in, dtype=bool)
        for r, (run, _, _) in enumerate(prepared):
            if not filled[in_idx[r]]:      # one copy per distinct set of inputs
                m = run.exo_half.shape[0]
                exo_all[in_idx[r], :m] = run.exo_half
                q_all[in_idx[r], :m] = run.q_half
                filled[in_idx[r]] = True
    n = prepared[0][0].n_sub.size
    n_c = prepared[0][1].size
    n_out = len(prepared[0][2].output_names)

    inputs = [run for run, _, _ in prepared]

    def per_run(get, dtype=float):
        return np.ascontiguousarray(np.stack([get(*p) for p in prepared]).astype(dtype))

    def grouped(keys):
        """Index of each run's group and the first run of each group."""
        count, index = _distinct(keys)
        return index, [inputs[int(np.flatnonzero(index == g)[0])] for g in range(count)]

    def stacked(group, name, dtype=float):
        return np.ascontiguousarray(np.stack([getattr(r, name) for r in group]).astype(dtype))

    x0 = stacked(inputs, "x0")
    xc0 = per_run(lambda run, xc0, core: xc0)
    # Frame times and substeps: the same for every run of an ideal camera (one set).
    frame_idx, frames = grouped([(r.grid_key, r.keep[0] if not r.camera_on
                                  else r.keep.tobytes()) for r in inputs])
    n_subs = stacked(frames, "n_sub", np.int64)
    offsets = stacked(frames, "offsets", np.int64)
    elapsed = stacked(frames, "elapsed")
    dt_next = stacked(frames, "dt_next")
    keep = stacked(frames, "keep")
    # The camera's draws: each camera with conditions its own, the ideal cameras one set.
    camera_idx, cameras = grouped([("ideal",) if not r.camera_on else ("camera", i)
                                   for i, r in enumerate(inputs)])
    delivered = stacked(cameras, "delivered", np.bool_)
    source = stacked(cameras, "source", np.int64)
    noise = stacked(cameras, "noise")
    outlier = stacked(cameras, "outlier")
    camera_on = stacked(inputs, "camera_on", np.bool_)
    quantize = stacked(inputs, "quantize", np.bool_)
    latency = stacked(inputs, "latency")
    flags = per_run(lambda run, xc0, core: core.kernel_vectors()[0], np.int64)
    cv = per_run(lambda run, xc0, core: core.kernel_vectors()[1])
    scs = [runs[i] for i in chunk]
    prm = np.stack([np.asarray(plant_vector(sc.params)) for sc in scs])
    pitch = np.array([sc.params.camera.pixel_pitch for sc in scs])
    sd = np.stack([np.asarray(sc.sd, dtype=float) for sc in scs])
    fov = np.array([sc.fov_check for sc in scs], dtype=np.bool_)
    half = np.stack([sc.params.camera.half_extent for sc in scs])
    # NaN where a run records nothing (after its failure); filled here, the pages are
    # touched before the loop's threads write them. The batch's chunks reuse one set of
    # arrays: filling mapped memory takes a quarter of the time of fresh np.full arrays
    # (measured 2026-12-16: 21 ms against 87 ms for 8 runs of 600 s).
    states, outs, measured = (_chunk_buffer(buffers, name, R, (n + 1, width))
                              for name, width in (("states", nx), ("outs", n_out),
                                                  ("measured", 3)))
    fail = np.zeros((R, 9 + n_c + 6))
    result = np.zeros((R, 4), dtype=np.int64)
    sel = np.flatnonzero(started)
    loop = loop_function(batch_loop, backend, parallel=parallel)
    jit = wall = 0.0
    if sel.size:
        # (every run started, the usual case: the arrays themselves, no copies)
        sub = (lambda a: a) if sel.size == R else (lambda a: np.ascontiguousarray(a[sel]))
        outs_s = [sub(a) for a in (states, outs, measured, fail, result)]
        head = (sub(x0), sub(xc0), exo_all, sub(in_idx), q_all, sub(in_idx))
        body = (offsets, elapsed, dt_next, keep, sub(frame_idx), sub(camera_on), delivered,
                source, noise, outlier, sub(camera_idx), sub(quantize), sub(latency), sub(prm),
                sub(pitch), sub(flags), sub(cv), sub(sd), sub(fov),
                np.ascontiguousarray(sub(half[:, 0])), np.ascontiguousarray(sub(half[:, 1])),
                DIVERGENCE_IMAGE_FACTOR, world, *outs_s)       # (C arrays: one compile)
        jit = jit_warm_up(loop, lambda: loop(*head, np.ascontiguousarray(n_subs[:, :0]),
                                             *body))
        start = time.perf_counter()
        with _dynamic_schedule(parallel):
            loop(*head, n_subs, *body)
        wall = time.perf_counter() - start
        if sel.size != R:
            for full, part in zip((states, outs, measured, fail, result), outs_s):
                full[sel] = part
    ok = started.copy()
    rejected = np.zeros(R, dtype=np.int64)
    for r, i in enumerate(chunk):
        code, kf, jf, rejected[r] = (int(v) for v in result[r])
        if not started[r] or code == 0:
            continue
        ok[r] = False
        run, _, core = prepared[r]
        exc = failure_exception(code, kf, jf, fail[r], run, runs[i], core)
        if not isinstance(exc, SimulationError):   # numpy's LinAlgError
            exc = controller_failure(exc, float(run.t[kf]), fail[r, :nx])
        failures[i] = RunFailure.from_exception(exc)
    pos = np.asarray(chunk)
    t = prepared[0][0].t
    if ok.any():
        okr = np.flatnonzero(ok)
        pitch_ok = pitch[okr]
        sd_px = np.array([runs[i].sd_px for i in pos[okr]])
        every = okr.size == R
        s_xy = states[:, :, 0:2] if every else states[okr, :, 0:2]
        u = outs[:, :, 0:2] if every else outs[okr, :, 0:2]
        e_px = s_xy / pitch_ok[:, None, None] - sd_px[:, None, :]
        m = window_metrics(t, e_px, u,
                           np.array([runs[i].steady_state_start for i in pos[okr]]))
        for name, values in m.items():
            metrics[name][pos[okr]] = values
    if traces is not None:
        traces["states"][:, pos] = np.swapaxes(states[:, ::decimate], 0, 1)
        traces["outputs"][:, pos] = np.swapaxes(outs[:, ::decimate], 0, 1)
        traces["measured"][:, pos] = np.swapaxes(measured[:, ::decimate], 0, 1)
    lost = [p[0].frames_lost for p in prepared]
    return wall, jit, lost, [int(v) for v in rejected]


def check_batch_scenarios(scenarios) -> list:
    """The runs of a batch as a list, checked: Scenarios that share ``t_final``, ``dt``
    and being world-frame or not, with uniform frames (raises ``ValueError`` naming the
    run and the field otherwise)."""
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
        if sc.camera_conditions.rendered:
            raise ValueError(f"scenarios[{i}].camera_conditions.rendered = True: a rendered "
                             f"camera runs frame by frame in Python (rendering and "
                             f"detection), so it runs on engine='sampled', one simulate call "
                             f"per run (a process pool spreads them), not in a batch")
        if sc.camera_conditions.jitter > 0.0:
            raise ValueError(f"scenarios[{i}].camera_conditions.jitter = "
                             f"{sc.camera_conditions.jitter!r}: the runs of a batch share one "
                             f"time grid, so their frames must be uniform (jitter = 0); use "
                             f"engine='sampled' or run_sweep for jittered frame times")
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
    """Simulate N sampled-data closed-loop runs at once: the ``"sampled"`` engine's loop
    (:func:`~ibvt_ctrl.sim.loop.sampled_loop`) for each run, compiled runs spread over
    numba's threads.

    Parameters
    ----------
    scenarios : Scenario or sequence of Scenario
        One per run. They may differ in anything but ``t_final`` and ``dt`` (which set
        the common time grid and controller period) and in being world-frame or not;
        camera conditions with uniform frames (no jitter).
    controller : {"adaptive-eso", "robust-eso", "backstepping", "kalman-vse"}
    options : ControllerOptions, optional
        Common to every run when given; otherwise each run takes its scenario's
        ``controller_options`` (:meth:`~ibvt_ctrl.scenario.Scenario.options_for_run`), so
        a batch may carry per-run options, e.g. voltage limits, as long as they give the
        controller one state layout. The period is ``dt`` (as in the ``"sampled"``
        engine).
    keep : {"metrics", "traces"}
        ``"metrics"`` (default): per-run metrics and statuses only, memory O(N).
        ``"traces"``: also the states and controller outputs of every ``decimate``-th
        sample, memory ``(n/decimate) · N · (6 + n_outputs + 3) · 8`` bytes.
    decimate : int
        Record every ``decimate``-th sample (``keep="traces"``); samples 0, d, 2d, ...
    substeps, max_substep
        RK4 substeps per period, as in the ``"sampled"`` engine (default: steps of at
        most 1 ms).
    progress : callable ``(steps_done, steps_total)``, optional
        Called from time to time with the number of controller periods simulated.
    chunk_bytes : int
        Memory budget [bytes] of the exogenous samples and the full-rate traces of the
        runs of one chunk held at a time; a parallel chunk holds at least
        :data:`MIN_RUNS_PER_THREAD` runs per thread even when they take more.
    backend : {"auto", "compiled", "numpy"}
        ``"compiled"``: the loop compiled by numba, the runs spread over threads;
        ``"numpy"``: the same loop run as Python, one run after the other (slow: a
        fallback without numba); ``"auto"`` (default): compiled when numba is installed.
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
    runs = check_batch_scenarios(scenarios)
    rel = start_perturbation()           # (the test hook of docs/reproducibility.md)
    if rel:
        runs = [sc.perturbed_start(rel) for sc in runs]
    if keep not in KEEP_MODES:
        raise ValueError(f"keep = {keep!r} must be one of {KEEP_MODES}")
    if isinstance(decimate, bool) or not isinstance(decimate, (int, np.integer)) or decimate < 1:
        raise ValueError(f"decimate = {decimate!r} must be an integer >= 1")
    chunk_bytes = int(chunk_bytes)
    if chunk_bytes < 1:
        raise ValueError(f"chunk_bytes = {chunk_bytes!r} must be >= 1")
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int)
                                or threads < 1):
        raise ValueError(f"threads = {threads!r} must be None or an integer >= 1")
    if threads is not None and threads > 1 and numba_available():
        import numba

        if threads > numba.config.NUMBA_NUM_THREADS:
            raise ValueError(f"threads = {threads!r} must be at most "
                             f"{numba.config.NUMBA_NUM_THREADS} (numba's threads on this "
                             f"machine, NUMBA_NUM_THREADS)")
    run_opts = [sampled_options(sc, sc.options_for_run(options), substeps, max_substep)
                for sc in runs]
    opts, n_sub = run_opts[0]
    backend = resolve_backend(backend)
    cores = {}
    for i, sc in enumerate(runs):
        key = _core_key(sc, run_opts[i][0])
        if key not in cores:
            cores[key] = ControllerCore(controller, sc.controller_params, run_opts[i][0],
                                        delta_bound=delta_bound(sc))
    core0 = next(iter(cores.values()))
    for key, core in cores.items():
        if core.state_names != core0.state_names:
            i = next(i for i, sc in enumerate(runs) if _core_key(sc, run_opts[i][0]) == key)
            raise ValueError(f"scenarios[{i}].controller_options give the {controller} "
                             f"controller the states {core.state_names}, scenarios[0]'s "
                             f"{core0.state_names}; the runs of one batch share a state "
                             f"layout (run the others in a batch of their own)")
    run_cores = [cores[_core_key(sc, run_opts[i][0])] for i, sc in enumerate(runs)]
    N = len(runs)
    Ts = runs[0].dt
    n = int(round(runs[0].t_final / Ts))
    world = runs[0].target is not None
    nx = 9 if world else 6
    n_out = len(core0.output_names)
    # What it holds, before it allocates: a chunk of runs at the full rate, and the kept
    # traces (sized again below, with the chunk).
    floor0 = MIN_RUNS_PER_THREAD * (numba_module().get_num_threads()
                                    if backend == "compiled" and threads != 1 else 1)
    size = run_size(runs[0].t_final, Ts, n_sub, nx, n_out, n_runs=N,
                    kept_rows=(n // decimate + 1) if keep == "traces" else 0)
    held = int(max(1, min(N, max(chunk_bytes // max(size.run_bytes, 1), floor0))))
    # Runs on the same signals share one copy of the inputs (prepare_run's inputs_cache).
    copies = min(held, len({inputs_key(sc, None) for sc in runs[:held]}))
    check_size(dataclasses.replace(size, held_runs=held, input_copies=copies),
               metrics_only=keep == "traces", fewer_at_once=True)
    failures = [None] * N
    metrics = {k: np.full(N, np.nan) for k in BATCH_METRICS}
    metrics["steady_state_from_s"] = np.array([sc.steady_state_start for sc in runs])
    traces = None
    if keep == "traces":
        n_t = n // decimate + 1
        traces = {"states": np.full((n_t, N, nx), np.nan),
                  "outputs": np.full((n_t, N, n_out), np.nan),
                  "measured": np.full((n_t, N, 3), np.nan)}
    per_run_bytes = (n + 1) * (nx + n_out + 3 + 9) * 8 + (2 * n * n_sub + 1) * 8 * 8
    # numba's thread pool takes one caller at a time: a batch that finds it busy (another
    # thread of a thread-pool sweep) or is asked for one thread runs its runs in turn.
    parallel = (backend == "compiled" and threads != 1
                and PARALLEL_LOCK.acquire(blocking=False))
    # A chunk holds at least MIN_RUNS_PER_THREAD runs per thread, whatever the budget: a
    # long run (600 s: about 100 MB of traces and inputs) would otherwise make chunks of one
    # run, and the threads would have nothing to share (measured 2026-12-16: a 9-run batch
    # of 600 s on 2 threads took as long as on one).
    floor = MIN_RUNS_PER_THREAD * (numba_module().get_num_threads() if parallel else 1)
    per_chunk = int(max(1, min(N, max(chunk_bytes // per_run_bytes, floor))))
    wall = jit = 0.0
    lost, rejected = [], []
    inputs_cache, buffers = {}, {}
    old_threads = None
    try:
        if parallel and threads is not None:
            numba = numba_module()
            old_threads = numba.get_num_threads()
            numba.set_num_threads(int(threads))
        for lo in range(0, N, per_chunk):
            chunk = list(range(lo, min(N, lo + per_chunk)))
            w, j, lo_, rej = _simulate_chunk(runs, chunk, run_cores, backend, parallel, n_sub,
                                             substeps, max_substep, failures, metrics, traces,
                                             decimate, inputs_cache, buffers)
            wall, jit = wall + w, jit + j
            lost += lo_
            rejected += rej
            if progress is not None:
                progress(int(n * (chunk[-1] + 1) // N), n)
    finally:
        if parallel:
            if old_threads is not None:
                numba_module().set_num_threads(old_threads)
            PARALLEL_LOCK.release()
    status = np.array(["ok" if f is None else f.status for f in failures], dtype="<U11")
    return BatchResult(
        scenarios=tuple(runs), controller=controller, status=status, failures=tuple(failures),
        metrics=metrics,
        t=None if traces is None else np.arange(0, n + 1, decimate) * Ts,
        states=None if traces is None else traces["states"],
        outputs=None if traces is None else traces["outputs"],
        measured=None if traces is None else traces["measured"],
        wall_time_s=wall,
        info=dict(period=Ts, substeps=n_sub, decimate=decimate, keep=keep,
                  eso_form=_one_or_all([o.eso_form for o, _ in run_opts]),
                  derivative=_one_or_all([c.derivative_estimate for c in run_cores]),
                  backend=backend, jit_s=jit, frames_lost=lost, frames_rejected=rejected,
                  run_options=tuple(o for o, _ in run_opts), parallel=bool(parallel)),
        output_names=core0.output_names)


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
