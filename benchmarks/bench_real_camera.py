"""The real-camera targets of issue 22, measured: robust-eso and kalman-vse on the ``robot``
scenario through cameras a robot has.

Every row of the issue's target table is run: the ``robot`` scenario (±12 V, field of view
on) from every start of the robot grid (1, 2, 3 m × x0 = -150, 0, 150 px), ``--seeds``
camera seeds for each random condition, the true image error after 20 s (the batch
engine's metrics are of the true state, not of the measured point). The controllers are
told only the camera's noise level (``camera_noise_px``, the row's σ where the camera has
noise; told nothing, a controller assumes 0.1 px) and its latency
(``known_latency_frames``) where the row says it is known; the rest is their defaults. Besides the rows:

- the target is never lost (each row counts the runs that lost it or diverged);
- at 0.5 px of noise, the RMS departure of each motor's voltage from the ideal-camera run
  of the same start (t >= 20 s, every ``--decimate``-th sample) must stay under 2 V;
- the paper scenario at ±12 V with the ideal camera stays under 2.5 px for robust-eso;
- rendered frames (5 ms exposure, shot and read noise, the default tuning, no camera file):
  20 s runs, error from 10 s, 3 seeds, under 1 px.

Not part of ``ibvt-ctrl report``. Usage::

    python benchmarks/bench_real_camera.py                      # 600 s, 10 seeds
    python benchmarks/bench_real_camera.py --t-final 60 --seeds 2 --no-rendered   # quick

Writes ``--out`` (default ``reports/benchmark/real-camera.json``) with the machine, the
settings, and per controller and row the worst |e_x|, |e_y| over the runs that kept the
target, the runs lost, the target and whether it is met. Prints the table.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import sys
import time
from pathlib import Path

from ibvt_ctrl.analysis.real_camera import (  # noqa: E402  (the table lives in the package)
    CONTROLLERS,
    GRID,
    ROWS,
    paper_row,
    rendered_row,
    row_runs,
    summarize,
    voltage_departure,
)


def _json_safe(o):
    """``o`` with NaN (no run to measure) written as null."""
    if isinstance(o, dict):
        return {k: _json_safe(v) for k, v in o.items()}
    if isinstance(o, list):
        return [_json_safe(v) for v in o]
    return None if isinstance(o, float) and o != o else o


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-final", type=float, default=600.0, help="horizon [s] (600)")
    ap.add_argument("--seeds", type=int, default=10, help="camera seeds of a random row")
    ap.add_argument("--rendered-seeds", type=int, default=3)
    ap.add_argument("--decimate", type=int, default=10,
                    help="every n-th sample in the voltage departure")
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    ap.add_argument("--no-rendered", action="store_true")
    ap.add_argument("--derivative", choices=("command-filtered", "analytic"), default=None,
                    help="the controllers' ϖ̇_d, τ̇_d (default: each controller's)")
    ap.add_argument("--out", default="reports/benchmark/real-camera.json")
    args = ap.parse_args(argv)
    if not (args.t_final > 20.0):
        ap.error(f"--t-final = {args.t_final} must be > 20 s (the error is taken after 20 s)")
    if args.seeds < 1 or args.rendered_seeds < 1 or args.decimate < 1:
        ap.error("--seeds, --rendered-seeds and --decimate must be >= 1")
    import ibvt_ctrl as ib

    seeds = list(range(1, args.seeds + 1))
    options = {} if args.derivative is None else {"derivative": args.derivative}
    start = time.perf_counter()
    results = {}
    for controller in args.controllers:
        rows = {}
        for name, changes, known, target, random in ROWS:
            t0 = time.perf_counter()
            batch = ib.simulate_batch(row_runs(changes, known, seeds if random else [0],
                                               args.t_final, options=options), controller)
            rows[name] = dict(summarize(batch, target), wall_s=time.perf_counter() - t0)
            r = rows[name]
            print(f"{controller:11s} {name:62s} max |e| = ({r['max_abs_e_x_px']:.3g}, "
                  f"{r['max_abs_e_y_px']:.3g}) px, lost {r['lost']}/{r['runs']}, target "
                  f"{target:g} px: {'met' if r['met'] else 'NOT met'}", flush=True)
        rows["voltage departure at 0.5 px"] = voltage_departure(
            controller, args.t_final, seeds, args.decimate, options=options)
        r = rows["voltage departure at 0.5 px"]
        print(f"{controller:11s} {'voltage RMS departure at 0.5 px':62s} {r['rms_departure_V_max']:.3g}"
              f" V (lost {r['lost']}), target 2 V: {'met' if r['met'] else 'NOT met'}",
              flush=True)
        if not args.no_rendered:
            rows["rendered frames"] = rendered_row(controller, args.rendered_seeds,
                                                   options=options)
            r = rows["rendered frames"]
            print(f"{controller:11s} {'rendered frames, 5 ms, shot + read noise':62s} "
                  f"{r['max_abs_e_px']:.3g} px (lost {r['lost']}/{r['runs']}), target 1 px: "
                  f"{'met' if r['met'] else 'NOT met'}", flush=True)
        results[controller] = rows
    paper = [paper_row(None, options), paper_row(0.0)]
    for r in paper:
        told = "nothing" if r["told_noise_px"] is None else f"{r['told_noise_px']:g} px"
        print(f"robust-eso  paper scenario ±12 V, ideal camera, told {told}: "
              f"({r['max_abs_e_x_px']:.3g}, {r['max_abs_e_y_px']:.3g}) px, target 2.5 px: "
              f"{'met' if r['met'] else 'NOT met'}")
    out = dict(
        machine=dict(date_utc=_dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
                     python=platform.python_version(), platform=platform.platform(),
                     cpu_count=os.cpu_count(), ibvt_ctrl=ib.__version__),
        settings=dict(t_final_s=args.t_final, seeds=args.seeds,
                      rendered_seeds=args.rendered_seeds, decimate=args.decimate,
                      grid=[list(g) for g in GRID], error_from_s=20.0, voltage_limit_V=12.0,
                      derivative=args.derivative or "each controller's default"),
        results=results, paper_scenario_robust_eso=paper,
        wall_s=time.perf_counter() - start)
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_json_safe(out), indent=2))
    print(f"wrote {path} ({out['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
