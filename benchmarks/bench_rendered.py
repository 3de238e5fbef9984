"""Benchmark of the rendered camera in the sampled engine (issue 15, docs/performance.md).

**Rendered runs.** 20 s of the robot scenario through rendered frames with the settings of
``analysis/robot_rendered.toml`` (5 ms exposure: motion blur, shot + read noise; its
camera tuning of the controllers), the control loop included, on **one core**: numba is
limited to one thread (``NUMBA_NUM_THREADS=1``) and OpenCV to one (``cv2.setNumThreads(1)``),
both before anything is imported. For each controller, after one warm-up run (numba's
loading or compiling), N timed ``simulate(..., "sampled")`` calls: the run's wall time
(``SimulationResult.wall_time_s``: frame 0 to the last frame, rendering and detection
included), the real-time factor (simulated / wall), and per frame [ms]: render, detect
(``RenderedFrames.render_s``, ``.detect_s``), the compiled loop's call (controller step +
plant over the frame; timed around each call by a thin wrapper of the loop function) and
the rest (Python bookkeeping of :func:`~ibvt_ctrl.sim.rendered.run_rendered`: the frame's
view of the state, slicing, copying the resume point). The same at 1 m and 3 m targets
(``robot_scenario(d, 0.0)`` with the file's camera conditions and tuning; the file is the
2 m case). Median of the N runs; the minimum of the wall time beside it.

**A/B of the ideal-camera engines** (``--ab OLD NEW``): two source trees, e.g. the commit
before the loop change ``cb37d28`` in a worktree and the current one. Each round runs one
fresh process per tree (alternating, old first), with ``PYTHONPATH`` set to that tree and
its own ``NUMBA_CACHE_DIR`` (warmed by one process per tree first); each process times
(a) one ``simulate(paper_scenario(), "adaptive-eso", "sampled")`` call, fastest of 7
after a warm-up, and (b) ``simulate_batch`` of the 1000-run Monte Carlo set of
``bench_engines.monte_carlo_runs`` (perturbed image point and plant) on 2 threads, after
a warm-up batch of two. Min and median over the rounds per tree.

Speed is measured here, never asserted in the tests.

Usage::

    python benchmarks/bench_rendered.py                      # 4 controllers, 3 repeats
    python benchmarks/bench_rendered.py --controllers robust-eso --repeats 5
    git worktree add /tmp/ab-old 03e3e2f && git worktree add /tmp/ab-new HEAD
    python benchmarks/bench_rendered.py --ab /tmp/ab-old /tmp/ab-new --rounds 6
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

CONTROLLERS = ("robust-eso", "kalman-vse", "adaptive-eso", "backstepping")
SCENARIO_FILE = Path(__file__).resolve().parent.parent / "analysis" / "robot_rendered.toml"
HERE = Path(__file__).resolve().parent


def one_core() -> None:
    """numba and OpenCV on one thread: call before numba or cv2 is imported."""
    os.environ["NUMBA_NUM_THREADS"] = "1"
    import cv2
    cv2.setNumThreads(1)


class TimedLoop:
    """The loop function with the time of its calls summed in ``seconds`` (its other
    attributes, e.g. numba's ``signatures``, are the loop's)."""

    def __init__(self, loop):
        self.loop = loop
        self.seconds = 0.0
        self.calls = 0

    def __call__(self, *args):
        start = time.perf_counter()
        out = self.loop(*args)
        self.seconds += time.perf_counter() - start
        self.calls += 1
        return out

    def __getattr__(self, name):
        return getattr(self.loop, name)


def rendered_scenarios(path: Path = SCENARIO_FILE) -> dict:
    """The scenario file (2 m) and the robot scenario at 1 m and 3 m with its camera
    conditions, parameters (gains) and controller options."""
    import tomllib

    import ibvt_ctrl as ib
    from ibvt_ctrl.config import scenario_from_mapping

    sc = scenario_from_mapping(tomllib.loads(path.read_text()), source=str(path))
    out = {}
    for d in (1.0, 2.0, 3.0):
        out[d] = sc if d == 2.0 else ib.robot_scenario(
            d, 0.0, params=sc.params, camera_conditions=sc.camera_conditions,
            controller_options=sc.controller_options, t_final=sc.t_final,
            steady_state_from=sc.steady_state_from)
    return out


def time_rendered(sc, controller: str, repeats: int) -> dict:
    """Median (and min of the wall) over ``repeats`` rendered runs, after one warm-up."""
    import ibvt_ctrl as ib
    from ibvt_ctrl.sim import engines

    made = []
    original = engines.loop_function

    def timed_loop_function(*args, **kw):
        made.append(TimedLoop(original(*args, **kw)))
        return made[-1]

    engines.loop_function = timed_loop_function
    try:
        start = time.perf_counter()
        try:
            ib.simulate(sc, controller, "sampled")                    # warm-up
        except ib.SimulationError as exc:    # the run fails: reported, not timed
            return dict(failed=f"{type(exc).__name__} at t = {getattr(exc, 't', float('nan')):.2f} s")
        first = time.perf_counter() - start
        rows = []
        for _ in range(repeats):
            start = time.perf_counter()
            res = ib.simulate(sc, controller, "sampled")
            call = time.perf_counter() - start
            fr = res.info["rendered"]
            n = len(res.t)
            loop_s = made[-1].seconds
            rows.append(dict(wall=res.wall_time_s, call=call, render=fr.render_s / n,
                             detect=fr.detect_s / n, loop=loop_s / n,
                             rest=(res.wall_time_s - fr.render_s - fr.detect_s - loop_s) / n,
                             lost=fr.n_lost, frames=n))
    finally:
        engines.loop_function = original
    err = ib.steady_state_metrics(res)["max_abs_error_px"]["x"]
    med = {k: statistics.median(r[k] for r in rows) for k in rows[0]}
    med.update(wall_min=min(r["wall"] for r in rows), first=first,
               rtf=sc.t_final / med["wall"], max_e_x=err)
    return med


def main_rendered(args) -> None:
    one_core()
    import cv2
    import numba

    rows = []
    scenarios = rendered_scenarios()
    for c in args.controllers:
        for d in args.distances:
            r = time_rendered(scenarios[d], c, args.repeats)
            r.update(controller=c, distance=d)
            rows.append(r)
            note = r["failed"] if "failed" in r else f"{r['wall']:.2f} s"
            print(f"  {c} {d:g} m: {note}", file=sys.stderr, flush=True)
    T = scenarios[2.0].t_final
    frames = next((r["frames"] for r in rows if "frames" in r), 0)
    print(f"Rendered camera, robot scenario {T:g} s ({frames} frames of 10 ms, "
          f"{SCENARIO_FILE.name}: 5 ms exposure, shot + read noise), one core "
          f"(NUMBA_NUM_THREADS={numba.config.NUMBA_NUM_THREADS}, cv2 threads "
          f"{cv2.getNumThreads()}); median of {args.repeats} runs after a warm-up")
    head = ("controller", "target", "wall [s]", "min [s]", "× real time", "render [ms]",
            "detect [ms]", "loop call [ms]", "bookkeeping [ms]", "lost", "max |e_x| [px]",
            "≤ 5 s")
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        if "failed" in r:
            print(f"| {r['controller']} | {r['distance']:g} m | failed: {r['failed']} |"
                  + " — |" * (len(head) - 3))
            continue
        print(f"| {r['controller']} | {r['distance']:g} m | {r['wall']:.2f} | "
              f"{r['wall_min']:.2f} | {r['rtf']:.1f} | {1e3 * r['render']:.3f} | "
              f"{1e3 * r['detect']:.3f} | {1e3 * r['loop']:.4f} | {1e3 * r['rest']:.4f} | "
              f"{r['lost']:.0f} | {r['max_e_x']:.2f} | {'met' if r['wall'] <= 5.0 else 'NOT met'} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))


# --- A/B of the ideal-camera engines -------------------------------------------------------

def ab_child() -> None:
    """One A/B measurement in this process (the tree on PYTHONPATH); prints JSON."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_engines", HERE / "bench_engines.py")
    be = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(be)
    import ibvt_ctrl as ib

    sc = ib.paper_scenario()
    ib.simulate(sc, "adaptive-eso", "sampled")                        # warm-up
    single = []
    for _ in range(7):
        start = time.perf_counter()
        ib.simulate(sc, "adaptive-eso", "sampled")
        single.append(time.perf_counter() - start)
    runs = be.monte_carlo_runs(1000, sc.t_final)
    ib.simulate_batch([r.replace(t_final=0.1) for r in runs[:2]], "adaptive-eso", threads=2)
    start = time.perf_counter()
    res = ib.simulate_batch(runs, "adaptive-eso", threads=2)
    batch = time.perf_counter() - start
    print(json.dumps(dict(tree=str(Path(ib.__file__).resolve().parent.parent),
                          single_s=min(single), batch_s=batch, ok=int(res.ok.sum()))))


