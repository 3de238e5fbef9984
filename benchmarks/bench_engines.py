"""Benchmark of the simulation engines on the paper scenario (issues 6 and 11).

For both controllers: wall time per run of the ``"python-control"``, ``"sampled"`` and
``"batch"`` engines (the sampled engine compiled, run as Python (``"numpy"``) and the
per-sample ``"reference"`` engine; the batch engine compiled and, for N = 10, as Python), the ratio to python-control, runs per second of the batch engine for
N = 1, 100, 1000 (compiled: on all cores and on one thread), a 1000-run sweep over a
process pool, the one-off cost of numba's compilation (cold, empty cache) and of loading
the cached machine code (warm), and peak memory. The timed calls come after a warm-up
call in the same process, whose time is reported as ``first_call_s``.

Every measurement runs in a fresh (spawned) process, so that its peak resident memory
(VmHWM, :func:`peak_rss_mb`) is its own; the import baseline is reported beside it. Speed is measured here, never asserted in the tests.

Usage::

    python benchmarks/bench_engines.py                   # table, reports/benchmark/
    python benchmarks/bench_engines.py --out DIR --t-final 20 --sizes 1 100 1000
    python benchmarks/bench_engines.py --exact-sgn       # also the exact-sgn adaptive-eso

Writes ``DIR/report.md`` and ``DIR/metrics.json`` (machine, date, versions, figures).
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import datetime as _dt
import json
import multiprocessing as mp
import os
import platform
import sys
import time
from pathlib import Path

CONTROLLERS = ("backstepping", "adaptive-eso")
MONTE_CARLO_SEED = 20261213


def peak_rss_mb() -> float:
    """Peak resident memory of this process [MB]: VmHWM of /proc/self/status (reset by
    exec, so a spawned process does not inherit its parent's peak, unlike ru_maxrss),
    or ``ru_maxrss`` where /proc is missing."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def monte_carlo_runs(n: int, t_final: float, exact_sgn: bool = False, seed: int = MONTE_CARLO_SEED):
    """``n`` paper scenarios differing in initial image point (±20 px) and in the true
    plant (motor R, K2 ±5 %, Coriolis coefficient ±10 %); the controller keeps the
    nominal model. Run 0 is the nominal paper scenario."""
    import numpy as np

    import ibvt_ctrl as ib

    base = ib.paper_scenario(t_final=t_final)
    if exact_sgn:
        base = base.replace(model_params=base.params.replace(
            gains=ib.GainParams(sgn_boundary_layer=0.0)))
    rng = np.random.default_rng(seed)
    p = base.params
    runs = [base.replace(model_params=base.controller_params)]
    for _ in range(n - 1):
        s0 = np.asarray(base.s0_px) + rng.uniform(-20, 20, 2)
        motor = ib.MotorParams(R=tuple(135.25 * rng.uniform(0.95, 1.05, 2)),
                               K1=p.motor.K1, K2=tuple(85.95 * rng.uniform(0.95, 1.05, 2)))
        robot = ib.RobotParams(coriolis_coeff=1.125e-3 * rng.uniform(0.9, 1.1))
        runs.append(base.replace(s0_px=tuple(s0), params=p.replace(motor=motor, robot=robot),
                                 model_params=base.controller_params))
    return runs


def _measure(job: dict) -> dict:
    """One measurement, in its own process."""
    import ibvt_ctrl as ib

    base_rss = peak_rss_mb()
    kind, controller, t_final = job["kind"], job["controller"], job["t_final"]
    exact = job.get("exact_sgn", False)
    backend = job.get("backend")
    out = dict(job)
    if kind == "compile":
        # The first compiled run in a process: numba compiles (empty cache) or loads the
        # cached machine code; the 0.1 s horizon makes the simulation itself negligible.
        sc = monte_carlo_runs(1, 0.1, exact)[0]
        start = time.perf_counter()
        ib.simulate(sc, controller, "sampled", backend="compiled")
        single = time.perf_counter() - start
        start = time.perf_counter()
        ib.simulate_batch([sc, sc], controller, backend="compiled")
        batch = time.perf_counter() - start
        out.update(n=1, wall_s=single + batch, per_run_s=single + batch, runs_per_s=0.0,
                   sampled_first_s=single, batch_first_s=batch, ok=1)
        out.update(peak_rss_MB=peak_rss_mb(), import_rss_MB=base_rss)
        return out
    if kind in ("python-control", "sampled"):
        sc = monte_carlo_runs(1, t_final, exact)[0]
        kw = {"method": job["method"]} if "method" in job else {}
        if backend is not None:
            kw["backend"] = backend
            start = time.perf_counter()
            ib.simulate(sc.replace(t_final=0.1), controller, kind, **kw)   # warm-up
            out["first_call_s"] = time.perf_counter() - start
        start = time.perf_counter()
        res = ib.simulate(sc, controller, kind, **kw)
        wall = time.perf_counter() - start
        m = ib.steady_state_metrics(res)
        out.update(n=1, wall_s=wall, per_run_s=wall, runs_per_s=1.0 / wall,
                   max_abs_error_px_x=m["max_abs_error_px"]["x"], ok=1)
    else:
        n = job["n"]
        runs = monte_carlo_runs(n, t_final, exact)
        progress = None
        bar = None
        if job.get("progress"):
            try:
                from tqdm import tqdm
                unit = "runs" if kind == "sweep" else "periods"
                bar = tqdm(total=n if kind == "sweep" else None, unit=unit, leave=False,
                           desc=f"{kind} {controller} N={n}", file=sys.stderr)

                def progress(done, total):
                    bar.total = total
                    bar.update(done - bar.n)
            except ImportError:
                pass
        kw = dict(keep=job.get("keep", "metrics"), decimate=job.get("decimate", 1))
        if backend is not None:
            kw["backend"] = backend
        if job.get("threads") is not None:
            kw["threads"] = job["threads"]
        if kind == "batch":
            start = time.perf_counter()
            ib.simulate_batch([r.replace(t_final=0.1) for r in runs[:2]], controller, **kw)
            out["first_call_s"] = time.perf_counter() - start
        start = time.perf_counter()
        if kind == "batch":
            res = ib.simulate_batch(runs, controller, progress=progress, **kw)
        else:
            with cf.ProcessPoolExecutor(max_workers=job["workers"],
                                        mp_context=mp.get_context("spawn")) as ex:
                res = ib.run_sweep(runs, controller, executor=ex, progress=progress, **kw)
        wall = time.perf_counter() - start
        if bar is not None:
            bar.close()
        out.update(wall_s=wall, per_run_s=wall / n, runs_per_s=n / wall,
                   max_abs_error_px_x=float(res.metrics["max_abs_error_px_x"][0]),
                   ok=int(res.ok.sum()), status={s: int((res.status == s).sum())
                                                 for s in sorted(set(res.status.tolist()))})
    out.update(peak_rss_MB=peak_rss_mb(), import_rss_MB=base_rss)
    return out


def _child(job, conn):
    if job.get("cache_dir"):          # before numba is imported: an empty cache, a cold compile
        os.environ["NUMBA_CACHE_DIR"] = job["cache_dir"]
    try:
        conn.send(_measure(job))
    except BaseException as exc:  # report, do not hang the parent
        conn.send(dict(job, error=f"{type(exc).__name__}: {exc}"))
    finally:
        conn.close()


def run_job(job: dict, timeout: float) -> dict:
    """``_measure(job)`` in a fresh spawned process, ended after ``timeout`` [s]."""
    ctx = mp.get_context("spawn")
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(job, send))
    proc.start()
    send.close()
    result = recv.recv() if recv.poll(timeout) else None
    if result is None:
        proc.terminate()
    proc.join()
    if result is None:
        return dict(job, error=f"timeout after {timeout:g} s")
    return result


