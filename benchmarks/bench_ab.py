"""A/B of two checkouts of the project: the compile and run times of the compiled engines.

For a change that must not cost speed (a refactoring of the step, of the loop), this
measures both trees side by side on the same machine, alternating A and B so that the
machine's drift falls on both: the cold compile (an empty numba cache: a sampled run and a
batch, as the first report after installing compiles), a sampled run of 20 s of the paper
scenario per controller, and a batch of 1000 runs of 20 s (``bench_engines.py``'s
Monte Carlo set). Each measurement runs in a fresh process that imports the tree's
``ibvt_ctrl`` (``PYTHONPATH``); the warm runs come after a warm-up in the same process.

Usage::

    git worktree add /tmp/parent HEAD~1          # or a clone at the parent commit
    python benchmarks/bench_ab.py --a /tmp/parent --b . --repeats 3

Prints a table (median and spread over the repeats, B/A ratio) and writes it as JSON
(``--json``). Speed is measured here, never asserted in tests.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

#: What one child process measures, by kind (run with the tree on PYTHONPATH).
CHILD = r"""
import json, sys, time
sys.path.insert(0, {bench!r})
from bench_engines import monte_carlo_runs
import ibvt_ctrl as ib
kind = {kind!r}
out = {{}}
if kind == "compile":
    sc = monte_carlo_runs(1, 0.1)[0]
    t = time.perf_counter(); ib.simulate(sc, "adaptive-eso", "sampled", backend="compiled")
    out["sampled_first_s"] = time.perf_counter() - t
    t = time.perf_counter(); ib.simulate_batch([sc, sc], "adaptive-eso", backend="compiled")
    out["batch_first_s"] = time.perf_counter() - t
    out["value"] = out["sampled_first_s"] + out["batch_first_s"]
elif kind.startswith("sampled:"):
    controller = kind.split(":", 1)[1]
    sc = monte_carlo_runs(1, 20.0)[0]
    options = ib.ControllerOptions(period=sc.dt, voltage_limit=12.0) if controller == "robust-eso" else None
    ib.simulate(sc.replace(t_final=0.1), controller, "sampled", options=options)
    best = float("inf")
    for _ in range(5):
        t = time.perf_counter(); ib.simulate(sc, controller, "sampled", options=options)
        best = min(best, time.perf_counter() - t)
    out["value"] = best
elif kind == "batch1000":
    runs = monte_carlo_runs(1000, 20.0)
    ib.simulate_batch([r.replace(t_final=0.1) for r in runs[:2]], "adaptive-eso")
    t = time.perf_counter(); res = ib.simulate_batch(runs, "adaptive-eso")
    out["value"] = time.perf_counter() - t
    out["ok"] = int(res.ok.sum())
print("RESULT " + json.dumps(out))
"""

KINDS = ("compile", "sampled:adaptive-eso", "sampled:robust-eso", "sampled:kalman-vse",
         "batch1000")


def measure(tree: Path, kind: str, cache_dir: str) -> dict:
    """One measurement of ``kind`` in a fresh process importing ``tree``'s package."""
    env = dict(os.environ, PYTHONPATH=str(tree), NUMBA_CACHE_DIR=cache_dir)
    code = CHILD.format(bench=str(Path(__file__).resolve().parent), kind=kind)
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, check=False, cwd=str(tree))
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"{kind} in {tree} failed:\n{proc.stderr[-2000:]}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a", required=True, help="tree A (e.g. the parent commit)")
    ap.add_argument("--b", required=True, help="tree B (e.g. the change)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--kinds", nargs="+", default=list(KINDS), choices=KINDS)
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args(argv)
    trees = {"A": Path(args.a).resolve(), "B": Path(args.b).resolve()}
    figures = {k: {"A": [], "B": []} for k in args.kinds}
    with tempfile.TemporaryDirectory() as tmp:
        warm = {t: str(Path(tmp) / f"warm-{t}") for t in trees}
        for rep in range(args.repeats):
            for kind in args.kinds:
                order = ("A", "B") if rep % 2 == 0 else ("B", "A")
                for t in order:
                    cache = (str(Path(tmp) / f"cold-{t}-{rep}") if kind == "compile"
                             else warm[t])
                    r = measure(trees[t], kind, cache)
                    figures[kind][t].append(r["value"])
                    print(f"  rep {rep + 1} {kind:22s} {t}: {r['value']:.3f} s", flush=True)
    print(f"\n{'measurement':24s} {'A median [s]':>13s} {'B median [s]':>13s} {'B/A':>6s}"
          f"   (A range; B range)")
    table = {}
    for kind, f in figures.items():
        a, b = statistics.median(f["A"]), statistics.median(f["B"])
        table[kind] = dict(A=f["A"], B=f["B"], ratio=b / a)
        print(f"{kind:24s} {a:13.3f} {b:13.3f} {b / a:6.3f}   ({min(f['A']):.3f}–"
              f"{max(f['A']):.3f}; {min(f['B']):.3f}–{max(f['B']):.3f})")
    if args.json:
        Path(args.json).write_text(json.dumps(dict(trees={k: str(v) for k, v in trees.items()},
                                                   figures=table), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
