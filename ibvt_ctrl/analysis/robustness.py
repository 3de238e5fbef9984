"""Robustness by simulation: plant/model mismatch Monte Carlo and actuator voltage limits.

The controller keeps the nominal model (``Scenario.model_params``) while the true plant
(``Scenario.params``) is perturbed, so a mismatch is one argument. The engine is one
argument too (default ``"sampled"``, 10 ms camera period, the project's default
controller options).
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import IbvtError
from ..laws.controller import ControllerOptions
from ..params import MotorParams, Parameters, RobotParams
from ..scenario import Scenario, paper_scenario
from ..sim.engines import simulate
from .metrics import steady_state_metrics

__all__ = [
    "PERTURBED",
    "perturb_parameters",
    "RunSummary",
    "run_summary",
    "monte_carlo",
    "monte_carlo_summary",
    "transient_metrics",
    "actuator_limit_runs",
]

#: What the mismatch Monte Carlo perturbs in the true plant.
PERTURBED = ("M_bar (3 entries)", "R (2)", "K1 (2)", "K2 (2)", "r", "b", "h")


def perturb_parameters(p: Parameters, rng: np.random.Generator, level: float) -> tuple:
    """The true plant with each physical parameter scaled by an independent factor
    ``U(1 - level, 1 + level)``; the gains are not touched.

    Perturbed: M̄11, M̄22, M̄12 = M̄21 (symmetric; positive definiteness is checked,
    :class:`~ibvt_ctrl.params.RobotParams` refuses otherwise), R, K1, K2 per motor, the
    wheel radius r, the half width b and the target height h.

    Parameters
    ----------
    p : Parameters
        Nominal parameters.
    rng : numpy.random.Generator
    level : float
        Relative half-width of the uniform factors, in (0, 1) (0.1 for ±10 %).

    Returns
    -------
    (Parameters, dict)
        The perturbed set and the factors drawn, by name.
    """
    level = float(level)
    if not (0.0 < level < 1.0):
        raise ValueError(f"level = {level!r} must be in (0, 1) (relative, 0.1 = ±10 %)")
    f = lambda n=None: rng.uniform(1.0 - level, 1.0 + level, n)  # noqa: E731
    M = np.array(p.robot.M_bar)
    fm = f(3)
    M_new = np.array([[M[0, 0] * fm[0], M[0, 1] * fm[2]], [M[1, 0] * fm[2], M[1, 1] * fm[1]]])
    fR, fK1, fK2 = f(2), f(2), f(2)
    fr, fb, fh = f(), f(), f()
    robot = RobotParams(M_bar=M_new, coriolis_coeff=p.robot.coriolis_coeff,
                        wheel_radius=p.robot.wheel_radius * fr,
                        half_width=p.robot.half_width * fb)
    motor = MotorParams(R=tuple(np.array(p.motor.R) * fR), K1=tuple(np.array(p.motor.K1) * fK1),
                        K2=tuple(np.array(p.motor.K2) * fK2))
    camera = dataclasses.replace(p.camera, height=p.camera.height * fh)
    factors = {"M11": fm[0], "M22": fm[1], "M12": fm[2], "R1": fR[0], "R2": fR[1],
               "K1_1": fK1[0], "K1_2": fK1[1], "K2_1": fK2[0], "K2_2": fK2[1],
               "r": fr, "b": fb, "h": fh}
    return p.replace(robot=robot, motor=motor, camera=camera), {k: float(v) for k, v in factors.items()}


@dataclass
class RunSummary:
    """Outcome of one closed-loop run, JSON-friendly (no time histories)."""

    controller: str
    completed: bool
    error_type: str | None = None
    error_time_s: float | None = None
    max_error_px: tuple | None = None          # steady-state max |e_x|, |e_y|
    max_abs_voltage_V: float | None = None
    wall_time_s: float = 0.0
    extra: dict = field(default_factory=dict)

    def success(self, threshold_px: float) -> bool:
        """Completed and both steady-state errors ≤ ``threshold_px``."""
        return self.completed and max(self.max_error_px) <= threshold_px

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def run_summary(scenario: Scenario, controller: str, engine: str = "sampled",
                options: ControllerOptions | None = None, engine_kwargs=None,
                keep=False):
    """Simulate and summarise; a divergence or lost target is recorded, not raised.

    Returns ``RunSummary`` (and the :class:`~ibvt_ctrl.sim.result.SimulationResult` or
    None when ``keep``)."""
    start = time.perf_counter()
    try:
        res = simulate(scenario, controller, engine, options=options, **(engine_kwargs or {}))
    except IbvtError as exc:
        s = RunSummary(controller, False, type(exc).__name__, getattr(exc, "t", None),
                       wall_time_s=time.perf_counter() - start)
        return (s, None) if keep else s
    m = steady_state_metrics(res)
    s = RunSummary(controller, True, None, None,
                   (m["max_abs_error_px"]["x"], m["max_abs_error_px"]["y"]),
                   m["max_abs_voltage_V"], time.perf_counter() - start)
    return (s, res) if keep else s


def monte_carlo(level: float, n: int, *, seed: int = 0, controllers=("backstepping", "adaptive-eso"),
                base: Scenario | None = None, engine: str = "sampled",
                options: ControllerOptions | None = None, engine_kwargs=None) -> list:
    """Mismatch Monte Carlo: ``n`` perturbed true plants at ``level``, each run with every
    controller, which keeps the nominal model (``model_params`` = ``base.params``).

    Parameters
    ----------
    level : float
        ±level relative perturbation (:func:`perturb_parameters`).
    n : int
        Number of samples (>= 1).
    seed : int
        Seed of ``numpy.random.default_rng``; the same seed gives the same plants.
    controllers : sequence of str
    base : Scenario, optional
        Default :func:`~ibvt_ctrl.scenario.paper_scenario`.
    engine : str
        Simulation engine (``"sampled"``; any registered engine).
    options, engine_kwargs
        Passed to :func:`~ibvt_ctrl.sim.engines.simulate`.

    Returns
    -------
    list of dict
        One per (sample, controller): ``sample``, ``factors``, ``scenario`` (the run's),
        ``summary`` (RunSummary).
    """
    if int(n) < 1:
        raise ValueError(f"n = {n!r} must be >= 1")
    base = base or paper_scenario()
    rng = np.random.default_rng(seed)
    nominal = base.controller_params
    out = []
    for i in range(int(n)):
        true_p, factors = perturb_parameters(base.params, rng, level)
        sc = base.replace(params=true_p, model_params=nominal, name=f"{base.name}-mc{i}")
        for c in controllers:
            out.append({"sample": i, "factors": factors, "scenario": sc,
                        "summary": run_summary(sc, c, engine, options, engine_kwargs)})
    return out


def monte_carlo_summary(records, threshold_px: float) -> dict:
    """Per controller: number of runs, completion rate (no divergence or target loss),
    success rate (completed and steady-state max |e_x|, |e_y| ≤ ``threshold_px``), worst
    steady-state errors [px] over the completed runs and the sample that gave them."""
    out = {}
    for c in dict.fromkeys(r["summary"].controller for r in records):
        rs = [r for r in records if r["summary"].controller == c]
        done = [r for r in rs if r["summary"].completed]
        worst = max(done, key=lambda r: max(r["summary"].max_error_px), default=None)
        out[c] = {
            "runs": len(rs),
            "completed_rate": len(done) / len(rs),
            "success_rate": sum(r["summary"].success(threshold_px) for r in rs) / len(rs),
            "worst_max_error_px": None if worst is None else list(worst["summary"].max_error_px),
            "worst_sample": None if worst is None else worst["sample"],
            "median_max_error_x_px": (float(np.median([r["summary"].max_error_px[0] for r in done]))
                                      if done else None),
            "failures": [{"sample": r["sample"], "error": r["summary"].error_type,
                          "t_s": r["summary"].error_time_s} for r in rs if not r["summary"].completed],
        }
    return out


def transient_metrics(res, band_px: float = 20.0) -> dict:
    """Transient of one run.

    Returns
    -------
    dict
        ``peak_error_px`` (max of ‖e1‖ over the run), ``overshoot_x_px`` (largest e_x of
        the sign opposite to e_x(0), 0 if none), ``settling_time_s`` (first time after
        which ‖e1‖ ≤ ``band_px`` for the rest of the run; None if never),
        ``max_abs_voltage_V``, ``saturated_fraction`` (share of samples where the limit
        clipped at least one voltage, |u_cmd - u| > 1e-9 V), ``steady_max_abs_voltage_V``
        (over the steady-state window), ``delta_hat_final`` (δ̂ at the end [m/s]),
        ``d_hat_max_ss`` and ``d_max_ss`` (largest ‖d̂‖ and ‖d‖ over the steady-state
        window [N·m/s]; zero d̂ for the baseline).
    """
    e = res.e1_px
    norm = np.hypot(e[:, 0], e[:, 1])
    s0 = np.sign(e[0, 0])
    over = float(max(0.0, np.max(-s0 * e[:, 0]))) if s0 != 0 else 0.0
    outside = np.nonzero(norm > band_px)[0]
    if outside.size == 0:
        ts = 0.0
    elif outside[-1] == norm.size - 1:
        ts = None
    else:
        ts = float(res.t[outside[-1] + 1])
    u = res.stack(("u1", "u2"))
    uc = res.stack(("u_cmd1", "u_cmd2"))
    sat = float(np.mean(np.any(np.abs(uc - u) > 1e-9, axis=1)))
    ss = res.t >= res.scenario.steady_state_start - 1e-12
    dh = np.linalg.norm(res.stack(("d_hat1", "d_hat2"))[ss], axis=1)
    d = np.linalg.norm(res.stack(("d1", "d2"))[ss], axis=1)
    return {"peak_error_px": float(norm.max()), "overshoot_x_px": over,
            "settling_time_s": ts, "max_abs_voltage_V": float(np.max(np.abs(u))),
            "saturated_fraction": sat,
            "steady_max_abs_voltage_V": float(np.max(np.abs(u[ss]))),
            "delta_hat_final": [float(res["delta_hat1"][-1]), float(res["delta_hat2"][-1])],
            "d_hat_max_ss": float(dh.max()), "d_max_ss": float(d.max())}


def actuator_limit_runs(limits=(None, 48.0, 24.0, 12.0), controllers=("backstepping", "adaptive-eso"),
                        *, base: Scenario | None = None, engine: str = "sampled",
                        engine_kwargs=None, band_px: float = 20.0) -> list:
    """Each of ``controllers`` on ``base`` (default the paper scenario) with each symmetric
    voltage limit [V] (``ControllerOptions(camera_noise_px=0.0, voltage_limit=...)``; None = unlimited).

    Returns
    -------
    list of dict
        ``controller``, ``limit_V``, ``summary`` (RunSummary), ``transient`` (dict of
        :func:`transient_metrics` or None on failure), ``result`` (SimulationResult or None).
    """
    base = base or paper_scenario()
    out = []
    for lim in limits:
        opts = ControllerOptions(camera_noise_px=0.0, voltage_limit=lim)
        for c in controllers:
            s, res = run_summary(base, c, engine, opts, engine_kwargs, keep=True)
            out.append({"controller": c, "limit_V": lim, "summary": s,
                        "transient": None if res is None else transient_metrics(res, band_px),
                        "result": res})
    return out
