"""Issue 24, measured: every controller on the robot grid for 60 s on MuJoCo (μ = 2, and for
robust-eso the other floors of ``ibvt_ctrl.analysis.physics.FLOORS``) against the sampled
engine, and what 20 s of the robot scenario on MuJoCo costs on one core.

The controllers are told the camera is ideal (``camera_noise_px = 0``), ±12 V, the error
window from 20 s. A run whose voltage still touches the limit in the window is marked
saturated: its numbers are round-off chaotic (the two physics then part trace by trace; the
comparison is of sizes). Not part of the report (``ibvt-ctrl report mujoco`` runs a subset).

Usage::

    NUMBA_NUM_THREADS=1 python benchmarks/bench_mujoco.py     # about 5 minutes
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import sys
import time
from pathlib import Path

from ibvt_ctrl.analysis import physics as ph
from ibvt_ctrl.analysis.real_camera import GRID

ROOT = Path(__file__).resolve().parents[1]
CONTROLLERS = ("robust-eso", "kalman-vse", "adaptive-eso", "backstepping")


def _clean(r):
    return {k: v for k, v in r.items() if k != "result"}


def main() -> int:
    t_all = time.perf_counter()
    # the cost of 20 s on one core (the runtime controller and MuJoCo are single-threaded)
    timing = []
    for _ in range(3):
        r = ph.physics_run("robust-eso", (2.0, 0.0), 20.0, ph.FLOORS[0][1])
        timing.append(r["wall_time_s"])
    print(f"20 s of the robot scenario on MuJoCo: {min(timing):.2f} s (best of 3; "
          f"{', '.join(f'{t:.2f}' for t in timing)})", flush=True)
    rows = {}
    for controller in CONTROLLERS:
        floors = ph.FLOORS if controller == "robust-eso" else ph.FLOORS[:1]
        for start in GRID:
            key = f"{controller} {start[0]:g} m {start[1]:+g} px"
            row = {"sampled": _clean(ph.physics_run(controller, start, 60.0))}
            for label, floor in floors:
                row[label] = _clean(ph.physics_run(controller, start, 60.0, floor))
            rows[key] = row
            s, m = row["sampled"], row[ph.FLOORS[0][0]]
            fmt = (lambda r: f"{r['max_abs_e_x_px']:8.3f} px{' sat' if r['saturated'] else ''}"
                   if r["ok"] else "    lost")
            print(f"{key:32s} sampled {fmt(s)}   mujoco μ=2 {fmt(m)}   "
                  + "  ".join(f"{lab}: {fmt(row[lab])}" for lab, _ in floors[1:]), flush=True)
    out = dict(date=_dt.date.today().isoformat(),
               machine=dict(platform=platform.platform(), cpus=os.cpu_count(),
                            python=sys.version.split()[0],
                            numba_threads=os.environ.get("NUMBA_NUM_THREADS")),
               twenty_seconds_wall_s=timing, t_final_s=60.0, rows=rows,
               open_loop=ph.open_loop_agreement(), wall_s=time.perf_counter() - t_all)
    path = ROOT / "reports" / "benchmark" / "mujoco.json"
    path.write_text(json.dumps(out, indent=2, default=float) + "\n")
    print(f"wrote {path} ({out['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
