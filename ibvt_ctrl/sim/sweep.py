"""Parallel sweeps: many closed-loop runs split into batches across the workers of an Executor.

:func:`run_sweep` cuts the runs into batches of ``batch_size``, hands each batch to
:func:`~ibvt_ctrl.sim.batch.simulate_batch` through ``executor.submit`` and merges the
results back in input order. Any :class:`concurrent.futures.Executor` works: the default
is a process pool with one worker per CPU. A ``dask.distributed`` cluster works through
its client's executor (``client.get_executor()``) or the client itself (the optional
``dask`` extra; docs/performance.md); dask is imported only when it was already imported
by the caller (a client exists), never here.

Library code writes nothing to the terminal: progress goes to an optional callback
``progress(runs_done, runs_total)``, called as the batches complete (the benchmark script
and CLI pass a tqdm bar). :func:`warm_up` compiles the batch loop (or loads it from
numba's disk cache) ahead of a sweep, e.g. on every dask worker with
``client.run(warm_up)``.
"""
from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import math
import os
import platform
import sys
import time
from typing import Callable, Sequence

from ..kernels import numba_available
from ..laws.controller import ControllerOptions
from ..scenario import Scenario, paper_scenario
from .batch import (
    DEFAULT_CHUNK_BYTES,
    MIN_RUNS_PER_THREAD,
    BatchResult,
    check_batch_scenarios,
    simulate_batch,
)
from .budget import check_size, run_size
from .engines import loop_function, resolve_backend
from .loop import batch_loop

__all__ = ["DEFAULT_MAX_BATCH", "run_sweep", "split_batches", "warm_up"]

#: Largest default batch [runs]: about 1 GB of exogenous samples and traces at most, and
#: a progress report at least every this many runs.
DEFAULT_MAX_BATCH = 500


def split_batches(n_runs: int, batch_size: int) -> list[range]:
    """Consecutive index ranges of at most ``batch_size`` runs covering ``range(n_runs)``."""
    return [range(i, min(i + batch_size, n_runs)) for i in range(0, n_runs, batch_size)]


def _dask_client(executor):
    """The ``distributed.Client`` behind ``executor`` (the client itself or its
    ``get_executor()``), or None for any other executor. Reads ``sys.modules`` only: a
    client cannot exist unless the caller imported ``distributed``."""
    dist = sys.modules.get("distributed")
    if dist is None:
        return None
    if isinstance(executor, dist.Client):
        return executor
    cfexecutor = sys.modules.get("distributed.cfexecutor")
    if cfexecutor is not None and isinstance(executor, cfexecutor.ClientExecutor):
        return getattr(executor, "_client", None)
    return None


