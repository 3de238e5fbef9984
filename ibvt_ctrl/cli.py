"""Command-line interface ``ibvt-ctrl``. The only module that reads ``sys.argv``,
writes files or prints."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from .errors import IbvtError
from .scenario import SCENARIOS, get_scenario
from .sim.openloop import simulate_open_loop

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ibvt-ctrl",
        description="Image-based visual tracking adaptive control of mobile robots "
                    "(python-control toolkit).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    ol = sub.add_parser(
        "open-loop", help="simulate the plant under constant motor voltages",
        description="Simulate the camera-robot-motor plant (eqs. 12-14) under constant "
                    "motor voltages with python-control and print what happened.")
    ol.add_argument("--scenario", default="still", choices=sorted(SCENARIOS),
                    help="named scenario giving the initial state, target motion and "
                         "disturbances (default: %(default)s)")
    ol.add_argument("--u1", type=float, default=-1.0,
                    help="left motor voltage [V] (default: %(default)s)")
    ol.add_argument("--u2", type=float, default=-1.0,
                    help="right motor voltage [V] (default: %(default)s)")
    ol.add_argument("--t-final", type=float, default=2.0,
                    help="horizon [s] (default: %(default)s)")
    ol.add_argument("--json", type=Path, default=None, metavar="FILE",
                    help="also write the final state and summary to FILE as JSON")
    return parser


def _open_loop(args) -> int:
    sc = get_scenario(args.scenario)
    res = simulate_open_loop(sc, (args.u1, args.u2), t_final=args.t_final)
    s_px = res.s_px
    summary = {
        "scenario": sc.name,
        "u_V": [args.u1, args.u2],
        "t_final_s": float(res.t[-1]),
        "s0_px": s_px[0].round(3).tolist(),
        "s_final_px": s_px[-1].round(3).tolist(),
        "Z_final_m": round(float(res["Z"][-1]), 6),
        "w_final_rad_s": [round(float(res["w1"][-1]), 6), round(float(res["w2"][-1]), 6)],
        "v_final_m_s": round(float(res["v"][-1]), 6),
        "omega_final_rad_s": round(float(res["omega"][-1]), 6),
        "wall_time_s": round(res.wall_time_s, 4),
    }
    print(f"open-loop plant simulation, scenario {sc.name!r}, u = [{args.u1:g}, {args.u2:g}] V,"
          f" {summary['t_final_s']:g} s with python-control ({res.wall_time_s:.2f} s wall)")
    print(f"  image point  s(0) = {summary['s0_px']} px  ->  s(T) = {summary['s_final_px']} px")
    print(f"  target depth Z(T) = {summary['Z_final_m']:.4f} m")
    print(f"  wheel speeds ϖ(T) = {summary['w_final_rad_s']} rad/s, "
          f"v = {summary['v_final_m_s']:.4f} m/s, ω = {summary['omega_final_rad_s']:.4f} rad/s")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2) + "\n")
        print(f"  wrote {args.json}")
    return 0


def main(argv=None) -> int:
    """Entry point of the ``ibvt-ctrl`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "open-loop":
            return _open_loop(args)
    except IbvtError as exc:
        print(f"ibvt-ctrl: simulation stopped: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    except ValueError as exc:
        print(f"ibvt-ctrl: error: {exc}", file=sys.stderr)
        return 2
    parser.error(f"unknown command {args.command!r}")
    return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
