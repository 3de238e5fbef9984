"""Studies defined in TOML files (``ibvt-ctrl report --study-file FILE``): controllers ×
values of one parameter, as a table, a figure and metrics.json."""
from __future__ import annotations

from matplotlib.figure import Figure

from ..analysis.robustness import run_summary
from ..config import SweepStudySpec
from .framework import STUDIES, StudyOutput, register_study

__all__ = ["register_sweep_study", "sweep_figure"]


def sweep_figure(spec: SweepStudySpec, rows) -> Figure:
    """Max steady-state |e_x| and |e_y| [px] against the swept value, per controller;
    failed runs marked × at the top."""
    fig = Figure(figsize=(10, 4.2), layout="constrained")
    axes = fig.subplots(1, 2)
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in spec.values)
    pos = {v: (float(v) if numeric else k) for k, v in enumerate(spec.values)}
    for ctrl in spec.controllers:
        sel = [r for r in rows if r["controller"] == ctrl]
        for col in range(2):   # x, y
            ok = [r for r in sel if r["completed"]]
            line, = axes[col].plot([pos[r["value"]] for r in ok],
                                   [r["max_error_px"][col] for r in ok], "o-", label=ctrl)
            for r in sel:
                if not r["completed"]:
                    axes[col].annotate("×", (pos[r["value"]], 1.0),
                                       xycoords=("data", "axes fraction"), ha="center",
                                       va="top", color=line.get_color(), fontsize=14)
    for col, axis in enumerate(("x", "y")):
        axes[col].set_yscale("log")
        axes[col].set_xlabel(" = ".join(spec.parameters))
        axes[col].set_ylabel(f"max |e1 {axis}|, steady state [px]")
        axes[col].grid(True, which="both", alpha=0.3)
        if not numeric:
            axes[col].set_xticks(range(len(spec.values)), [str(v) for v in spec.values])
    axes[0].legend(fontsize=8, title="× = diverged / target lost")
    fig.suptitle(spec.title)
    return fig


def register_sweep_study(spec: SweepStudySpec) -> str:
    """Register ``spec`` as a study under its name (replacing a file study of that name;
    a built-in study's name is refused) and return the name."""
    if spec.name in STUDIES and not getattr(STUDIES[spec.name].run, "from_file", False):
        raise ValueError(f"{spec.source}: study.name = {spec.name!r} is a built-in study; "
                         f"choose another name")

    def run(quick: bool = False, progress=None) -> StudyOutput:
        rows = []
        total = len(spec.values) * len(spec.controllers)
        for value in spec.values:
            sc = spec.scenario_for(value, quick=quick)
            for ctrl in spec.controllers:
                s = run_summary(sc, ctrl, spec.engine)
                rows.append({"value": value, "controller": ctrl, "completed": s.completed,
                             "error_type": s.error_type, "error_time_s": s.error_time_s,
                             "max_error_px": None if s.max_error_px is None else list(s.max_error_px),
                             "max_abs_voltage_V": s.max_abs_voltage_V,
                             "wall_time_s": s.wall_time_s})
                if progress is not None:
                    progress(len(rows), total)
        lines = [f"| {' = '.join(spec.parameters)} | controller | max \\|e_x\\| [px] | "
                 f"max \\|e_y\\| [px] | max \\|u\\| [V] |", "|---|---|---|---|---|"]
        for r in rows:
            if r["completed"]:
                lines.append(f"| {r['value']} | {r['controller']} | {r['max_error_px'][0]:.2f} | "
                             f"{r['max_error_px'][1]:.3f} | {r['max_abs_voltage_V']:.0f} |")
            else:
                t = "" if r["error_time_s"] is None else f" at t = {r['error_time_s']:.3g} s"
                lines.append(f"| {r['value']} | {r['controller']} | **{r['error_type']}**{t} | | |")
        sc0 = spec.scenario_for(spec.values[0], quick=quick)
        md = f"""
Defined in `{spec.source}`: {', '.join(spec.controllers)} on scenario `{sc0.name}`
({sc0.t_final:g} s{", quick mode" if quick else ""}; steady state from
{sc0.steady_state_start:g} s), engine `{spec.engine}`, with {' and '.join(spec.parameters)} set to
each of {list(spec.values)}. Numbers from `ibvt-ctrl report{" --quick" if quick else ""}
--study-file {spec.source}` on this run.

{chr(10).join(lines)}

![sweep](sweep.png)
"""
        best = [r for r in rows if r["completed"]]
        if best:
            b = min(best, key=lambda r: r["max_error_px"][0])
            headline = (f"smallest max |e_x| {b['max_error_px'][0]:.2f} px: {b['controller']} at "
                        f"{' = '.join(spec.parameters)} = {b['value']}")
        else:
            headline = "every run failed"
        metrics = {"source": spec.source, "parameters": list(spec.parameters),
                   "values": list(spec.values), "controllers": list(spec.controllers),
                   "engine": spec.engine, "quick": quick, "runs": rows}
        return StudyOutput(title=spec.title, markdown=md, metrics=metrics,
                           figures={"sweep": sweep_figure(spec, rows)}, headline=headline)

    run.from_file = True
    register_study(spec.name, spec.title)(run)
    return spec.name
