"""Study ``world-tracking``: a target walking in the world, seen by the robot's camera.

The world-frame simulator (robot pose, target trajectory, pinhole projection) drives the
closed loop instead of a given θ(t): the test of the image-space model in use, and the
top-view animation of robot and target.
"""
from __future__ import annotations

from ..analysis.metrics import steady_state_metrics
from ..errors import IbvtError
from ..plotting.animation import image_plane_animation, top_view_animation
from ..plotting.paper import image_plane_figure, tracking_error_figure
from ..scenario import world_line_scenario
from ..sim.engines import simulate
from .framework import StudyOutput, register_study

__all__ = ["run_world_study"]

CONTROLLERS = ("adaptive-eso", "backstepping")


@register_study("world-tracking", "A target walking in the world: top view and image plane")
def run_world_study(quick: bool = False, progress=None) -> StudyOutput:
    """Both controllers on :func:`~ibvt_ctrl.scenario.world_line_scenario` (sampled, 10 ms)."""
    sc = world_line_scenario(t_final=4.0 if quick else 20.0)
    runs, rows = {}, []
    for k, ctrl in enumerate(CONTROLLERS):
        try:
            res = simulate(sc, ctrl, "sampled")
        except IbvtError as exc:
            rows.append(f"| {ctrl} | **{type(exc).__name__}** at t = {exc.t:.3g} s | | |")
            continue
        finally:
            if progress is not None:
                progress(k + 1, len(CONTROLLERS))
        runs[ctrl] = res
        m = steady_state_metrics(res)
        rows.append(f"| {ctrl} | {m['max_abs_error_px']['x']:.2f} | {m['max_abs_error_px']['y']:.3f} | "
                    f"{m['max_abs_voltage_V']:.0f} |")
    metrics = {"t_final_s": sc.t_final, "quick": quick,
               "runs": {c: steady_state_metrics(r) for c, r in runs.items()}}
    n_frames = 12 if quick else 80
    figures, animations = {}, {}
    if runs:
        results = list(runs.values())
        figures["image_plane"] = image_plane_figure(results, "World-line target: image plane")
        figures["errors"] = tracking_error_figure(results, "World-line target: tracking errors")
        animations["image_plane"] = image_plane_animation(results, "image plane",
                                                          n_frames=n_frames)
    if "adaptive-eso" in runs:
        animations["top_view"] = top_view_animation(runs["adaptive-eso"], "top view",
                                                    n_frames=n_frames)
    table = "\n".join(["| controller | max \\|e_x\\| [px] | max \\|e_y\\| [px] | max \\|u\\| [V] |",
                       "|---|---|---|---|"] + rows)
    md = f"""
The target starts 5 m ahead and 0.5 m to the right of the robot and walks across at
0.3 m/s while receding at 0.2 m/s; no disturbances (`world_line_scenario()`,
{sc.t_final:g} s{", quick mode" if quick else ""}). The robot's pose is integrated in the world
and the image point is the pinhole projection of the target, so θ is not given but follows
from the geometry (eq. 2). Steady state from {sc.steady_state_start:g} s; sampled engine, 10 ms,
field-of-view check on. Numbers from `ibvt-ctrl report{" --quick" if quick else ""} world-tracking`.

{table}

![top view](top_view.gif)

![image plane](image_plane.gif)

![image plane (static)](image_plane.png)

![errors](errors.png)
"""
    if "adaptive-eso" in runs:
        max_error = metrics["runs"]["adaptive-eso"]["max_abs_error_px"]
        headline = f"adaptive-eso keeps the walking target within {max_error['x']:.2f} px (x)"
    else:
        headline = "adaptive-eso failed"
    return StudyOutput(title="A target walking in the world: top view and image plane",
                       markdown=md, metrics=metrics, figures=figures, animations=animations,
                       headline=headline)
