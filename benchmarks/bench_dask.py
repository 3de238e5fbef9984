"""Benchmark of run_sweep on a dask.distributed LocalCluster (issue 14): what scaling out
costs.

Prints, for worker processes on loopback (``--workers``, one thread each):

- **compile**: the first sweep on fresh workers with an empty numba cache (each worker
  compiles the batch loop, at the same time), the same on new workers once the cache is
  filled (they load it), ``client.run(warm_up)`` on new workers, and one process
  compiling alone (a build step that fills the cache) and the next one loading;
- **per-task cost**: a no-op task's round trip and throughput, and tiny runs (0.1 s) as
  one task each against the same calls made serially;
- **a real sweep**: a seeded Monte Carlo set of 20 s paper runs (``bench_engines.py``'s)
  on the cluster against one process (1 and ``--workers`` numba threads); the fastest of
  3 interleaved rounds each, the machine being shared;
- **data per run**: the pickled size (protocol 5, as dask sends) of a task's arguments
  and of its result with ``keep="metrics"``, per run, and of dask's hashing of the
  arguments (``pure=True``).

Speed is measured here, never asserted in the tests. Needs the ``dask`` extra.

Usage::

    python benchmarks/bench_dask.py                  # all of it (a few minutes on 2 cores)
    python benchmarks/bench_dask.py --no-cold        # skip the cold compiles
    python benchmarks/bench_dask.py --runs 1000 --workers 2
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import pickle
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def _cluster(workers: int, env: dict | None = None):
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None, env=env or {})
    client = Client(cluster)
    client.wait_for_workers(workers, timeout=300)
    return cluster, client


def _tiny_runs(n: int, t_final: float = 0.1):
    import numpy as np

    import ibvt_ctrl as ib

    base = ib.paper_scenario(t_final=t_final)
    rng = np.random.default_rng(20261214)
    return [base.replace(s0_px=tuple(rng.uniform([-200, 100], [0, 220]))) for _ in range(n)]


def _timed(fn, *args, **kwargs):
    start = time.perf_counter()
    out = fn(*args, **kwargs)
    return time.perf_counter() - start, out


def _best(repeat: int, fn, *args, **kwargs):
    """The fastest of ``repeat`` timed calls (the machine is shared: the minimum is the
    figure least disturbed by other work) and the last call's value."""
    times = []
    for _ in range(repeat):
        wall, out = _timed(fn, *args, **kwargs)
        times.append(wall)
    return min(times), out


def compile_costs(workers: int) -> None:
    """Cold and cached first calls on fresh workers (a new cluster each), in a numba cache
    folder of their own."""
    import ibvt_ctrl as ib
    from ibvt_ctrl.sim.sweep import warm_up

    print("\n## compile: the first call on fresh workers\n")

    def on_fresh_workers(env, fn):
        cluster, client = _cluster(workers, env=env)
        try:
            return fn(client)
        finally:
            client.close()
            cluster.close()

    def first_sweep(client):
        return _timed(ib.run_sweep, _tiny_runs(workers), executor=client.get_executor(),
                      batch_size=1)

    def run_warm_up(client):
        return _timed(client.run, warm_up)

    with tempfile.TemporaryDirectory(prefix="bench-dask-numba-") as cache:
        env = {"NUMBA_CACHE_DIR": cache}
        wall, res = on_fresh_workers(env, first_sweep)
        print(f"first sweep, empty cache ({workers} tasks of one 0.1 s run; every worker "
              f"compiles, at the same time): {wall:.2f} s (compile times summed over the "
              f"workers: {res.info['jit_s']:.2f} s)")
        wall, res = on_fresh_workers(env, first_sweep)
        print(f"first sweep on new workers, cache filled: {wall:.2f} s (loading, summed "
              f"over the workers: {res.info['jit_s']:.2f} s; the rest is importing "
              f"ibvt_ctrl on each worker and dask's own)")
        wall, out = on_fresh_workers(env, run_warm_up)
        per = ", ".join(f"{w['jit_s']:.2f} s ({w['cache']})" for w in out.values())
        print(f"client.run(warm_up) on new workers, cache filled: {wall:.2f} s in all "
              f"(imports included); warm_up's own: {per}")
    with tempfile.TemporaryDirectory(prefix="bench-dask-numba-") as cache:
        code = ("import json; from ibvt_ctrl.sim.sweep import warm_up; "
                "print(json.dumps(warm_up()))")
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH"))
                                            if p)
        for label in ("one process alone, empty cache", "next process, cache filled"):
            out = subprocess.run([sys.executable, "-c", code], env=env, check=True,
                                 capture_output=True, text=True).stdout
            first = json.loads(out)
            print(f"warm_up(), {label}: {first['jit_s']:.2f} s ({first['cache']})")


