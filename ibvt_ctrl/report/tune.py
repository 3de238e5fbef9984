"""``ibvt-ctrl tune``'s output (``tuned.toml``, ``report.md``, figures, ``metrics.json``) and the
``tune`` study, which verifies the committed tuned files on held-out seeds
(``docs/tuning.md``)."""
from __future__ import annotations

import json
import math
from pathlib import Path

from ..analysis import tuning as tu
from ..config import scenario_from_mapping, scenario_toml
from ..plotting.tuning import convergence_figure, gains_figure
from .framework import StudyOutput, project_folder, register_study, save_figure

__all__ = ["TUNED_DIR", "TUNED_SPECS", "tuned_file_name", "tuned_file_text", "write_tuning",
           "run_tune_study", "read_tuned_file"]

#: Where the committed tuned files live (the repository's ``analysis/tuned``).
TUNED_DIR = project_folder("analysis/tuned")
#: The three camera specifications of the committed files: (label, CameraSpec).
TUNED_SPECS = (
    ("0.2px", tu.CameraSpec(noise_px=0.2)),
    ("0.5px-2frames", tu.CameraSpec(noise_px=0.5, latency_frames=2)),
    ("1px-4frames-10drop", tu.CameraSpec(noise_px=1.0, latency_frames=4, drop_prob=0.1)),
)


def tuned_file_name(controller: str, label: str) -> str:
    """``<controller>-<camera label>.toml``."""
    return f"{controller}-{label}.toml"


def _fmt(v, nd=3):
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{nd}f}"


def _eval_row(label, ev, rho=None):
    return (f"| {label} | {_fmt(ev.p95_max_error_px)} | {_fmt(ev.p95_kept_px)} | "
            f"{_fmt(ev.max_error_px)} | {_fmt(ev.rms_departure_V)} | {ev.lost} / {ev.runs} | "
            f"{_fmt(ev.objective)} |" + (f" {_fmt(rho, 4)} |" if rho is not None else ""))


def tuned_file_text(result: tu.TuneResult) -> str:
    """The tuned scenario file with a header saying what it is and how it was made."""
    s = result.spec
    names = [t.name for t in tu.tunables(result.controller, result.spec)]
    lines = [
        f"Tuned by `ibvt-ctrl tune` for {result.controller}: a camera with {s.noise_px:g} px "
        f"of Gaussian noise, {s.latency_frames} frames of known latency, {s.drop_prob:g} "
        f"dropped, ±{s.voltage_limit:g} V.",
        f"Search: scipy differential evolution, seed {result.seed}, {result.evaluations} "
        f"evaluations (stopped by {result.stopped_by}).",
        f"Training: p95 max |e| {result.tuned.p95_max_error_px:.3f} px (defaults "
        f"{result.baseline.p95_max_error_px:.3f}), RMS voltage departure "
        f"{result.tuned.rms_departure_V:.3f} V (defaults {result.baseline.rms_departure_V:.3f})"
        + ("." if not (result.tuned.lost or result.baseline.lost) else
           f"; lost {result.tuned.lost} of {result.tuned.runs} runs (defaults "
           f"{result.baseline.lost}), p95 over the kept ones {result.tuned.p95_kept_px:.3f} px "
           f"(defaults {result.baseline.p95_kept_px:.3f})."),
        "Tuned: " + ", ".join(f"{n} = {v:.4g}" for n, v in zip(names, result.values)),
        "Run it: ibvt-ctrl simulate --controller " + result.controller
        + " --scenario <this file> (one start of the robot grid; distance and x0_px pick "
          "another).",
    ]
    return scenario_toml(result.mapping, "\n".join(lines))


