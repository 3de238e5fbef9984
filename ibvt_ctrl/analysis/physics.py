"""The project's plant against a second physics, MuJoCo (``docs/mujoco.md``): open loop with
no slip, closed loops on the robot grid, and what a floor of lower friction or a bump
changes. The ``mujoco`` study runs a stated subset; ``benchmarks/bench_mujoco.py`` the rest."""
from __future__ import annotations

import dataclasses

import numpy as np
from scipy.integrate import solve_ivp

from ..errors import IbvtError
from ..model.plant import plant_vector, world_plant_derivative
from ..scenario import robot_scenario
from ..sim.engines import simulate
from ..sim.mujoco_engine import open_loop_mujoco
from ..sim.mujoco_robot import FloorSpec
from .metrics import steady_state_metrics

__all__ = ["OPEN_LOOP_VOLTAGES", "open_loop_agreement", "physics_run", "FLOORS"]

#: The open-loop check's constant voltages [V] (a turning drive).
OPEN_LOOP_VOLTAGES = (2.0, 1.0)
#: The floors of the comparison: (label, FloorSpec); bumps lie across the start, 0.3 m ahead.
FLOORS = (("μ = 2 (no slip)", FloorSpec(friction=2.0)),
          ("μ = 0.8", FloorSpec(friction=0.8)),
          ("μ = 0.2", FloorSpec(friction=0.2)),
          ("μ = 2, 1 cm bump", FloorSpec(friction=2.0, bump_height=0.01)))


def open_loop_agreement(t_final: float = 5.0, u=OPEN_LOOP_VOLTAGES) -> dict:
    """Constant voltages on MuJoCo (μ = 2) and on the project's plant (eqs. 12–14 and the
    pose, solve_ivp at 1e-10): the largest relative wheel-speed difference after 0.5 s (and
    the absolute one over the run) and the largest position and heading differences."""
    sc = robot_scenario(2.0, 0.0, t_final=t_final)
    u = np.asarray(u, dtype=float)
    ol = open_loop_mujoco(sc, u, t_final)
    prm = plant_vector(sc.params)
    x0 = np.array([0.0, 1.7e-3, 0, 0, 0, 0, *sc.pose0])
    sol = solve_ivp(lambda t, x: np.array(world_plant_derivative(x, u, np.zeros(6), (0.0, 0.0),
                                                                 prm), float),
                    (0.0, t_final), x0, t_eval=ol["t"], rtol=1e-10, atol=1e-12)
    w = sol.y[2:4].T
    late = ol["t"] >= 0.5
    return dict(u_V=u.tolist(), t_final_s=t_final,
                wheel_speed_rel_diff=float(np.max(np.abs(ol["w"][late] - w[late])
                                                  / np.abs(w[late]))),
                wheel_speed_abs_diff_rad_s=float(np.max(np.abs(ol["w"] - w))),
                position_diff_m=float(np.max(np.hypot(*(ol["pose"][:, :2] - sol.y[6:8].T).T))),
                heading_diff_rad=float(np.max(np.abs(ol["pose"][:, 2] - sol.y[8]))),
                slip_max_m_s=float(np.max(np.abs(ol["slip"]))),
                final_position_m=ol["pose"][-1, :2].tolist())


def physics_run(controller: str, start, t_final: float, floor: FloorSpec | None = None,
                *, told_noise_px: float = 0.0) -> dict:
    """One robot-scenario run (±12 V, an ideal camera, the controller told so) on the
    sampled engine (``floor=None``) or on MuJoCo: the steady-state errors, the slip, the
    result (None when the run failed) and why it failed."""
    d, x0 = start
    sc = robot_scenario(d, x0, t_final=t_final)
    if floor is not None and floor.bump_height > 0:
        floor = dataclasses.replace(floor, bump_y=float(sc.pose0[1]) + 0.3)
    opts = dataclasses.replace(sc.controller_options, camera_noise_px=told_noise_px)
    try:
        res = (simulate(sc, controller, "sampled", options=opts) if floor is None
               else simulate(sc, controller, "mujoco", options=opts, floor=floor))
    except IbvtError as exc:
        return dict(ok=False, error=f"{type(exc).__name__}: {exc}".split("; state")[0],
                    result=None)
    m = steady_state_metrics(res)
    out = dict(ok=True, max_abs_e_x_px=m["max_abs_error_px"]["x"],
               max_abs_e_y_px=m["max_abs_error_px"]["y"],
               max_abs_voltage_ss_V=m["max_abs_voltage_ss_V"], result=res,
               wall_time_s=res.wall_time_s)
    w = res.t >= m["steady_state_from_s"]
    out["saturated"] = bool(np.abs(res["u1"][w]).max() >= 12.0 - 1e-9)
    if "slip1" in res.signals:
        slip = np.abs(np.column_stack([res["slip1"], res["slip2"]]))
        out.update(slip_max_m_s=float(slip.max()), slip_p99_m_s=float(np.percentile(slip, 99)),
                   slip_steady_max_m_s=float(slip[w].max()))
    return out
