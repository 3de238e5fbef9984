"""The ramp model of robust-eso's visual observer, measured (``docs/robust.md``, "The ramp
model of the visual observer"): the tables there, reproduced.

1. Ideal camera, ±12 V, 600 s, max |e| from 20 s: the paper scenario and the robot at 2 m,
   the two-state ("constant") and the ramp model at the default, 75 and 30 rad/s.
2. The tuning's held-out runs at 0.2 px (10 random starts, 600 s; ``analysis.tuning.
   compare_held_out``): the camera-aware defaults, the committed tuned file, the same gains
   with the ramp model, and with the ramp model at half the visual bandwidths.
3. The committed 0.2 px tuned file (two-state) at the start (2 m, 0 px), camera seed 101,
   600 s, through its camera and through an ideal one: how much of each axis' max |e| is
   the lag (``docs/tuning.md``).
4. With ``--tune``: robust-eso tuned with the ramp model at 0.2 px and at 0.5 px / 2 frames
   (seed 0, 300 evaluations, ``--budget-s`` a cap only), the voltage departure capped at
   the two-state defaults' training departure, against the committed two-state files on the
   held-out runs (about 3 minutes each on the 2-core machine).

Usage::

    python benchmarks/bench_ramp_model.py            # tables 1 to 3 (about a minute)
    python benchmarks/bench_ramp_model.py --tune     # and 4
"""
from __future__ import annotations

import argparse
import copy
import sys
import time

import ibvt_ctrl as ib
from ibvt_ctrl.analysis import tuning as tu
from ibvt_ctrl.analysis.metrics import steady_state_metrics
from ibvt_ctrl.laws.options import ControllerOptions
from ibvt_ctrl.laws.robust import RobustTuning
from ibvt_ctrl.report.tune import TUNED_DIR, TUNED_SPECS, read_tuned_file, tuned_file_name

RAMP = {"controller": {"robust": {"visual_motion_model": "ramp"}}}


def ideal_camera_table() -> None:
    print("| scenario | ρ [rad/s] | constant: x / y [px] | ramp: x / y [px] |")
    print("|---|---|---|---|")
    cases = (("paper", ib.paper_scenario(t_final=600.0, steady_state_from=20.0)),
             ("robot at 2 m", ib.robot_scenario(2.0, 0.0, t_final=600.0)))
    for name, sc in cases:
        for bw in (None, 75.0, 30.0):
            cells = []
            for model in ("constant", "ramp"):
                o = ControllerOptions(camera_noise_px=0.0, voltage_limit=12.0,
                                      robust=RobustTuning(visual_bandwidth=bw,
                                                          visual_motion_model=model))
                e = steady_state_metrics(ib.simulate(sc, "robust-eso", "sampled",
                                                     options=o))["max_abs_error_px"]
                cells.append(f"{e['x']:.3f} / {e['y']:.3f}")
            print(f"| {name} | {'default' if bw is None else f'{bw:g}'} | {cells[0]} | "
                  f"{cells[1]} |")


def _spec(label):
    return dict(TUNED_SPECS)[label]


def _committed(label) -> dict:
    return read_tuned_file(TUNED_DIR / tuned_file_name("robust-eso", label))


def _row(label, ev) -> None:
    print(f"| {label} | {ev.p95_max_error_px:.3f} | {ev.rms_departure_V:.3f} | {ev.lost} |")


def held_out_table() -> None:
    label = "0.2px"
    spec, protocol = _spec(label), tu.TuneProtocol()
    tuned = _committed(label)
    ramp = tu._merge(tuned, RAMP)
    half = copy.deepcopy(ramp)
    half["controller"]["robust"]["visual_bandwidth"] = [
        0.5 * v for v in tuned["controller"]["robust"]["visual_bandwidth"]]
    variants = {"the camera-aware defaults (two-state)": tu.scenario_mapping(
                    "robust-eso", tu.default_values("robust-eso", spec), spec, protocol),
                "the committed tuned gains (two-state)": tuned,
                "the same gains, ramp model": ramp,
                "the same gains at half the visual bandwidths, ramp model": half}
    res = tu.compare_held_out("robust-eso", variants, spec, protocol)
    print("| robust-eso at 0.2 px, held out | p95 max \\|e\\| [px] | RMS voltage departure [V] "
          "| lost |")
    print("|---|---|---|---|")
    for name, ev in res.items():
        _row(name, ev)


def lag_and_noise() -> None:
    from ibvt_ctrl.sim.batch import simulate_batch

    label = "0.2px"
    mapping = tu._merge(_committed(label), {"steady_state_from": 20.0})
    noisy, ideal, _ = tu.training_scenarios(mapping, [((2.0, 0.0), 101)], t_final=600.0)
    print("| the committed 0.2 px file, 2 m, 0 px | max \\|e_x\\| [px] | max \\|e_y\\| [px] |")
    print("|---|---|---|")
    for name, scs in (("through its camera (seed 101)", noisy), ("through an ideal camera", ideal)):
        m = simulate_batch(scs, "robust-eso").metrics
        print(f"| {name} | {m['max_abs_error_px_x'][0]:.3f} | {m['max_abs_error_px_y'][0]:.3f} |")


def tuned_with_ramp(budget_s: float) -> None:
    print("| camera | two-state tuned file, held out: p95 [px] / departure [V] | "
          "tuned with the ramp model | evaluations (stopped by) |")
    print("|---|---|---|---|")
    for label in ("0.2px", "0.5px-2frames"):
        spec = _spec(label)
        defaults = tu.scenario_mapping("robust-eso", tu.default_values("robust-eso", spec),
                                       spec, tu.TuneProtocol())
        cap = tu.evaluate(defaults, "robust-eso", spec, tu.TuneProtocol()).rms_departure_V
        res = tu.tune("robust-eso", spec, tu.TuneProtocol(departure_cap=cap), base=RAMP,
                      seed=0, budget_s=budget_s)
        held = tu.compare_held_out("robust-eso", {"two": _committed(label), "ramp": res.mapping},
                                   spec, tu.TuneProtocol())
        a, b = held["two"], held["ramp"]
        print(f"| {label} | {a.p95_max_error_px:.3f} / {a.rms_departure_V:.3f} | "
              f"{b.p95_max_error_px:.3f} / {b.rms_departure_V:.3f} | {res.evaluations} "
              f"({res.stopped_by}; cap {cap:.3f} V) |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tune", action="store_true", help="also tune with the ramp model")
    ap.add_argument("--budget-s", type=float, default=900.0,
                    help="each search's wall-time cap [s] (default 900: its 300 evaluations)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    ideal_camera_table()
    print()
    held_out_table()
    print()
    lag_and_noise()
    if args.tune:
        print()
        tuned_with_ramp(args.budget_s)
    print(f"\n({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
