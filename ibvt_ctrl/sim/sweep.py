"""Parallel sweeps: many closed-loop runs split into batches across the workers of an Executor.

:func:`run_sweep` cuts the runs into batches of ``batch_size``, hands each batch to
:func:`~ibvt_ctrl.sim.batch.simulate_batch` through ``executor.submit`` and merges the
results back in input order. Any :class:`concurrent.futures.Executor` works: the default
is a process pool with one worker per CPU; the executor of a ``dask.distributed`` client
(``client.get_executor()``) works without code changes (docs/performance.md).

Library code writes nothing to the terminal: progress goes to an optional callback
``progress(runs_done, runs_total)`` (the benchmark script and CLI pass a tqdm bar).
"""
from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import math
import os
import time
from typing import Callable, Sequence

from ..laws.controller import ControllerOptions
from ..scenario import Scenario
from .batch import BatchResult, check_batch_scenarios, simulate_batch

__all__ = ["DEFAULT_MAX_BATCH", "run_sweep", "split_batches"]

#: Largest default batch [runs]: about 1 GB of exogenous samples and traces at most, and
#: a progress report at least every this many runs.
DEFAULT_MAX_BATCH = 500


def split_batches(n_runs: int, batch_size: int) -> list[range]:
    """Consecutive index ranges of at most ``batch_size`` runs covering ``range(n_runs)``."""
    return [range(i, min(i + batch_size, n_runs)) for i in range(0, n_runs, batch_size)]


def _workers(executor) -> int:
    n = getattr(executor, "_max_workers", None)
    return int(n) if isinstance(n, int) and n > 0 else (os.cpu_count() or 1)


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
    controller : {"adaptive-eso", "backstepping"}
    executor : concurrent.futures.Executor, optional
        Anything with ``submit(fn, *args, **kwargs)`` returning a future with
        ``result()``. Default: a ``ProcessPoolExecutor(max_workers=os.cpu_count())``
        created and shut down here. An executor passed in is left running.
    batch_size : int, optional
        Runs per batch. Default: the runs spread evenly over the workers, at most
        :data:`DEFAULT_MAX_BATCH` per batch.
    progress : callable ``(runs_done, runs_total)``, optional
        Called after each finished batch (in the caller's process).
    options, keep, decimate, **batch_kwargs
        Passed to :func:`~ibvt_ctrl.sim.batch.simulate_batch`; ``threads`` defaults to 1
        (the executor's workers are the parallelism).

    Returns
    -------
    BatchResult
        All runs in input order; ``wall_time_s`` is the sweep's elapsed time and
        ``info["cpu_batch_time_s"]`` the sum of the batches' own wall times.
    """
    runs = check_batch_scenarios(scenarios)
    if batch_size is not None:
        if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size = {batch_size!r} must be None or an integer >= 1")
    if executor is not None and not callable(getattr(executor, "submit", None)):
        raise ValueError(f"executor = {executor!r} has no submit(); pass a "
                         f"concurrent.futures.Executor (or None for a process pool)")
    batch_kwargs.setdefault("threads", 1)
    own = executor is None
    if own:
        executor = cf.ProcessPoolExecutor(max_workers=os.cpu_count())
    n = len(runs)
    size = batch_size or max(1, min(DEFAULT_MAX_BATCH, math.ceil(n / _workers(executor))))
    chunks = split_batches(n, size)
    start = time.perf_counter()
    try:
        futures = [executor.submit(simulate_batch, [runs[i] for i in chunk], controller,
                                   options=options, keep=keep, decimate=decimate,
                                   **batch_kwargs)
                   for chunk in chunks]
        results = [None] * len(chunks)
        done = 0
        which = {id(f): j for j, f in enumerate(futures)}
        if all(isinstance(f, cf.Future) for f in futures):
            order = cf.as_completed(futures)
        else:  # a foreign future type: collect in submission order
            order = iter(futures)
        for fut in order:
            j = which[id(fut)]
            results[j] = fut.result()
            done += len(chunks[j])
            if progress is not None:
                progress(done, n)
    finally:
        if own:
            executor.shutdown(wait=True, cancel_futures=True)
    wall = time.perf_counter() - start
    merged = BatchResult.concatenate(results)
    info = dict(merged.info, batch_size=size, n_batches=len(chunks),
                executor=type(executor).__name__, cpu_batch_time_s=merged.wall_time_s)
    return dataclasses.replace(merged, wall_time_s=wall, info=info)
