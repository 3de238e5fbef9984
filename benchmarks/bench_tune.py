"""Issue 23, measured: tune robust-eso and kalman-vse for three cameras, verify on the held-out
runs, and trace the trade-off between tracking and voltage noise.

For each controller and each camera of ``ibvt_ctrl.report.tune.TUNED_SPECS`` (0.2 px; 0.5 px
and 2 frames; 1 px, 4 frames and 10 % drops; ±12 V), ``ib.tune`` with the default protocol
and budget (``docs/tuning.md``), seed 0; the tuned file goes to
``analysis/tuned/<controller>-<camera>.toml`` (committed: ``ibvt-ctrl report tune`` verifies
them) and its report folder to ``reports/benchmark/tune/<controller>-<camera>/``. Then the
trade-off: robust-eso at 0.5 px and 2 frames tuned without the voltage cap at several
weights of the voltage departure; the points (training and held-out) and the defaults go in
``reports/benchmark/tune/pareto.png``. Everything measured goes to
``reports/benchmark/tune.json`` with the machine and the wall times.

Usage::

    python benchmarks/bench_tune.py                     # everything (about 40 minutes)
    python benchmarks/bench_tune.py --only robust-eso   # one controller
    python benchmarks/bench_tune.py --no-pareto --held-out-s 60
    python benchmarks/bench_tune.py --only kalman-vse --spec 0.2px --budget-s 900
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import json
import os
import platform
import sys
import time
from pathlib import Path

from ibvt_ctrl.analysis import tuning as tu
from ibvt_ctrl.plotting.tuning import pareto_figure
from ibvt_ctrl.report.framework import save_figure
from ibvt_ctrl.report.tune import (
    TUNED_DIR,
    TUNED_SPECS,
    tuned_file_name,
    tuned_file_text,
    write_tuning,
)

ROOT = Path(__file__).resolve().parents[1]
PARETO_WEIGHTS = (0.0, 0.25, 1.0, 4.0)


def _line(msg):
    print(msg, flush=True)


def _pareto_plot(pareto: dict, folder: Path) -> None:
    """pareto.png from the benchmark's ``pareto`` entry (weights and the defaults)."""
    points = {"tuned, training (weight px/V)": [], "tuned, held out": [], "defaults": []}
    for w, row in pareto.items():
        if w == "defaults":
            continue
        for key, part in (("tuned, training (weight px/V)", "training"),
                          ("tuned, held out", "held_out")):
            points[key].append((row[part]["rms_departure_V"], row[part]["p95_max_error_px"],
                                f"w = {w}"))
    d = pareto["defaults"]
    points["defaults"] = [(d["training"]["rms_departure_V"], d["training"]["p95_max_error_px"],
                           "training"),
                          (d["held_out"]["rms_departure_V"], d["held_out"]["p95_max_error_px"],
                           "held out")]
    folder.mkdir(parents=True, exist_ok=True)
    save_figure(pareto_figure(points, "robust-eso, 0.5 px and 2 frames: error against voltage "
                                      "noise, tuned at four weights"),
                folder / "pareto.png", dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", choices=sorted(tu.TUNABLES), default=None)
    ap.add_argument("--max-evals", type=int, default=300)
    ap.add_argument("--budget-s", type=float, default=300.0,
                    help="each search's wall-time cap [s] (tune's default 300 s): a larger "
                         "one lets a slow machine finish the --max-evals evaluations, so that "
                         "the file is the seed's on any machine")
    ap.add_argument("--held-out-s", type=float, default=600.0)
    ap.add_argument("--no-pareto", action="store_true")
    ap.add_argument("--spec", choices=[label for label, _ in TUNED_SPECS], default=None,
                    help="only this camera; the other rows of --out are kept, marked with "
                         "the date they were measured")
    ap.add_argument("--out", type=Path, default=ROOT / "reports" / "benchmark" / "tune.json")
    ap.add_argument("--replot", action="store_true",
                    help="only redraw pareto.png from the JSON of an earlier run")
    args = ap.parse_args(argv)
    if args.replot:
        _pareto_plot(json.loads(args.out.read_text())["pareto"], args.out.parent / "tune")
        return 0
    protocol = tu.TuneProtocol()
    rows, t_all = {}, time.perf_counter()
    controllers = [args.only] if args.only else list(tu.TUNABLES)
    TUNED_DIR.mkdir(parents=True, exist_ok=True)
    for controller in controllers:
        for label, spec in TUNED_SPECS:
            if args.spec is not None and label != args.spec:
                continue
            t0 = time.perf_counter()
            res = tu.tune(controller, spec, protocol, max_evals=args.max_evals, seed=0,
                          budget_s=args.budget_s)
            default = tu.scenario_mapping(controller, res.default, spec, protocol)
            held = tu.compare_held_out(controller, {"defaults": default, "tuned": res.mapping},
                                       spec, protocol, t_final=args.held_out_s)
            (TUNED_DIR / tuned_file_name(controller, label)).write_text(tuned_file_text(res))
            folder = args.out.parent / "tune" / f"{controller}-{label}"
            write_tuning(res, held, folder, held_out_t=args.held_out_s)
            wall = time.perf_counter() - t0
            d, t = held["defaults"], held["tuned"]
            rows[f"{controller}/{label}"] = dict(
                spec=spec.__dict__, evaluations=res.evaluations, stopped_by=res.stopped_by,
                tune_wall_s=res.wall_time_s, total_wall_s=wall,
                training={"defaults": res.baseline.__dict__, "tuned": res.tuned.__dict__},
                held_out={"defaults": d.__dict__, "tuned": t.__dict__},
                p95_change=t.p95_max_error_px / d.p95_max_error_px - 1.0,
                departure_change=t.rms_departure_V / d.rms_departure_V - 1.0,
                met=bool(t.p95_max_error_px <= 0.7 * d.p95_max_error_px and t.lost <= d.lost
                         and t.rms_departure_V <= d.rms_departure_V))
            _line(f"{controller:11s} {label:20s} held out p95 {d.p95_max_error_px:7.3f} -> "
                  f"{t.p95_max_error_px:7.3f} px ({100 * rows[f'{controller}/{label}']['p95_change']:+.1f} %), "
                  f"departure {d.rms_departure_V:.3f} -> {t.rms_departure_V:.3f} V, lost "
                  f"{d.lost}/{t.lost}; {res.evaluations} evals, {wall:.0f} s")
    pareto = {}
    if not args.no_pareto and args.spec is None and (args.only in (None, "robust-eso")):
        label, spec = TUNED_SPECS[1]
        for w in PARETO_WEIGHTS:
            pr = dataclasses.replace(protocol, weight_px_per_V=w, departure_cap=None)
            res = tu.tune("robust-eso", spec, pr, max_evals=args.max_evals, seed=0,
                          budget_s=args.budget_s)
            held = tu.compare_held_out("robust-eso", {"tuned": res.mapping}, spec, pr,
                                       t_final=args.held_out_s)["tuned"]
            pareto[f"{w:g}"] = dict(training=res.tuned.__dict__, held_out=held.__dict__,
                                    values=dict(zip([t.name for t in tu.tunables("robust-eso", spec)],
                                                    map(float, res.values))))
            _line(f"pareto w = {w:g}: training {res.tuned.p95_max_error_px:.3f} px / "
                  f"{res.tuned.rms_departure_V:.3f} V, held out {held.p95_max_error_px:.3f} px / "
                  f"{held.rms_departure_V:.3f} V")
        default = tu.scenario_mapping("robust-eso", tu.default_values("robust-eso", spec), spec,
                                      protocol)
        dh = tu.compare_held_out("robust-eso", {"d": default}, spec, protocol,
                                 t_final=args.held_out_s)["d"]
        db = tu.evaluate(default, "robust-eso", spec, protocol)
        pareto["defaults"] = dict(training=db.__dict__, held_out=dh.__dict__)
        _pareto_plot(pareto, args.out.parent / "tune")
    today = _dt.date.today().isoformat()
    for row in rows.values():
        row["measured"] = today
    previous = json.loads(args.out.read_text()) if args.out.exists() else {}
    notes = {k: previous[k] for k in ("pareto_note",) if k in previous and not pareto}
    if not pareto:                         # (kept from the earlier run)
        pareto = previous.get("pareto", {})
    kept = {k: dict(v, measured=v.get("measured", previous.get("date")))
            for k, v in previous.get("rows", {}).items() if k not in rows}
    rows = {k: rows.get(k, kept.get(k)) for k in [*previous.get("rows", {}), *rows]}
    out = dict(
        date=today, machine=dict(platform=platform.platform(), cpus=os.cpu_count(),
                                 python=sys.version.split()[0]),
        max_evals=args.max_evals, held_out_s=args.held_out_s, rows=rows, pareto=pareto,
        wall_s=time.perf_counter() - t_all, **notes)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2, default=float) + "\n")
    _line(f"wrote {args.out} ({out['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