def write_tuning(result: tu.TuneResult, held_out: dict, out: Path, *,
                 held_out_t: float) -> dict:
    """Write ``tuned.toml``, ``report.md``, ``metrics.json`` and the figures of a tuning
    into ``out``; returns the metrics."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    text = tuned_file_text(result)
    (out / "tuned.toml").write_text(text)
    tun = tu.tunables(result.controller, result.spec)
    scores = [h[3] for h in result.history]
    base_score = result.baseline.objective
    figs = {"convergence": convergence_figure(
                scores, base_score, f"{result.controller}: the search "
                f"({result.evaluations} evaluations, seed {result.seed})"),
            "gains": gains_figure([t.name for t in tun], [t.unit for t in tun],
                                  [t.bounds for t in tun], result.default, result.values,
                                  f"{result.controller}: tuned against default gains")}
    for name, fig in figs.items():
        save_figure(fig, out / f"{name}.png", dpi=110)
    s, p = result.spec, result.protocol
    g_lines = ["| gain | unit | bounds | default | tuned | what |", "|---|---|---|---|---|---|"]
    for t, d, v in zip(tun, result.default, result.values):
        g_lines.append(f"| {t.name} | {t.unit} | {t.bounds[0]:g}–{t.bounds[1]:g} | {d:.4g} | "
                       f"{v:.4g} | {t.description} |")
    head = ("| gains | p95 max \\|e\\| [px] | p95 over the kept runs [px] | max \\|e\\| [px] | "
            "RMS voltage departure [V] | lost / runs | objective [px] |")
    t_lines = [head + " spectral radius, known + 1 frame |", "|---|---|---|---|---|---|---|---|",
               _eval_row("defaults", result.baseline, result.baseline_constraint),
               _eval_row("tuned", result.tuned, result.constraint)]
    h_lines = [head, "|---|---|---|---|---|---|---|"]
    h_lines += [_eval_row(k, v) for k, v in held_out.items()]
    d = held_out.get("defaults")
    t = held_out.get("tuned")
    verdict = ""
    if d is not None and t is not None:
        gain = 1.0 - t.p95_max_error_px / d.p95_max_error_px
        verdict = (f"On the held-out runs the tuned gains change the p95 max |e| by "
                   f"{-100 * gain:+.1f} % and the RMS voltage departure by "
                   f"{100 * (t.rms_departure_V / d.rms_departure_V - 1):+.1f} %, with "
                   f"{t.lost} lost runs against {d.lost}.")
    md = f"""# Tuned gains: {result.controller}

Camera: {s.noise_px:g} px of Gaussian noise, {s.latency_frames} frames of latency (known to
the controller), {100 * s.drop_prob:g} % of frames dropped; supply ±{s.voltage_limit:g} V. The
controller is told the noise and the latency (`camera_noise_px`, `known_latency_frames`).

