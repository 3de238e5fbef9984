"""The real-camera target table (``docs/real-camera.md``): the ``robot`` scenario through the
camera a robot has, the rows, the targets and how a row is run and judged.

``benchmarks/bench_real_camera.py`` runs the whole table (600 s, the 9 starts of the robot
grid, 10 seeds per random row); the ``real-camera`` study of ``ibvt-ctrl report`` runs a
stated subset of it (:data:`STUDY_ROWS`). The controllers are told the camera's noise level
(``camera_noise_px``: the row's σ, nothing where the camera has none) and the latency where
the row says it is known; the rest is their defaults.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import IbvtError
from ..laws.options import ControllerOptions
from ..scenario import paper_scenario, robot_scenario
from ..sim.batch import simulate_batch
from ..sim.engines import simulate
from .metrics import steady_state_metrics

__all__ = ["ROWS", "CONTROLLERS", "GRID", "VOLTAGE_DEPARTURE_MAX_V", "PAPER_TARGET_PX",
           "RENDERED_TARGET_PX", "row_runs", "summarize", "summarize_ensemble", "voltage_departure", "rendered_row",
           "paper_row", "ROBOT_CONDITIONS", "ROBOT_CONTROLLERS", "SATURATED_RMS",
           "robot_limit_comparison"]

#: (row, camera-condition changes, known latency [frames], target max |e| [px], random).
ROWS = (
    ("ideal", {}, 0, 0.5, False),
    ("gaussian 0.2 px", {"noise_px": 0.2}, 0, 1.5, True),
    ("gaussian 0.5 px", {"noise_px": 0.5}, 0, 3.0, True),
    ("gaussian 1 px", {"noise_px": 1.0}, 0, 5.0, True),
    ("student-t 0.5 px, 3 dof", {"noise_px": 0.5, "noise": "student-t", "noise_dof": 3.0}, 0,
     5.0, True),
    ("latency 4 frames, known", {"latency_frames": 4}, 4, 2.0, False),
    ("latency 2 frames, not known", {"latency_frames": 2}, 0, 10.0, False),
    ("0.5 px + 3 frames known + 10 % dropped + 1 % outliers ±30 px",
     {"noise_px": 0.5, "latency_frames": 3, "drop_prob": 0.1, "outlier_prob": 0.01,
      "outlier_px": 30.0}, 3, 5.0, True),
)
CONTROLLERS = ("robust-eso", "kalman-vse")
GRID = tuple((d, x0) for d in (1.0, 2.0, 3.0) for x0 in (-150.0, 0.0, 150.0))
VOLTAGE_DEPARTURE_MAX_V = 2.0
PAPER_TARGET_PX = 2.5
RENDERED_TARGET_PX = 1.0


def row_runs(changes: dict, known: int, seeds, t_final: float, grid=GRID,
             options: dict | None = None) -> list:
    """The robot-grid scenarios of one row, each seed of a random row: the camera
    conditions ``changes``, the controller told the row's noise level (none told where the
    camera has none) and ``known`` frames of latency; ``options``: other
    :class:`~ibvt_ctrl.laws.options.ControllerOptions` fields (e.g. ``derivative``)."""
    runs = []
    for seed in seeds:
        for d, x0 in grid:
            base = robot_scenario(d, x0, t_final=t_final)
            cam = dataclasses.replace(base.camera_conditions, seed=int(seed), **changes)
            told = changes.get("noise_px")          # (None: told nothing)
            opts = dataclasses.replace(base.controller_options, **{
                "known_latency_frames": known, "camera_noise_px": told, **(options or {})})
            runs.append(base.replace(camera_conditions=cam, controller_options=opts))
    return runs


def summarize(batch, target: float) -> dict:
    """Worst errors over the runs that kept the target, the failures, and the verdict."""
    ok = batch.status == "ok"
    ex = batch.metrics["max_abs_error_px_x"][ok]
    ey = batch.metrics["max_abs_error_px_y"][ok]
    worst = (float(ex.max()) if ex.size else float("nan"),
             float(ey.max()) if ey.size else float("nan"))
    lost = int((~ok).sum())
    return dict(runs=int(ok.size), lost=lost, max_abs_e_x_px=worst[0], max_abs_e_y_px=worst[1],
                target_px=target,
                met=bool(lost == 0 and max(worst) <= target))


def summarize_ensemble(rows, target: float) -> dict:
    """:func:`summarize` over the runs' round-off ensembles
    (:func:`~ibvt_ctrl.analysis.roundoff.ensemble_check` rows): the worst error over every
    member that kept the target, a run lost if any member lost it, and how many runs were
    round-off chaotic; the verdict over the ensembles."""
    ex = [r["max_abs_error_px_x"] for r in rows]
    ey = [r["max_abs_error_px_y"] for r in rows]
    lost = sum(1 for m in ex if m.lost)
    highs_x = [m.high for m in ex if m.high == m.high]
    highs_y = [m.high for m in ey if m.high == m.high]
    worst = (max(highs_x) if highs_x else float("nan"), max(highs_y) if highs_y else float("nan"))
    return dict(runs=len(rows), lost=lost, max_abs_e_x_px=worst[0], max_abs_e_y_px=worst[1],
                target_px=target, round_off_chaotic=sum(bool(r["chaotic"]) for r in rows),
                met=bool(lost == 0 and max(worst) <= target))


def voltage_departure(controller: str, t_final: float, seeds, decimate: int,
                      grid=GRID, options: dict | None = None, noise_px: float = 0.5) -> dict:
    """RMS of u(``noise_px`` of noise, told so) - u(ideal, told nothing) per motor over
    t >= 20 s, same start and seed [V] (``options`` as :func:`row_runs`)."""
    ideal = simulate_batch(row_runs({}, 0, [0], t_final, grid, options), controller,
                           keep="traces", decimate=decimate)
    worst = float("nan")            # (NaN: no run kept the target in both cameras)
    lost = 0
    for seed in seeds:
        noisy = simulate_batch(row_runs({"noise_px": noise_px}, 0, [seed], t_final, grid,
                                        options),
                               controller, keep="traces", decimate=decimate)
        m = noisy.t >= 20.0
        iu = [ideal.output_names.index(n) for n in ("u1", "u2")]
        du = noisy.outputs[m][:, :, iu] - ideal.outputs[m][:, :, iu]
        ok = (noisy.status == "ok") & (ideal.status == "ok")
        lost += int((~ok).sum())
        if ok.any():
            rms = float(np.sqrt(np.nanmean(du[:, ok] ** 2, axis=0)).max())
            worst = rms if np.isnan(worst) else max(worst, rms)
    return dict(rms_departure_V_max=worst, lost=lost, target_V=VOLTAGE_DEPARTURE_MAX_V,
                met=bool(lost == 0 and worst <= VOLTAGE_DEPARTURE_MAX_V))


def rendered_row(controller: str, n_seeds: int, grid=GRID, options: dict | None = None) -> dict:
    """20 s through rendered frames (5 ms exposure, shot and read noise), error from 10 s
    (``options`` as :func:`row_runs`)."""
    worst, lost = 0.0, 0
    for seed in range(1, n_seeds + 1):
        for d, x0 in grid:
            base = robot_scenario(d, x0, t_final=20.0, steady_state_from=10.0)
            render = dataclasses.replace(base.camera_conditions.render, exposure_s=0.005,
                                         shot_noise=True, read_noise_e=5.0)
            cam = dataclasses.replace(base.camera_conditions, rendered=True, render=render,
                                      seed=seed)
            opts = dataclasses.replace(base.controller_options, **(options or {}))
            try:
                res = simulate(base.replace(camera_conditions=cam, controller_options=opts),
                               controller, "sampled")
            except IbvtError:
                lost += 1
                continue
            m = res.t >= 10.0
            worst = max(worst, float(np.abs(res.e1_px[m]).max()))
    return dict(runs=n_seeds * len(grid), lost=lost, max_abs_e_px=worst,
                target_px=RENDERED_TARGET_PX, met=bool(lost == 0 and worst <= RENDERED_TARGET_PX))


def paper_row(told_noise_px=None, options: dict | None = None) -> dict:
    """robust-eso on the paper scenario at ±12 V, ideal camera, told ``told_noise_px``
    (None: nothing, so it assumes 0.1 px; 0: that the camera is ideal); ``options`` as
    :func:`row_runs`."""
    sc = paper_scenario()
    res = simulate(sc, "robust-eso", "sampled",
                   options=ControllerOptions(voltage_limit=12.0, camera_noise_px=told_noise_px,
                                             **(options or {})))
    m = steady_state_metrics(res)["max_abs_error_px"]
    worst = max(m["x"], m["y"])
    return dict(told_noise_px=told_noise_px, max_abs_e_x_px=m["x"], max_abs_e_y_px=m["y"],
                target_px=PAPER_TARGET_PX, met=bool(worst <= PAPER_TARGET_PX))


#: The ±12 V robot configuration of the ``eso-vs-kalman`` study: (name, camera-condition
#: changes, told the noise). Nobody is told the latency (the raw comparison's rule).
ROBOT_CONDITIONS = (
    ("ideal camera", {}),
    ("Gaussian noise 0.5 px", {"noise_px": 0.5}),
    ("Student-t noise, scale 1 px, 3 dof", {"noise_px": 1.0, "noise": "student-t",
                                            "noise_dof": 3.0}),
    ("outliers 2 % ±30 px (+0.5 px noise)", {"noise_px": 0.5, "outlier_prob": 0.02,
                                             "outlier_px": 30.0}),
    ("latency 2 frames, not told", {"latency_frames": 2}),
    ("20 % dropped frames", {"drop_prob": 0.2}),
)
#: RMS voltage, as a fraction of the limit, from which a run counts as saturated.
SATURATED_RMS = 0.8
#: The controllers it compares.
ROBOT_CONTROLLERS = ("adaptive-eso", "robust-eso", "kalman-vse", "backstepping")


def robot_limit_comparison(seeds=(1, 2, 3), t_final: float = 60.0, start=(2.0, 150.0),
                           conditions=ROBOT_CONDITIONS, controllers=ROBOT_CONTROLLERS) -> dict:
    """Every controller on the ``robot`` scenario at ±12 V (one start, ``t_final`` [s])
    under each camera condition, told the camera's noise level (nothing where the camera
    has none), not its latency: per ``(condition, controller)`` the runs, the runs lost,
    the worst max |e_x| and |e_y| after 20 s over the runs that kept the target [px], the
    largest RMS voltage over motors and runs after 20 s [V], and whether that spends most of
    the supply (:data:`SATURATED_RMS` of the limit: a run limit-cycling against it, whose
    numbers are round-off chaotic)."""
    out = {}
    for name, changes in conditions:
        runs = []
        for seed in seeds if changes else seeds[:1]:
            base = robot_scenario(*start, t_final=t_final)
            cam = dataclasses.replace(base.camera_conditions, seed=int(seed), **changes)
            opts = dataclasses.replace(base.controller_options,
                                       camera_noise_px=changes.get("noise_px"))
            runs.append(base.replace(camera_conditions=cam, controller_options=opts))
        for c in controllers:
            b = simulate_batch(runs, c, keep="traces", decimate=10)
            ok = b.status == "ok"
            iu = [b.output_names.index(n) for n in ("u1", "u2")]
            u = b.outputs[b.t >= 20.0][:, :, iu]
            rms = (float(np.sqrt(np.nanmean(u[:, ok] ** 2, axis=0)).max()) if ok.any()
                   else None)
            s = summarize(b, np.inf)
            limit = runs[0].controller_options.voltage_limit
            out[(name, c)] = dict(runs=s["runs"], lost=s["lost"],
                                  max_abs_e_x_px=s["max_abs_e_x_px"] if ok.any() else None,
                                  max_abs_e_y_px=s["max_abs_e_y_px"] if ok.any() else None,
                                  rms_u_V=rms, round_off_chaotic=bool(
                                      rms is not None and rms >= SATURATED_RMS * limit))
    return out