def machine_info() -> dict:
    import control
    import numpy
    import scipy

    import ibvt_ctrl
    info = dict(date_utc=_dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC"),
                python=platform.python_version(), platform=platform.platform(),
                processor=platform.processor() or platform.machine(), cpu_count=os.cpu_count(),
                numpy=numpy.__version__, scipy=scipy.__version__, control=control.__version__,
                ibvt_ctrl=ibvt_ctrl.__version__)
    try:
        import numba
        info["numba"] = numba.__version__
    except ImportError:
        info["numba"] = None
    try:
        with open("/proc/cpuinfo") as f:
            names = [ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")]
        if names:
            info["cpu_model"] = names[0]
        info["load_average_start"] = tuple(round(v, 2) for v in os.getloadavg())
    except OSError:
        pass
    return info


def fmt_table(rows) -> list[str]:
    head = ("controller", "engine", "N", "wall [s]", "per run [s]", "runs/s",
            "× vs python-control", "peak RSS [MB]", "peak − imports [MB]", "ok")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        ratio = r.get("speedup_vs_python_control")
        engine = r["kind"] + (f" ({r['workers']} proc)" if r["kind"] == "sweep" else "")
        if r["kind"] == "python-control":
            engine += f" ({r['method']})"
        if r.get("backend"):
            engine += f", {r['backend']}"
        if r.get("threads"):
            engine += f", {r['threads']} thread"
        if r.get("keep") == "traces":
            engine += f", traces /{r['decimate']}"
        lines.append("| " + " | ".join([
            r["controller"] + (" (exact sgn)" if r.get("exact_sgn") else ""), engine,
            str(r["n"]), f"{r['wall_s']:.2f}", f"{r['per_run_s']:.4g}", f"{r['runs_per_s']:.3g}",
            "—" if ratio is None else f"{ratio:.1f}", f"{r['peak_rss_MB']:.0f}",
            f"{r['peak_rss_MB'] - r['import_rss_MB']:.0f}", f"{r['ok']}/{r['n']}"]) + " |")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="reports/benchmark", help="output folder (report.md, metrics.json)")
    ap.add_argument("--t-final", type=float, default=20.0, help="horizon [s] (paper: 20)")
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 100, 1000], help="batch sizes N")
    ap.add_argument("--workers", type=int, default=os.cpu_count(), help="sweep processes")
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    ap.add_argument("--exact-sgn", action="store_true",
                    help="also the adaptive-eso with the exact sgn (python-control: ~50 s)")
    ap.add_argument("--no-sweep", action="store_true", help="skip the process-pool sweep")
    ap.add_argument("--no-traces", action="store_true", help="skip the traces-memory run")
    ap.add_argument("--no-numpy-batch", action="store_true",
                    help="skip the numpy (Python) backend of the batch engine (N = 10)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    ap.add_argument("--pc-methods", nargs="+", default=["LSODA", "RK45"],
                    help="solve_ivp methods of the python-control engine (LSODA: its default)")
    ap.add_argument("--timeout", type=float, default=900.0, help="per measurement [s]")
    args = ap.parse_args(argv)

    info = machine_info()
    T = args.t_final
    jobs = []
    variants = [(c, False) for c in args.controllers]
    if args.exact_sgn and "adaptive-eso" in args.controllers:
        variants.append(("adaptive-eso", True))
    big = max(args.sizes)
    import tempfile
    cold_dir = tempfile.mkdtemp(prefix="ibvt-numba-cold-")
    for c, exact in variants:
        common = dict(controller=c, t_final=T, exact_sgn=exact, progress=not args.no_progress)
        if not exact:
            # Cold: an empty numba cache (compiles); then two processes on the cache the
            # cold run filled (the first of them may recompile the parallel batch loop,
            # whose cache entry numba files against the sampled loop it compiled with).
            jobs.append(dict(common, kind="compile", cache="cold",
                             cache_dir=os.path.join(cold_dir, c)))
            for which in ("warm, 1st process", "warm, 2nd process"):
                jobs.append(dict(common, kind="compile", cache=which,
                                 cache_dir=os.path.join(cold_dir, c)))
        for method in args.pc_methods:
            jobs.append(dict(common, kind="python-control", method=method))
        for backend in ("compiled", "numpy", "reference"):
            jobs.append(dict(common, kind="sampled", backend=backend))
        for n in args.sizes:
            jobs.append(dict(common, kind="batch", n=n, backend="compiled"))
        jobs.append(dict(common, kind="batch", n=big, backend="compiled", threads=1))
        if not args.no_numpy_batch:
            # The same loop as Python, run after run: ~0.9 s a run, so a small batch.
            jobs.append(dict(common, kind="batch", n=min(big, 10), backend="numpy"))
        if not args.no_sweep:
            jobs.append(dict(common, kind="sweep", n=big, workers=args.workers,
                             backend="compiled"))
    if not args.no_traces:
        jobs.append(dict(controller=args.controllers[-1], t_final=T, kind="batch", n=big,
                         keep="traces", decimate=10, progress=not args.no_progress,
                         backend="compiled"))
    rows, failed = [], []
    for job in jobs:
        print(f"[{time.strftime('%H:%M:%S')}] {job['kind']} {job['controller']}"
              f"{' exact sgn' if job.get('exact_sgn') else ''} N={job.get('n', 1)}"
              f"{' traces' if job.get('keep') == 'traces' else ''} ...", file=sys.stderr, flush=True)
        r = run_job(job, args.timeout)
        if "error" in r:
            print(f"    FAILED: {r['error']}", file=sys.stderr, flush=True)
            failed.append(r)
            continue
        rows.append(r)
        print(f"    {r['wall_s']:.2f} s, {r['runs_per_s']:.3g} runs/s, peak {r['peak_rss_MB']:.0f} MB",
              file=sys.stderr, flush=True)
    compile_rows = [r for r in rows if r["kind"] == "compile"]
    rows = [r for r in rows if r["kind"] != "compile"]
    for r in rows:
        # Against the fastest python-control method measured for this controller.
        refs = [q for q in rows if q["kind"] == "python-control"
                and q["controller"] == r["controller"]
                and q.get("exact_sgn", False) == r.get("exact_sgn", False)]
        ref = min(refs, key=lambda q: q["per_run_s"]) if refs else None
        r["speedup_vs_python_control"] = (None if ref is None or r["kind"] == "python-control"
                                          else ref["per_run_s"] / r["per_run_s"])
    try:
        info["load_average_end"] = tuple(round(v, 2) for v in os.getloadavg())
    except OSError:
        pass

    targets = []
    for c, exact in variants:
        label = c + (" (exact sgn)" if exact else "")
        samp = next((r for r in rows if r["kind"] == "sampled" and r["controller"] == c
                     and r["exact_sgn"] == exact and r.get("backend") == "compiled"), None)
        ratio = None if samp is None else samp["speedup_vs_python_control"]
        if ratio is None:
            targets.append(f"- sampled ≥ 30× faster than python-control, {label}: not measured")
        else:
            targets.append(f"- sampled ≥ 30× faster than python-control (its fastest method), "
                           f"{label}: {ratio:.1f}× — {'met' if ratio >= 30 else 'NOT met'}")
        for r in rows:
            if r["controller"] == c and r.get("exact_sgn", False) == exact and r["n"] == 1000 \
                    and r.get("keep", "metrics") == "metrics" and r["kind"] in ("batch", "sweep"):
                how = ("one process" + (", one thread" if r.get("threads") == 1 else
                                        f", {info['cpu_count']} threads")
                       if r["kind"] == "batch" else f"sweep, {r['workers']} processes")
                targets.append(f"- 1000 runs of {T:g} s in ≤ 20 s, {label}, {how}: "
                               f"{r['wall_s']:.1f} s — {'met' if r['wall_s'] <= 20 else 'NOT met'}")
    table = fmt_table(rows)
    compile_lines = ["| controller | numba cache | first compiled run, sampled [s] | "
                     "first compiled batch [s] |", "|---|---|---|---|"]
    compile_lines += [f"| {r['controller']} | {r['cache']} | {r['sampled_first_s']:.2f} | "
                      f"{r['batch_first_s']:.2f} |" for r in compile_rows]
    print("\n".join(table))
    print("\n".join(compile_lines))
    print("\n".join(targets))

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cmd = "python benchmarks/bench_engines.py " + " ".join(argv if argv is not None else sys.argv[1:])
    md = [f"# Engine benchmark (paper scenario, {T:g} s)", "",
          f"Measured {info['date_utc']} on {info.get('cpu_model', info['processor'])}, "
          f"{info['cpu_count']} cores; Python {info['python']}, numpy {info['numpy']}, "
          f"numba {info.get('numba')}, "
          f"scipy {info['scipy']}, python-control {info['control']}; load average at start "
          f"{info.get('load_average_start')}, at end {info.get('load_average_end')}.", "",
          f"Command: `{cmd.strip()}`", "",
          "Batch and sweep runs: a Monte Carlo set (seed "
          f"{MONTE_CARLO_SEED}) around the paper scenario — initial image point ±20 px, true "
          "motor R, K2 ±5 %, Coriolis coefficient ±10 %, nominal controller model. Each "
          "measurement runs in a fresh process; peak RSS is that process's high-water mark "
          "(VmHWM; the imports alone take the `import_rss_MB` of metrics.json; a sweep's "
          "worker processes are not included). The sampled and batch rows are timed after a "
          "warm-up call in the same process (its time, which includes loading or compiling "
          "the numba code, is `first_call_s` in metrics.json).", "", *table, "",
          "## One-off cost of the compiled backend", "",
          "The first compiled call of a process compiles the kernels (cold: empty numba "
          "cache) or loads their machine code from numba's on-disk cache (warm); a 0.1 s "
          "run, then a batch of two.", "", *compile_lines, "",
          "## Targets", "", *targets, ""]
    (out / "report.md").write_text("\n".join(md), encoding="utf-8")
    (out / "metrics.json").write_text(json.dumps(dict(machine=info, command=cmd.strip(),
                                                      results=rows, compile=compile_rows,
                                                      failed=failed), indent=2, default=str),
                                      encoding="utf-8")
    print(f"wrote {out / 'report.md'} and {out / 'metrics.json'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
