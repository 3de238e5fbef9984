"""Open-loop plant simulation with python-control (the reference integrator)."""
from __future__ import annotations

import time

import control as ct
import numpy as np

from ..blocks.plant import PLANT_OUTPUTS, PLANT_STATES, make_plant
from ..blocks.world import WORLD_OUTPUTS, WORLD_STATES, make_world_plant
from ..errors import DivergenceError, SimulationError
from ..scenario import EXOGENOUS_SIGNALS, Scenario
from ..signals import VectorSignal
from .budget import check_size, run_size
from .checks import check_trajectory
from .result import SimulationResult

__all__ = ["simulate_open_loop"]


def _as_voltage_signal(u) -> VectorSignal:
    if isinstance(u, VectorSignal):
        if u.size != 2:
            raise ValueError(f"u has {u.size} channels; the plant takes 2 voltages (u1, u2)")
        return u
    arr = np.asarray(u, dtype=float)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"u = {u!r} must be a VectorSignal of 2 channels or two finite "
                         f"voltages [V]")
    return VectorSignal.constant(arr)


def simulate_open_loop(scenario: Scenario, u, *, t_final: float | None = None,
                       input_step: float = 1e-3, method: str = "RK45",
                       rtol: float = 1e-8, atol: float = 1e-10,
                       fov_check: bool | None = None) -> SimulationResult:
    """Simulate the plant under given motor voltages with ``ct.input_output_response``.

    Parameters
    ----------
    scenario : Scenario
        Initial state, exogenous signals (θ, ε, d) and parameters. A world-frame scenario
        (``scenario.target``) is run on the world plant, θ coming from the geometry.
    u : VectorSignal or (float, float)
        Motor voltages [V]: a signal of 2 channels or constants.
    t_final : float, optional
        Horizon [s]; default ``scenario.t_final``.
    input_step : float
        Spacing of the grid the inputs are sampled on [s]; python-control interpolates
        linearly between these points.
    method, rtol, atol
        ``scipy.integrate.solve_ivp`` method and tolerances.
    fov_check : bool, optional
        Stop with :class:`~ibvt_ctrl.errors.TargetLostError` when the target leaves the
        image; default ``scenario.fov_check``.

    Returns
    -------
    SimulationResult
        On the scenario's output grid (``dt``), with ``controller="open-loop"`` and
        ``engine="python-control"``.
    """
    u_sig = _as_voltage_signal(u)
    fov_check = scenario.fov_check if fov_check is None else bool(fov_check)
    t_end = scenario.t_final if t_final is None else float(t_final)
    if not (np.isfinite(t_end) and t_end > 0):
        raise ValueError(f"t_final = {t_final!r} must be finite and > 0")
    if not (0 < input_step <= scenario.dt):
        raise ValueError(f"input_step = {input_step!r} must be in (0, dt = {scenario.dt}]")
    check_size(run_size(t_end, scenario.dt, max(1, int(np.ceil(scenario.dt / input_step - 1e-9))),
                        9, 9), keys="t_final / dt (and dt / input_step)")
    n_in = int(np.ceil(t_end / input_step))
    t_in = np.linspace(0.0, t_end, n_in + 1)
    t_out = np.arange(int(round(t_end / scenario.dt)) + 1) * scenario.dt
    t_out = t_out[t_out <= t_end + 1e-12]
    exo = scenario.exogenous(t_in)
    p = scenario.params
    if scenario.target is None:
        sys = make_plant(p, fov_check=fov_check)
        inputs = np.concatenate([u_sig(t_in), exo], axis=-1)
        x0 = scenario.initial_plant_state()
        state_names, output_names = PLANT_STATES, PLANT_OUTPUTS
    else:
        sys = make_world_plant(p, scenario.target, fov_check=fov_check)
        inputs = np.concatenate([u_sig(t_in), exo[:, 2:]], axis=-1)
        x0 = np.concatenate([scenario.initial_plant_state(), scenario.pose0])
        state_names = PLANT_STATES + WORLD_STATES
        output_names = PLANT_OUTPUTS + WORLD_OUTPUTS
    start = time.perf_counter()
    try:
        resp = ct.input_output_response(
            sys, t_in, inputs.T, x0, evaluation_times=t_out, solve_ivp_method=method,
            solve_ivp_kwargs=dict(rtol=rtol, atol=atol, max_step=scenario.dt))
    except SimulationError:
        raise
    except RuntimeError as exc:  # the solver gave up (python-control re-raises its message)
        raise DivergenceError(f"integrator failed: {exc}") from None
    wall = time.perf_counter() - start
    states = resp.states.T
    check_trajectory(resp.time, states, state_names, p.camera, fov=fov_check)
    signals = {name: resp.outputs[k] for k, name in enumerate(output_names)}
    signals["u1"], signals["u2"] = u_sig(resp.time).T
    exo_out = scenario.exogenous(resp.time)
    for k, name in enumerate(EXOGENOUS_SIGNALS):
        signals.setdefault(name, exo_out[:, k])  # θ of a world scenario is an output
    return SimulationResult(t=resp.time, signals=signals, scenario=scenario,
                            controller="open-loop", engine="python-control",
                            wall_time_s=wall)