def _check_sweep_size(runs, size: int, workers: int, keep, decimate, batch_kwargs) -> None:
    """The sweep's memory before any work is sent: every worker holds a chunk of its batch
    (one thread: at least MIN_RUNS_PER_THREAD runs) with its own inputs, and the sweep
    gathers the kept traces of all runs."""
    sc0 = runs[0]
    n_sub = max(1, math.ceil(sc0.dt / batch_kwargs.get("max_substep", 1e-3) - 1e-9))
    if batch_kwargs.get("substeps") is not None:
        n_sub = int(batch_kwargs["substeps"])
    every = (decimate if isinstance(decimate, int) and not isinstance(decimate, bool)
             and decimate >= 1 else 1)          # (a bad one is named by the batch)
    kept = int(round(sc0.t_final / sc0.dt)) // every + 1 if keep == "traces" else 0
    one = run_size(sc0.t_final, sc0.dt, n_sub, 9, 21, kept_rows=kept, n_runs=len(runs))
    chunk = batch_kwargs.get("chunk_bytes", DEFAULT_CHUNK_BYTES)
    per_worker = min(size, max(int(chunk) // max(one.run_bytes, 1), MIN_RUNS_PER_THREAD))
    busy = max(1, min(len(runs), workers))      # workers holding a batch at once
    check_size(dataclasses.replace(one, held_runs=busy * per_worker, input_copies=busy),
               metrics_only=keep == "traces", fewer_at_once=True)


def _workers(executor, client) -> int:
    """Parallel slots of ``executor``: a dask cluster's worker threads, a pool's
    ``_max_workers``, else this machine's CPUs."""
    if client is not None:
        n = sum(client.nthreads().values())
        return n if n > 0 else 1
    n = getattr(executor, "_max_workers", None)
    return int(n) if isinstance(n, int) and n > 0 else (os.cpu_count() or 1)


def _completed(futures, client):
    """The futures in the order they finish: ``concurrent.futures.as_completed`` (a pool,
    a dask ``ClientExecutor``), ``distributed.as_completed`` (futures of a dask
    ``Client``), or submission order for a foreign future type."""
    if all(isinstance(f, cf.Future) for f in futures):
        return cf.as_completed(futures)
    if client is not None:
        return sys.modules["distributed"].as_completed(futures)
    return iter(futures)


def _sweep_batch(runs, controller, **kwargs) -> BatchResult:
    """:func:`~ibvt_ctrl.sim.batch.simulate_batch` as a sweep's task: the result comes back
    without its scenarios (the caller has them; they are most of a metrics result's
    pickled size)."""
    return dataclasses.replace(simulate_batch(runs, controller, **kwargs), scenarios=())


def run_sweep(scenarios: Sequence[Scenario], controller: str = "adaptive-eso", *,
              executor: cf.Executor | None = None, batch_size: int | None = None,
              progress: Callable[[int, int], None] | None = None,
              options: ControllerOptions | None = None, keep: str = "metrics",
              decimate: int = 1, **batch_kwargs) -> BatchResult:
    """Simulate many runs in batches on the workers of ``executor``.

    Parameters
    ----------
    scenarios : sequence of Scenario
        One per run; as for :func:`~ibvt_ctrl.sim.batch.simulate_batch` (common
        ``t_final`` and ``dt``).
    controller : {"adaptive-eso", "robust-eso", "backstepping", "kalman-vse"}
    executor : concurrent.futures.Executor or distributed.Client, optional
        Anything with ``submit(fn, *args, **kwargs)`` returning a future with
        ``result()``: a process or thread pool, a dask client's ``get_executor()``, or a
        ``distributed.Client`` itself (dask tasks are submitted with ``pure=False``,
        unless the ``get_executor`` call set ``pure``).
        Default: a ``ProcessPoolExecutor(max_workers=os.cpu_count())`` created and shut
        down here. An executor passed in is left running.
    batch_size : int, optional
        Runs per batch. Default: the runs spread evenly over the workers (a dask
        cluster's worker threads at submission time, a pool's ``max_workers``, else this
        machine's CPUs), at most :data:`DEFAULT_MAX_BATCH` per batch.
    progress : callable ``(runs_done, runs_total)``, optional
        Called in the caller's process each time a batch finishes, in the order they
        finish (for the futures of ``concurrent.futures`` and of dask); ``runs_done``
        increases to ``runs_total``.
    options, keep, decimate, **batch_kwargs
        Passed to :func:`~ibvt_ctrl.sim.batch.simulate_batch`; ``threads`` defaults to 1
        (the executor's workers are the parallelism).

    Returns
    -------
    BatchResult
        All runs in input order; ``wall_time_s`` is the sweep's elapsed time and
        ``info["cpu_batch_time_s"]`` the sum of the batches' own wall times.

    Raises
    ------
    ValueError
        Bad input (the message names the argument), or a dask client that is closed.
    Exception
        The exception of a batch that raised (the batches not yet finished are
        cancelled where the executor can).
    """
    runs = check_batch_scenarios(scenarios)
    if batch_size is not None:
        if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size = {batch_size!r} must be None or an integer >= 1")
    if progress is not None and not callable(progress):
        raise ValueError(f"progress = {progress!r} must be None or a callable "
                         f"progress(runs_done, runs_total)")
    if executor is not None and not callable(getattr(executor, "submit", None)):
        raise ValueError(f"executor = {executor!r} has no submit(); pass a "
                         f"concurrent.futures.Executor, a dask Client or its "
                         f"get_executor() (or None for a process pool)")
    client = _dask_client(executor)
    if client is not None and client.status != "running":
        raise ValueError(f"executor = {executor!r}: its dask client is {client.status!r}, "
                         f"not running; connect it (Client(address)) before the sweep")
    batch_kwargs.setdefault("threads", 1)
    own = executor is None
    if own:
        executor = cf.ProcessPoolExecutor(max_workers=os.cpu_count())
    # dask's Client.submit hashes the arguments unless pure=False (0.7 ms a run,
    # benchmarks/bench_dask.py); a batch is a new task. A ClientExecutor made with an
    # explicit pure= keeps it.
    extra = {}
    if client is not None and (executor is client
                               or "pure" not in getattr(executor, "_kwargs", {})):
        extra = {"pure": False}
    n = len(runs)
    workers = _workers(executor, client)
    size = batch_size or max(1, min(DEFAULT_MAX_BATCH, math.ceil(n / workers)))
    _check_sweep_size(runs, size, workers, keep, decimate, batch_kwargs)
    chunks = split_batches(n, size)
    start = time.perf_counter()
    futures = []
    try:
        for chunk in chunks:
            futures.append(executor.submit(_sweep_batch, [runs[i] for i in chunk],
                                           controller, options=options, keep=keep,
                                           decimate=decimate, **extra, **batch_kwargs))
        results = [None] * len(chunks)
        done = 0
        which = {id(f): j for j, f in enumerate(futures)}
        for fut in _completed(futures, client):
            j = which[id(fut)]
            results[j] = dataclasses.replace(fut.result(),
                                             scenarios=tuple(runs[i] for i in chunks[j]))
            done += len(chunks[j])
            if progress is not None:
                progress(done, n)
    except BaseException:
        for fut in futures:
            cancel = getattr(fut, "cancel", None)
            if callable(cancel):
                cancel()
        raise
    finally:
        if own:
            executor.shutdown(wait=True, cancel_futures=True)
    wall = time.perf_counter() - start
    merged = BatchResult.concatenate(results)
    info = dict(merged.info, batch_size=size, n_batches=len(chunks),
                executor=type(executor).__name__, cpu_batch_time_s=merged.wall_time_s)
    return dataclasses.replace(merged, wall_time_s=wall, info=info)


def warm_up(threads: int | None = 1, backend: str = "auto") -> dict:
    """Compile the batch loop in this process, or load it from numba's disk cache, by
    running a batch of one 20 ms run; so that the first batch of a sweep does not.

    The loop is one compiled function for every controller and camera condition, so one
    call covers them all. Call it where the batches will run: on every dask worker with
    ``client.run(warm_up)`` (which returns each worker's figures), or in a process
    pool's ``initializer``. numba writes the machine code beside the sources
    (``__pycache__``) or under ``NUMBA_CACHE_DIR``: workers sharing that folder (one
    machine, a shared file system, or a container image whose cache was filled when it
    was built) compile once and then load, about 0.3 s each.

    Parameters
    ----------
    threads : int or None
        The variant to prepare, as ``simulate_batch(threads=...)``: 1 (default, what
        :func:`run_sweep` gives each worker) the serial loop; None or more than 1 the
        parallel one (numba's threads).
    backend : {"auto", "compiled", "numpy"}
        As for :func:`~ibvt_ctrl.sim.batch.simulate_batch`; nothing to compile for
        ``"numpy"``.

    Returns
    -------
    dict
        ``jit_s``: seconds spent compiling or loading (0 if the loop had already run in
        this process); ``wall_s``: the whole call [s]; ``cache``: ``"loaded"``,
        ``"compiled"``, ``"in-memory"`` (already run in this process) or ``"none"``
        (numpy backend); ``backend``, ``parallel``, ``pid`` and ``host`` (which process
        this was).
    """
    start = time.perf_counter()
    backend = resolve_backend(backend)
    run = paper_scenario(t_final=0.02)
    res = simulate_batch([run], "adaptive-eso", threads=threads, backend=backend)
    wall = time.perf_counter() - start
    parallel = bool(res.info["parallel"])     # (serial when numba's pool was busy)
    cache = "none"
    if backend == "compiled" and numba_available():
        jit = loop_function(batch_loop, backend, parallel=parallel)
        stats = jit.stats
        if res.info["jit_s"] == 0.0:
            cache = "in-memory"
        elif sum(stats.cache_hits.values()) > 0:
            cache = "loaded"
        else:
            cache = "compiled"
    return dict(jit_s=float(res.info["jit_s"]), wall_s=wall, cache=cache, backend=backend,
                parallel=parallel, pid=os.getpid(), host=platform.node())
