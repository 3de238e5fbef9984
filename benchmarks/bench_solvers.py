"""Benchmark of the python-control engine's integration methods (issue 14, item 5).

For each continuous controller, the 20 s paper scenario is integrated by
``ct.input_output_response`` with each ``solve_ivp`` method at the engine's tolerances
(rtol 1e-6, atol 1e-9): LSODA, RK45, RK23, DOP853, BDF and Radau, the implicit two also
with the Jacobian's sparsity pattern (``jac_sparsity``: scipy then estimates the
Jacobian by grouped finite differences, fewer right-hand-side calls per Jacobian; the
blocks have no analytic Jacobian). A method *meets the accuracy* when its image error
stays within ``--tol-px`` (default 0.01 px) of a tight-tolerance run (``--ref-method``,
default Radau, at ``--ref-rtol``, default 1e-8, atol 1/100 of it) at every output time, and its steady-state metrics (what the tests and the
report use) agree to the same tolerance. The fastest method meeting it is the engine's
default (``ibvt_ctrl.sim.engines.PYTHON_CONTROL_METHODS``).

Each run is one call in this process (python-control compiles nothing, so there is no
warm-up to separate); ``--repeat`` takes the minimum of several calls. Speed is measured
here, never asserted in the tests.

Usage::

    python benchmarks/bench_solvers.py                       # all controllers, 20 s
    python benchmarks/bench_solvers.py --controllers adaptive-eso --t-final 5
    python benchmarks/bench_solvers.py --json /tmp/solvers.json
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import platform
import time

import control
import numpy as np

import ibvt_ctrl as ib
from ibvt_ctrl.analysis.metrics import steady_state_metrics
from ibvt_ctrl.blocks.controllers import flat_closed_loop
from ibvt_ctrl.sim.engines import PYTHON_CONTROL_METHODS

METHODS = ("LSODA", "RK45", "RK23", "DOP853", "BDF", "Radau")
SPARSE = ("BDF", "Radau")   # solve_ivp methods that take jac_sparsity
CONTROLLERS = ("backstepping", "adaptive-eso", "robust-eso")


def jacobian_sparsity(scenario, controller: str, n_points: int = 6, seed: int = 1):
    """Structural nonzeros of the closed loop's state Jacobian: the union over
    ``n_points`` perturbed states of the finite-difference Jacobian's nonzeros."""
    p = scenario.params
    loop = flat_closed_loop(ib.make_plant(p, fov_check=False),
                            ib.make_controller(controller, scenario.controller_params))
    rng = np.random.default_rng(seed)
    x0 = np.concatenate([scenario.initial_plant_state(), np.zeros(loop.nstates - 6)])
    u = np.zeros(loop.ninputs)
    pattern = np.zeros((loop.nstates, loop.nstates), dtype=bool)
    for _ in range(n_points):
        x = x0 * (1 + 0.1 * rng.standard_normal(x0.size)) + 1e-3 * rng.standard_normal(x0.size)
        f0 = loop._rhs(0.1, x, u)
        for j in range(x.size):
            h = 1e-7 * max(1.0, abs(x[j]))
            xj = x.copy()
            xj[j] += h
            pattern[:, j] |= np.abs(loop._rhs(0.1, xj, u) - f0) > 0
    return pattern


def run(scenario, controller, method, repeat, **kw):
    best, res = np.inf, None
    for _ in range(repeat):
        start = time.perf_counter()
        try:
            res = ib.simulate(scenario, controller, "python-control", method=method, **kw)
        except ib.IbvtError as exc:
            return dict(failed=f"{type(exc).__name__}: {exc}",
                        wall_s=time.perf_counter() - start)
        best = min(best, time.perf_counter() - start)
    return dict(wall_s=best, result=res)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", nargs="*", default=list(CONTROLLERS))
    ap.add_argument("--methods", nargs="*", default=list(METHODS))
    ap.add_argument("--t-final", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--tol-px", type=float, default=0.01)
    ap.add_argument("--ref-method", default="Radau",
                    help="method of the tight-tolerance reference run (default: %(default)s: "
                         "the loop is stiff, an explicit method needs ~10^5 steps)")
    ap.add_argument("--ref-rtol", type=float, default=1e-8,
                    help="relative tolerance of the reference run, atol = rtol/100 "
                         "(default: %(default)s)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    sc = ib.paper_scenario(t_final=args.t_final)
    out = dict(date=_dt.date.today().isoformat(), machine=platform.machine(),
               python=platform.python_version(), control=control.__version__,
               t_final_s=args.t_final, tol_px=args.tol_px, runs=[])
    for c in args.controllers:
        ref = run(sc, c, args.ref_method, 1, rtol=args.ref_rtol, atol=args.ref_rtol / 100)
        if "failed" in ref:
            print(f"{c}: reference failed: {ref['failed']}")
            continue
        r_ref = ref["result"]
        m_ref = steady_state_metrics(r_ref)["max_abs_error_px"]
        print(f"\n{c}: reference {args.ref_method} rtol {args.ref_rtol:g} in {ref['wall_s']:.1f} s "
              f"({r_ref.info['nfev']} rhs calls), steady max |e| x {m_ref['x']:.4f} px, "
              f"y {m_ref['y']:.4f} px")
        print(f"  {'method':<18} {'wall [s]':>9} {'rhs calls':>10} {'max dev [px]':>13} "
              f"{'ss x [px]':>10} {'ss y [px]':>10}  meets")
        pattern = None
        for m in args.methods:
            variants = [(m, {})]
            if m in SPARSE:
                if pattern is None:
                    pattern = jacobian_sparsity(sc, c)
                variants.append((f"{m}+sparsity", dict(solve_ivp_kwargs=dict(
                    jac_sparsity=pattern))))
            for label, kw in variants:
                r = run(sc, c, m, args.repeat, **kw)
                row = dict(controller=c, method=label, wall_s=round(r["wall_s"], 3))
                if "failed" in r:
                    row["failed"] = r["failed"]
                    print(f"  {label:<18} {r['wall_s']:9.2f}  failed: {r['failed'][:60]}")
                else:
                    res = r["result"]
                    dev = float(np.max(np.abs(res.e1_px - r_ref.e1_px)))
                    mm = steady_state_metrics(res)["max_abs_error_px"]
                    ok = (dev <= args.tol_px and abs(mm["x"] - m_ref["x"]) <= args.tol_px
                          and abs(mm["y"] - m_ref["y"]) <= args.tol_px)
                    row.update(nfev=res.info["nfev"], max_dev_px=dev, ss_x_px=mm["x"],
                               ss_y_px=mm["y"], meets=ok)
                    print(f"  {label:<18} {r['wall_s']:9.2f} {res.info['nfev']:10d} "
                          f"{dev:13.2e} {mm['x']:10.4f} {mm['y']:10.4f}  {'yes' if ok else 'no'}")
                out["runs"].append(row)
        ok_rows = [r for r in out["runs"] if r["controller"] == c and r.get("meets")]
        if ok_rows:
            best = min(ok_rows, key=lambda r: r["wall_s"])
            print(f"  fastest meeting {args.tol_px} px: {best['method']} ({best['wall_s']:.2f} s);"
                  f" engine default {PYTHON_CONTROL_METHODS.get(c, 'LSODA')}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