def task_costs(client, workers: int, n_tiny: int) -> None:
    """Round trip and throughput of no-op tasks; tiny runs one per task against serial."""
    import ibvt_ctrl as ib

    print("\n## per-task cost\n")
    lat = []
    for i in range(50):
        start = time.perf_counter()
        client.submit(int, i, pure=False).result()
        lat.append(time.perf_counter() - start)
    print(f"no-op task, round trip (submit, run, result; 50 in turn): median "
          f"{1e3 * statistics.median(lat):.1f} ms, min {1e3 * min(lat):.1f} ms")
    wall, _ = _timed(lambda: client.gather(client.map(int, range(1000), pure=False)))
    print(f"no-op tasks, 1000 at once: {wall:.2f} s, {1e3 * wall / 1000:.2f} ms a task")
    runs = _tiny_runs(n_tiny)
    ib.simulate_batch(runs[:1], threads=1)          # compiled here too
    serial_one, _ = _best(3, ib.simulate_batch, runs, threads=1)
    serial_each, _ = _best(3, lambda: [ib.simulate_batch([r], threads=1) for r in runs])
    dask_each, _ = _best(3, ib.run_sweep, runs, executor=client, batch_size=1)
    dask_even, res = _best(3, ib.run_sweep, runs, executor=client)
    print(f"{n_tiny} runs of 0.1 s, serial, one batch: {serial_one:.2f} s; "
          f"serial, a batch per run: {serial_each:.2f} s "
          f"({1e3 * serial_each / n_tiny:.2f} ms a call)")
    extra = (dask_each - serial_each / workers) / (n_tiny / workers)
    print(f"on the cluster, a task per run: {dask_each:.2f} s, i.e. {1e3 * extra:.1f} ms a "
          f"task beyond the serial call's own time ({workers} workers); "
          f"{res.info['n_batches']} tasks (default): {dask_even:.2f} s")


def sweep_costs(client, workers: int, n: int) -> None:
    """The benchmark's Monte Carlo set of 20 s runs: the cluster against one process."""
    sys.path.insert(0, str(HERE))
    from bench_engines import monte_carlo_runs

    import ibvt_ctrl as ib

    print(f"\n## a sweep of {n} paper runs (20 s, Monte Carlo set of bench_engines.py)\n")
    runs = monte_carlo_runs(n, 20.0)
    ib.simulate_batch(runs[:2], threads=workers)  # both variants compiled or loaded
    first, _ = _timed(ib.run_sweep, runs, executor=client)
    print(f"first sweep on the warmed-up workers: {first:.2f} s")
    cases = {"one process, 1 thread": lambda: ib.simulate_batch(runs, threads=1),
             f"one process, {workers} numba threads":
                 lambda: ib.simulate_batch(runs, threads=workers)}
    seen = {}
    for label, ex, size in (("cluster, Client, default batches", client, None),
                            ("cluster, client.get_executor(), default batches",
                             client.get_executor(), None),
                            ("cluster, Client, batches of 50", client, 50)):
        def call(ex=ex, size=size, label=label):
            seen[label] = []
            return ib.run_sweep(runs, executor=ex, batch_size=size,
                                progress=lambda d, t: seen[label].append(d))
        cases[label] = call
    # Interleaved rounds, the fastest of each: the machine is shared, and a busy spell
    # then falls on every case alike rather than on one.
    best, out = {k: float("inf") for k in cases}, {}
    for _ in range(3):
        for label, fn in cases.items():
            wall, out[label] = _timed(fn)
            best[label] = min(best[label], wall)
    one = best["one process, 1 thread"]
    for label, wall in best.items():
        res = out[label]
        shape = (f" ({res.info['n_batches']} × {res.info['batch_size']}; progress "
                 f"{seen[label][:3]}{'…' if len(seen[label]) > 3 else ''})"
                 if label in seen else "")
        print(f"{label}: {wall:.2f} s, {1e3 * wall / n:.2f} ms a run, {one / wall:.2f}× "
              f"one thread{shape}")