def main_ab(args) -> None:
    trees = {"old": Path(args.ab[0]).resolve(), "new": Path(args.ab[1]).resolve()}
    env0 = {k: v for k, v in os.environ.items() if k not in ("NUMBA_NUM_THREADS",)}

    def child(name):
        env = dict(env0, PYTHONPATH=str(trees[name]),
                   NUMBA_CACHE_DIR=f"{args.cache_prefix}-{name}")
        out = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--ab-child"],
                             env=env, cwd=str(trees[name]), capture_output=True, text=True,
                             check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        if Path(r["tree"]) != trees[name]:
            raise RuntimeError(f"{name}: imported ibvt_ctrl from {r['tree']}, not {trees[name]}")
        return r

    for name in trees:                                                # warm each cache once
        child(name)
    got = {name: [] for name in trees}
    for i in range(args.rounds):
        for name in trees:
            r = child(name)
            got[name].append(r)
            print(f"  round {i + 1} {name}: single {1e3 * r['single_s']:.1f} ms, "
                  f"batch {r['batch_s']:.2f} s", file=sys.stderr, flush=True)
    print(f"A/B of the ideal-camera engines, {args.rounds} rounds of fresh processes "
          f"(alternating old/new): old = {trees['old']}, new = {trees['new']}")
    print("| measurement | old min | old median | new min | new median | change of min |")
    print("|---|---|---|---|---|---|")
    for key, label, unit, scale in (
            ("single_s", "(a) simulate(paper, adaptive-eso, sampled), fastest of 7", "ms", 1e3),
            ("batch_s", "(b) simulate_batch 1000 runs, 2 threads", "s", 1.0)):
        o = [r[key] * scale for r in got["old"]]
        n = [r[key] * scale for r in got["new"]]
        print(f"| {label} [{unit}] | {min(o):.3g} | {statistics.median(o):.3g} | "
              f"{min(n):.3g} | {statistics.median(n):.3g} | "
              f"{100 * (min(n) / min(o) - 1):+.1f} % |")
    if args.json:
        Path(args.json).write_text(json.dumps(got, indent=2))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    ap.add_argument("--distances", nargs="+", type=float, default=[2.0, 1.0, 3.0],
                    choices=[1.0, 2.0, 3.0], help="target distances [m] (2 m: the file)")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per figure")
    ap.add_argument("--ab", nargs=2, metavar=("OLD", "NEW"),
                    help="A/B the ideal-camera engines of two source trees instead")
    ap.add_argument("--rounds", type=int, default=6, help="A/B rounds")
    ap.add_argument("--cache-prefix", default="/tmp/ibvt-ab-numba",
                    help="NUMBA_CACHE_DIR of each A/B tree: PREFIX-old, PREFIX-new")
    ap.add_argument("--json", help="also write the figures to this file")
    ap.add_argument("--ab-child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.ab_child:
        ab_child()
    elif args.ab:
        main_ab(args)
    else:
        main_rendered(args)


if __name__ == "__main__":
    main()