**Protocol.** Training: the robot grid's {len(p.grid)} starts × {len(p.seeds) if s.random else 1}
camera seeds, {p.t_final:g} s runs, the error window from {p.steady_from:g} s, plus each start
through an ideal camera for the voltage departure. Objective: the 95th percentile over the
runs kept of max(max |e_x|, max |e_y|) in the window (the tables' "p95 max |e|" counts a lost
run as {p.fail_px:g} px, "p95 over the kept runs" leaves it out) plus
{p.weight_px_per_V:g} px/V × the RMS voltage departure (u through this camera minus u through
an ideal camera, same gains and start, both motors, the window), and {p.cap_penalty_px_per_V:g}
px/V per volt of departure above the cap ({_fmt(result.cap_V)} V: the defaults' own).
Constraint: the sampled linearization (`analysis.noise_gain`, 2 m, δ̂ at δ_max) stable with the
known latency plus 0.5 and plus 1 frame (spectral radius below 1); an infeasible candidate
scores its objective plus {p.fail_px:g} px; a candidate that loses any run scores
{p.fail_px:g} px × (1 + the runs lost) more, so it ranks below every candidate that keeps them
all. Search: scipy's differential evolution over the log of
each gain, Sobol initial population with the defaults in it, seed {result.seed},
{result.evaluations} evaluations in {result.wall_time_s:.0f} s (stopped by
{result.stopped_by}{'' if result.stopped_by == 'evaluations' else ': the result depends on this machine'}).
Held out: {p.held_out_n} random starts (1–3 m, |x0| ≤ 150 px, start seed
{p.held_out_start_seed}) with camera seeds {p.held_out_seeds[0]}–{p.held_out_seeds[-1]},
{held_out_t:g} s.

## Gains

{chr(10).join(g_lines)}

![gains](gains.png)

## Training runs

{chr(10).join(t_lines)}

![search](convergence.png)

## Held-out runs

{chr(10).join(h_lines)}

{verdict}

`tuned.toml` is a complete scenario file: `ibvt-ctrl simulate --controller
{result.controller} --scenario tuned.toml` runs it.
"""
    (out / "report.md").write_text(md)
    metrics = {
        "controller": result.controller, "spec": result.spec.__dict__,
        "values": dict(zip([t.name for t in tun], map(float, result.values))),
        "default": dict(zip([t.name for t in tun], map(float, result.default))),
        "training": {"tuned": result.tuned.__dict__, "defaults": result.baseline.__dict__,
                     "constraint": result.constraint,
                     "baseline_constraint": result.baseline_constraint},
        "held_out": {k: v.__dict__ for k, v in held_out.items()}, "held_out_t_s": held_out_t,
        "evaluations": result.evaluations, "stopped_by": result.stopped_by,
        "wall_time_s": result.wall_time_s, "seed": result.seed, "cap_V": result.cap_V}
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, default=float) + "\n")
    return metrics


def read_tuned_file(path: Path) -> dict:
    """A committed tuned file's mapping."""
    import tomllib

    return tomllib.loads(Path(path).read_text())


#: The held-out horizon of the report's verification [s] (the benchmark's is 600 s).
STUDY_HELD_OUT_T = 60.0


@register_study("tune", "Tuned gains for three cameras, verified on held-out runs")
def run_tune_study(quick: bool = False) -> StudyOutput:
    protocol = tu.TuneProtocol()
    lines = ["| controller | camera | p95 max \\|e\\| defaults → tuned [px] | change | "
             "p95 over the kept runs defaults → tuned [px] | "
             "RMS voltage departure defaults → tuned [V] | lost (defaults / tuned) |",
             "|---|---|---|---|---|---|---|"]
    metrics, missing = {}, []
    for controller in tu.TUNABLES:
        for label, spec in TUNED_SPECS:
            path = TUNED_DIR / tuned_file_name(controller, label)
            if not path.exists():
                missing.append(path.name)
                continue
            mapping = read_tuned_file(path)
            scenario_from_mapping(mapping, str(path))      # (it loads)
            default = tu.scenario_mapping(controller, tu.default_values(controller, spec),
                                          spec, protocol)
            res = tu.compare_held_out(controller, {"defaults": default, "tuned": mapping},
                                      spec, protocol, t_final=STUDY_HELD_OUT_T)
            d, t = res["defaults"], res["tuned"]
            change = 100 * (t.p95_max_error_px / d.p95_max_error_px - 1)
            lines.append(f"| {controller} | {label} | {d.p95_max_error_px:.3f} → "
                         f"{t.p95_max_error_px:.3f} | {change:+.1f} % | "
                         f"{d.p95_kept_px:.3f} → {t.p95_kept_px:.3f} | "
                         f"{_fmt(d.rms_departure_V)} → {_fmt(t.rms_departure_V)} | "
                         f"{d.lost} / {t.lost} |")
            metrics[f"{controller}/{label}"] = {k: v.__dict__ for k, v in res.items()}
    md = f"""
The committed tuned files (`analysis/tuned/`, made by `python benchmarks/bench_tune.py`:
`docs/tuning.md` gives the protocol and the measured results) against the camera-aware
defaults on the held-out runs: {protocol.held_out_n} random starts (1–3 m, |x0| ≤ 150 px), camera
seeds {protocol.held_out_seeds[0]}–{protocol.held_out_seeds[-1]}, {STUDY_HELD_OUT_T:g} s (the
benchmark's held-out runs are {protocol.held_out_t_final:g} s), error window from
{protocol.steady_from:g} s.

{chr(10).join(lines)}
{'' if not missing else chr(10) + 'Missing files: ' + ', '.join(missing) + '.' + chr(10)}"""
    n = len(metrics)
    better = sum(1 for v in metrics.values()
                 if v["tuned"]["p95_max_error_px"] < v["defaults"]["p95_max_error_px"])
    return StudyOutput(title="Tuned gains for three cameras, verified on held-out runs",
                       markdown=md, metrics={"files": metrics, "missing": missing},
                       figures={},
                       headline=f"{n} tuned files; the tuned error is lower in {better} of "
                                f"{n} on held-out runs ({STUDY_HELD_OUT_T:g} s)")
