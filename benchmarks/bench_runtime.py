"""What one ``RuntimeController.step`` costs (issue 24, item 1): a 60 s robot run of each
controller recorded by the sampled engine (robust-eso and kalman-vse through 0.2 px of
noise, told; the paper's designs, which lose the target under noise, an ideal camera),
replayed frame by frame
through ``ib.RuntimeController``; the median and the 99th percentile of the wall time per
call, and the compiled step kernel's own cost for comparison (the sampled engine's frames:
its loop's wall time over its frames, plant integration included). Not part of the report.

Usage::

    python benchmarks/bench_runtime.py            # prints a table, writes the JSON
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

import ibvt_ctrl as ib
from ibvt_ctrl.sensing import CameraConditions

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    rows = {}
    for controller in ("robust-eso", "kalman-vse", "adaptive-eso", "backstepping"):
        noisy = controller in ("robust-eso", "kalman-vse")    # (the paper's designs lose
        sc = ib.robot_scenario(2.0, 0.0, t_final=60.0)       # the target under noise)
        if noisy:
            sc = sc.replace(camera_conditions=CameraConditions(noise_px=0.2, seed=1))
        opts = dataclasses.replace(sc.controller_options,
                                   camera_noise_px=0.2 if noisy else 0.0)
        res = ib.simulate(sc, controller, engine="sampled", options=opts)
        point = np.column_stack([res["x_meas_px"], res["y_meas_px"]])
        fresh = res["image_ok"] > 0.5
        w = np.column_stack([res["w1"], res["w2"]])
        tau = np.column_stack([res["tau1"], res["tau2"]])
        rt = ib.RuntimeController.from_scenario(sc, controller, opts)
        rt.step(0.0, point[0], w[0], tau[0])        # (compiles or loads the kernel)
        times = []
        for _ in range(3):
            rt.reset()
            for k, t in enumerate(res.t):
                p = point[k] if fresh[k] else None
                t0 = time.perf_counter_ns()
                rt.step(t, p, w[k], tau[k])
                times.append(time.perf_counter_ns() - t0)
        us = np.array(times) / 1e3
        rows[controller] = dict(frames=int(res.t.size), median_us=float(np.median(us)),
                                p99_us=float(np.percentile(us, 99)),
                                engine_us_per_frame=1e6 * res.wall_time_s / res.t.size,
                                backend=rt.backend)
        print(f"{controller:13s} step median {rows[controller]['median_us']:6.2f} µs, p99 "
              f"{rows[controller]['p99_us']:6.2f} µs; the engine's frame (plant included) "
              f"{rows[controller]['engine_us_per_frame']:6.2f} µs ({rt.backend})")
    out = dict(date=_dt.date.today().isoformat(),
               machine=dict(platform=platform.platform(), cpus=os.cpu_count(),
                            python=sys.version.split()[0]), rows=rows)
    path = ROOT / "reports" / "benchmark" / "runtime.json"
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