def data_sizes(n: int) -> None:
    """Pickled sizes per run of a task's arguments and result (what dask sends)."""
    sys.path.insert(0, str(HERE))
    from bench_engines import monte_carlo_runs

    import ibvt_ctrl as ib

    print("\n## data per run (pickle protocol 5)\n")
    runs = monte_carlo_runs(n, 20.0)
    kw = dict(options=None, keep="metrics", decimate=1, threads=1)
    for size in (1, n):
        args = len(pickle.dumps((runs[:size], "adaptive-eso", kw), protocol=5))
        print(f"a task's arguments, batch of {size}: {args / size:.0f} B a run"
              f" ({args} B)")
    res = ib.simulate_batch(runs, threads=1)
    with_sc = len(pickle.dumps(res, protocol=5))
    sent = len(pickle.dumps(dataclasses.replace(res, scenarios=()), protocol=5))
    print(f"a task's result, keep='metrics', batch of {n}: {sent / n:.0f} B a run as "
          f"run_sweep's workers send it (without the scenarios; {with_sc / n:.0f} B with "
          f"them)")
    tr = ib.simulate_batch(runs[:10], threads=1, keep="traces", decimate=10)
    tr_b = len(pickle.dumps(dataclasses.replace(tr, scenarios=()), protocol=5))
    print(f"for comparison, keep='traces', decimate=10: {tr_b / 10 / 1024:.0f} kB a run")
    from dask.base import tokenize

    tokenize(runs[:2])                    # dask's normalizers registered
    wall, _ = _best(3, tokenize, runs)
    print(f"dask's hashing of a batch's arguments (pure=True, run_sweep passes pure=False): "
          f"{1e3 * wall / n:.2f} ms a run")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--runs", type=int, default=400,
                    help="runs of the 20 s sweep and of the data sizes (default 400)")
    ap.add_argument("--tiny", type=int, default=200, help="tiny runs, one task each")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold compiles")
    args = ap.parse_args(argv)
    import dask
    import distributed
    import numba
    import numpy

    from ibvt_ctrl.sim.sweep import warm_up

    print(f"# bench_dask: {platform.node()}, {os.cpu_count()} CPUs, Python "
          f"{platform.python_version()}, dask {dask.__version__}, distributed "
          f"{distributed.__version__}, numba {numba.__version__}, numpy {numpy.__version__}, "
          f"load average {os.getloadavg()[0]:.2f}, "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    if not args.no_cold:
        compile_costs(args.workers)
    warm_up()
    warm_up(threads=None)
    cluster, client = _cluster(args.workers)
    try:
        out = client.run(warm_up)
        print(f"\n(workers warmed up: {sorted(w['cache'] for w in out.values())})")
        task_costs(client, args.workers, args.tiny)
        sweep_costs(client, args.workers, args.runs)
    finally:
        client.close()
        cluster.close()
    data_sizes(args.runs)
    print(f"\nload average at the end {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
