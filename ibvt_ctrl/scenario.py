"""Scenarios: time grid, initial state, reference and exogenous signals.

A :class:`Scenario` carries the *true* plant parameters with it (and, optionally, the
controller's model of them), so that ``simulate(scenario, controller)`` needs nothing else.
Pixels appear only here, at the edge: ``s0_px`` and ``sd_px`` are converted to metres once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from .laws.options import ControllerOptions
from .model.camera import check_image_point
from .model.motor import torque_rate_disturbance
from .model.world import project, world_to_camera
from .params import Parameters, paper_parameters
from .sensing import CameraConditions
from .signals import Constant, Exponential, Harmonic, Ramp, Signal, Step, VectorSignal

__all__ = [
    "D_READINGS",
    "EXOGENOUS_SIGNALS",
    "WorldTarget",
    "Scenario",
    "paper_scenario",
    "maneuver_scenario",
    "maneuver_theta",
    "MANEUVER_STEP_TIMES",
    "paper_theta",
    "paper_eps",
    "paper_d_bar",
    "still_scenario",
    "world_line_scenario",
    "ROBOT_VOLTAGE_LIMIT",
    "robot_target",
    "robot_scenario",
    "SCENARIOS",
    "get_scenario",
]

#: How the §IV vector d̄ enters eq. 14: ``"voltage"`` — d̄ is the voltage disturbance of
#: eq. 9 [V] and d = -K2 d̄ (eq. 11); ``"torque-rate"`` — d̄ is d itself [N·m/s].
D_READINGS = ("voltage", "torque-rate")

#: Order of the plant's exogenous inputs.
EXOGENOUS_SIGNALS = ("theta1", "theta2", "eps1", "eps2", "d1", "d2")


def paper_theta() -> VectorSignal:
    """θ(t) = [0.5 sin(t+π/5), 2.6 cos(3.3t+π/7) + e^{-t}] [m/s] (§IV)."""
    return VectorSignal((
        Signal((Harmonic(0.5, 1.0, math.pi / 5),)),
        Signal((Harmonic(2.6, 3.3, math.pi / 7, cosine=True), Exponential(1.0, 1.0))),
    ))


def paper_eps() -> VectorSignal:
    """ε(t) = [0.5 cos(t+π/6), 2 cos(2.7t+π/3) + 1.2 e^{-t}] [rad/s²] (§IV, the first
    vector printed as "d̄"; docs/model.md, "Misprints corrected")."""
    return VectorSignal((
        Signal((Harmonic(0.5, 1.0, math.pi / 6, cosine=True),)),
        Signal((Harmonic(2.0, 2.7, math.pi / 3, cosine=True), Exponential(1.2, 1.0))),
    ))


def paper_d_bar() -> VectorSignal:
    """d̄(t) = [1.3 sin(2.35t-π/6) + 1.45 cos(1.75t+π/9),
    1.3 sin(3.17t) + 1.4 cos(1.85t+π/7)] (§IV)."""
    return VectorSignal((
        Signal((Harmonic(1.3, 2.35, -math.pi / 6),
                Harmonic(1.45, 1.75, math.pi / 9, cosine=True))),
        Signal((Harmonic(1.3, 3.17, 0.0),
                Harmonic(1.4, 1.85, math.pi / 7, cosine=True))),
    ))


@dataclass(frozen=True)
class WorldTarget:
    """A target moving in the world plane; its velocity is the exact derivative.

    Parameters
    ----------
    position : VectorSignal
        Two channels ``(q_x, q_z)`` [m] made of differentiable terms.
    """

    position: VectorSignal

    def __post_init__(self):
        if not isinstance(self.position, VectorSignal) or self.position.size != 2:
            raise ValueError(f"WorldTarget.position = {self.position!r} must be a "
                             f"VectorSignal with 2 channels (q_x, q_z) [m]")
        object.__setattr__(self, "_velocity", self.position.derivative())

    def velocity(self, t):
        """``q̇(t)`` [m/s], shape ``np.shape(t) + (2,)``."""
        return self._velocity(t)

    @classmethod
    def straight(cls, start, velocity) -> "WorldTarget":
        """Constant velocity from ``start`` [m] with ``velocity`` [m/s]."""
        return cls(VectorSignal(tuple(Signal((Constant(p0), Ramp(v)))
                                      for p0, v in zip(start, velocity))))

    @classmethod
    def circle(cls, center, radius: float, rate: float, phase: float = 0.0) -> "WorldTarget":
        """Circle of ``radius`` [m] about ``center`` [m] at angular ``rate`` [rad/s]."""
        return cls(VectorSignal((
            Signal((Constant(center[0]), Harmonic(radius, rate, phase, cosine=True))),
            Signal((Constant(center[1]), Harmonic(radius, rate, phase))),
        )))


def _vec2(owner: str, name: str, value) -> tuple[float, float]:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner}.{name} = {value!r} must be two finite numbers")
    return (float(arr[0]), float(arr[1]))


@dataclass(frozen=True)
class Scenario:
    """A closed- or open-loop experiment.

    Parameters
    ----------
    name : str
    params : Parameters
        The true plant (and default controller) parameters.
    t_final : float
        Horizon [s].
    dt : float
        Camera / sampling period and output step [s]. Paper: 0.01 s.
    s0_px : (float, float) or None
        Initial image point [px] (centre origin). None when ``target`` gives it.
    sd_px : (float, float)
        Desired image point [px].
    theta : VectorSignal or None
        θ(t) [m/s]; None when ``target`` is given (θ then follows from the geometry).
    eps : VectorSignal
        ε(t) of eq. 13 [rad/s²].
    d_bar : VectorSignal
        The disturbance vector listed in §IV, read according to ``d_reading``.
    d_reading : {"voltage", "torque-rate"}
        See :data:`D_READINGS`.
    w0, tau0 : (float, float)
        Initial wheel speeds [rad/s] and torques [N·m].
    steady_state_from : float or None
        Start of the steady-state window of the metrics [s]. None: a quarter of the
        horizon (5 s of the paper's 20 s, docs/design.md §4.10), resolved by
        :attr:`steady_state_start` so that ``replace(t_final=...)`` moves it along.
    target : WorldTarget or None
        Drive the scenario from a world-frame target trajectory instead of θ(t).
    pose0 : (float, float, float)
        Initial robot pose ``(p_x, p_z, ψ)`` [m, m, rad] for a world-frame scenario.
    model_params : Parameters or None
        The controller's model of the plant, where it differs from ``params``.
    fov_check : bool
        Stop with :class:`~ibvt_ctrl.errors.TargetLostError` when the target leaves the
        image. False models an unbounded image plane (as the paper's simulation does);
        ``y <= 0`` always stops.
    camera_conditions : CameraConditions
        Noise, quantization, latency, jitter and lost frames of the controller's camera
        (sampled engine; default the ideal camera of the paper).
    controller_options : ControllerOptions or None
        The controller options runs of this scenario use (e.g. the ±12 V limit of the
        ``robot`` scenario); None for the defaults. ``simulate(..., options=...)`` given
        explicitly replaces them; the sampled engines set the period to ``dt``.
    """

    name: str = "custom"
    params: Parameters = field(default_factory=paper_parameters)
    t_final: float = 20.0
    dt: float = 0.01
    s0_px: tuple | None = (-200.0, 200.0)
    sd_px: tuple = (0.0, 10.0)
    theta: VectorSignal | None = field(default_factory=lambda: VectorSignal.zeros(2))
    eps: VectorSignal = field(default_factory=lambda: VectorSignal.zeros(2))
    d_bar: VectorSignal = field(default_factory=lambda: VectorSignal.zeros(2))
    d_reading: str = "voltage"
    w0: tuple = (0.0, 0.0)
    tau0: tuple = (0.0, 0.0)
    steady_state_from: float | None = None
    target: WorldTarget | None = None
    pose0: tuple = (0.0, 0.0, 0.0)
    model_params: Parameters | None = None
    fov_check: bool = True
    camera_conditions: CameraConditions = field(default_factory=CameraConditions)
    controller_options: ControllerOptions | None = None

    def __post_init__(self):
        owner = "Scenario"
        if self.controller_options is not None and not isinstance(self.controller_options,
                                                                  ControllerOptions):
            raise ValueError(f"{owner}.controller_options = {self.controller_options!r} must be "
                             f"a ControllerOptions or None")
        if not isinstance(self.params, Parameters):
            raise ValueError(f"{owner}.params = {self.params!r} must be a Parameters")
        if not isinstance(self.camera_conditions, CameraConditions):
            raise ValueError(f"{owner}.camera_conditions = {self.camera_conditions!r} must be a "
                             f"CameraConditions")
        if self.model_params is not None and not isinstance(self.model_params, Parameters):
            raise ValueError(f"{owner}.model_params = {self.model_params!r} must be a "
                             f"Parameters or None")
        for name in ("t_final", "dt"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{owner}.{name} = {v!r} must be finite and > 0")
            object.__setattr__(self, name, v)
        if self.dt > self.t_final:
            raise ValueError(f"{owner}.dt = {self.dt!r} must be <= t_final = {self.t_final!r}")
        if self.steady_state_from is not None:
            ss = float(self.steady_state_from)
            if not (0.0 <= ss < self.t_final):
                raise ValueError(f"{owner}.steady_state_from = {ss!r} must be in "
                                 f"[0, t_final = {self.t_final!r})")
            object.__setattr__(self, "steady_state_from", ss)
        if self.d_reading not in D_READINGS:
            raise ValueError(f"{owner}.d_reading = {self.d_reading!r} must be one of {D_READINGS}")
        for name in ("eps", "d_bar"):
            sig = getattr(self, name)
            if not isinstance(sig, VectorSignal) or sig.size != 2:
                raise ValueError(f"{owner}.{name} = {sig!r} must be a VectorSignal with 2 channels")
        if self.target is None:
            if not isinstance(self.theta, VectorSignal) or self.theta.size != 2:
                raise ValueError(f"{owner}.theta = {self.theta!r} must be a VectorSignal with 2 "
                                 f"channels (or give a world-frame target)")
            if self.s0_px is None:
                raise ValueError(f"{owner}.s0_px is None; give the initial image point [px] "
                                 f"(or a world-frame target)")
            object.__setattr__(self, "s0_px", _vec2(owner, "s0_px", self.s0_px))
        else:
            if not isinstance(self.target, WorldTarget):
                raise ValueError(f"{owner}.target = {self.target!r} must be a WorldTarget")
            if self.theta is not None or self.s0_px is not None:
                raise ValueError(f"{owner}: with a world-frame target, theta and s0_px follow from "
                                 f"the geometry; pass theta=None and s0_px=None "
                                 f"(got theta={self.theta!r}, s0_px={self.s0_px!r})")
            pose = np.asarray(self.pose0, dtype=float)
            if pose.shape != (3,) or not np.all(np.isfinite(pose)):
                raise ValueError(f"{owner}.pose0 = {self.pose0!r} must be three finite numbers "
                                 f"(p_x [m], p_z [m], psi [rad])")
            object.__setattr__(self, "pose0", tuple(float(v) for v in pose))
        object.__setattr__(self, "sd_px", _vec2(owner, "sd_px", self.sd_px))
        object.__setattr__(self, "w0", _vec2(owner, "w0", self.w0))
        object.__setattr__(self, "tau0", _vec2(owner, "tau0", self.tau0))
        cam = self.params.camera
        for name, s in (("initial image point", self.s0), ("sd_px", self.sd)):
            try:
                check_image_point(s, cam, fov=True)
            except Exception as exc:
                raise ValueError(f"{owner}: {name} {np.round(cam.to_px(s), 3).tolist()} px is not "
                                 f"usable: {exc}") from None

    # ----------------------------------------------------------------- derived values
    @cached_property
    def s0(self) -> np.ndarray:
        """Initial image point [m]."""
        if self.target is None:
            return self.params.camera.from_px(self.s0_px)
        XZ = world_to_camera(self.pose0[:2], self.pose0[2], self.target.position(0.0))
        return project(XZ, self.params.camera)

    @cached_property
    def sd(self) -> np.ndarray:
        """Desired image point s_d [m] (eq. 15)."""
        return self.params.camera.from_px(self.sd_px)

    @property
    def steady_state_start(self) -> float:
        """Start of the steady-state window [s]: ``steady_state_from``, or a quarter of
        the horizon when that is None."""
        return 0.25 * self.t_final if self.steady_state_from is None else self.steady_state_from

    @property
    def controller_params(self) -> Parameters:
        """The parameters the controller designs with (``model_params`` or ``params``)."""
        return self.params if self.model_params is None else self.model_params

    def time_grid(self) -> np.ndarray:
        """Output times ``0, dt, 2dt, ..., t_final`` [s]."""
        n = int(round(self.t_final / self.dt))
        return np.arange(n + 1) * self.dt

    def d(self, t):
        """Torque-rate disturbance d(t) of eq. 14 [N·m/s], per ``d_reading``."""
        d_bar = self.d_bar(t)
        if self.d_reading == "voltage":
            return torque_rate_disturbance(d_bar, self.params.motor)
        return d_bar

    def exogenous(self, t) -> np.ndarray:
        """Plant exogenous inputs in the order of :data:`EXOGENOUS_SIGNALS`.

        For a world-frame scenario θ depends on the robot's heading and is not exogenous;
        its columns are then zero (the world block supplies θ).
        """
        theta = (self.theta(t) if self.target is None
                 else np.zeros(np.shape(t) + (2,)))
        return np.concatenate([theta, self.eps(t), self.d(t)], axis=-1)

    def loop_inputs(self, names, t) -> np.ndarray:
        """The closed loop's external inputs ``names`` (of ``theta1, theta2, eps1, eps2,
        d1, d2, x_d, y_d``) at times ``t``, shape ``(len(names), len(t))``, ready for
        ``ct.input_output_response``."""
        t = np.asarray(t, dtype=float)
        exo = self.exogenous(t)
        by_name = dict(zip(EXOGENOUS_SIGNALS, exo.T))
        by_name["x_d"] = np.full(t.shape, self.sd[0])
        by_name["y_d"] = np.full(t.shape, self.sd[1])
        unknown = [n for n in names if n not in by_name]
        if unknown:
            raise ValueError(f"loop input {unknown[0]!r} is not one of {sorted(by_name)}")
        return np.array([by_name[n] for n in names])

    def initial_plant_state(self) -> np.ndarray:
        """``[x, y, w1, w2, tau1, tau2]`` at t = 0 (SI)."""
        return np.concatenate([self.s0, self.w0, self.tau0])

    def options_for_run(self, options: ControllerOptions | None = None) -> ControllerOptions:
        """The controller options of a run: ``options`` when given, else
        :attr:`controller_options`, else the defaults."""
        if options is not None:
            if not isinstance(options, ControllerOptions):
                raise ValueError(f"options = {options!r} must be a ControllerOptions or None")
            return options
        return self.controller_options if self.controller_options is not None else (
            ControllerOptions())

    def replace(self, **changes) -> "Scenario":
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def perturbed_start(self, rel: float) -> "Scenario":
        """A copy whose initial image point is moved by ``rel``·|s0| (the round-off check,
        ``docs/reproducibility.md``): an image-frame scenario's ``s0_px`` scaled by
        ``1 + rel``; a world-frame one's robot start moved sideways by the distance that
        shifts the image point by as much (Z/λ · rel·|s|)."""
        rel = float(rel)
        if not (math.isfinite(rel) and abs(rel) < 1e-3):
            raise ValueError(f"rel = {rel!r} must be finite and below 1e-3 in size")
        if self.target is None:
            s0 = np.asarray(self.s0_px, dtype=float)
            return self.replace(s0_px=tuple(float(v) for v in s0 * (1.0 + rel)))
        cam = self.params.camera
        p0, psi = np.asarray(self.pose0[:2], dtype=float), float(self.pose0[2])
        XZ = world_to_camera(p0, psi, np.asarray(self.target.position(0.0), dtype=float))
        s = project(XZ, cam)
        shift = rel * float(np.hypot(*s)) * float(XZ[1]) / cam.focal_length   # [m] sideways
        px, pz, _ = self.pose0
        return self.replace(pose0=(px + shift * math.cos(psi), pz - shift * math.sin(psi),
                                   psi))


def paper_scenario(d_reading: str = "torque-rate", **changes) -> Scenario:
    """The simulation of the paper's §IV (docs/design.md §3, §4).

    Parameters
    ----------
    d_reading : {"torque-rate", "voltage"}
        How the listed d̄ enters eq. 14 (:data:`D_READINGS`). Default ``"torque-rate"``
        (d = d̄): with it the standard backstepping gives the paper's 49 px x error
        (51 px here); read as a voltage disturbance (d = -K2 d̄) it gives 146–243 px
        (sampled at 10 ms, continuous; docs/design.md §4.4, ``ibvt-ctrl report paper``).
    **changes
        Any other :class:`Scenario` field to override.

    Returns
    -------
    Scenario
        20 s, dt = 0.01 s, s(0) = [-200, 200] px, s_d = [0, 10] px, θ, ε, d̄ of §IV,
        ϖ(0) = τ(0) = 0, steady state from a quarter of the horizon (5 s), paper
        parameters, and no field-of-view limit (``fov_check=False``): the paper's
        simulation has none, and its baseline's projection leaves the 512 × 512 image
        within 0.1 s (the paper study shows it with the check on).
    """
    base = dict(name="paper", params=paper_parameters(), t_final=20.0, dt=0.01,
                s0_px=(-200.0, 200.0), sd_px=(0.0, 10.0), theta=paper_theta(),
                eps=paper_eps(), d_bar=paper_d_bar(), d_reading=d_reading, fov_check=False)
    base.update(changes)
    return Scenario(**base)


def still_scenario(**changes) -> Scenario:
    """The paper's initial and desired image points with a still target and no
    disturbances (θ = ε = d = 0): the nominal case."""
    base = dict(name="still", fov_check=True, theta=VectorSignal.zeros(2),
                eps=VectorSignal.zeros(2), d_bar=VectorSignal.zeros(2))
    base.update(changes)
    return paper_scenario(**base)


def world_line_scenario(**changes) -> Scenario:
    """A world-frame scenario: the target starts 5 m ahead and 0.5 m to the right of the
    robot and walks across at 0.3 m/s while receding at 0.2 m/s; no disturbances."""
    base = dict(name="world-line", params=paper_parameters(), t_final=20.0, dt=0.01,
                s0_px=None, sd_px=(0.0, 10.0), theta=None,
                target=WorldTarget.straight((0.5, 5.0), (0.3, 0.2)),
                pose0=(0.0, 0.0, 0.0))
    base.update(changes)
    return Scenario(**base)


#: The ``robot`` scenario's supply: ±12 V [V].
ROBOT_VOLTAGE_LIMIT = 12.0


def robot_target() -> WorldTarget:
    """A target that walks like a person [m]: ``q_x = 4.3 sin(0.18t) + 0.6 sin(0.55t)``,
    ``q_z = 2.5 sin(0.11t) + 0.4 cos(0.45t)``; speed 0.01–1.17 m/s (mean 0.58), with
    slow-downs and turns, over a 9.8 m × 5.8 m area (it never leaves it, so a ten-minute run
    stays near the origin)."""
    return WorldTarget(VectorSignal((
        Signal((Harmonic(4.3, 0.18), Harmonic(0.6, 0.55))),
        Signal((Harmonic(2.5, 0.11), Harmonic(0.4, 0.45, cosine=True))),
    )))


def robot_scenario(distance: float = 2.0, x0_px: float = 0.0, **changes) -> Scenario:
    """A scenario a real robot can meet: the paper's robot and motors with a ±12 V supply
    (``controller_options``), a 100 Hz camera with the field-of-view check on, a target
    that walks like a person (:func:`robot_target`) with the paper's ε and d̄ (read as a
    torque rate), ten minutes.

    Parameters
    ----------
    distance : float
        The target's initial distance along the optical axis [m] (the grid of the robot
        study: 1, 2, 3 m).
    x0_px : float
        The target's initial image column [px] (the grid: -150, 0, 150 px). The robot's
        initial pose puts the target there; it faces +z.
    **changes
        Any other :class:`Scenario` field.

    Returns
    -------
    Scenario
        ``s_d = (0, 25)`` px: the target centred, about 2 m away (y = λh/Z, h = 0.1 m);
        steady state from 20 s (a quarter of a horizon up to 20 s); robust-eso's defaults with the ±12 V limit.
    """
    d = float(distance)
    if not (np.isfinite(d) and 0.3 <= d <= 6.0):
        raise ValueError(f"robot_scenario: distance = {distance!r} must be in [0.3, 6] m")
    params = changes.pop("params", paper_parameters())
    cam = params.camera
    half = 0.5 * cam.resolution[0]
    x0 = float(x0_px)
    if not (np.isfinite(x0) and abs(x0) < half):
        raise ValueError(f"robot_scenario: x0_px = {x0_px!r} must be inside the image, "
                         f"|x0_px| < {half:g} px")
    X0 = x0 * cam.pixel_pitch * d / cam.focal_length
    q0 = robot_target().position(0.0)
    base = dict(name="robot", params=params, t_final=600.0, dt=0.01, s0_px=None,
                sd_px=(0.0, 25.0), theta=None, target=robot_target(),
                pose0=(float(q0[0]) - X0, float(q0[1]) - d, 0.0), eps=paper_eps(),
                d_bar=paper_d_bar(), d_reading="torque-rate",
                steady_state_from=20.0 if float(changes.get("t_final", 600.0)) > 20.0 else None,
                fov_check=True,
                controller_options=ControllerOptions(voltage_limit=ROBOT_VOLTAGE_LIMIT))
    base.update(changes)
    return Scenario(**base)


#: Step times of :func:`maneuver_theta` [s]: θ1 flips at the first and third, θ2 at the
#: second and fourth.
MANEUVER_STEP_TIMES = (6.0, 8.0, 12.0, 14.0)


def maneuver_theta(step_times=MANEUVER_STEP_TIMES) -> VectorSignal:
    """A manoeuvring target: θ piecewise constant with steps [m/s]. With the default
    times: θ1 = 0.5 (t < 6), -0.5 (6 ≤ t < 12), 0.5 after; θ2 = 1.5 (t < 8),
    3.0 (8 ≤ t < 14), 1.0 after."""
    try:
        times = np.asarray(step_times, dtype=float)
    except (TypeError, ValueError):
        times = np.empty(0)
    if (times.shape != (4,) or not np.all(np.isfinite(times))
            or np.asarray(step_times).dtype == bool):
        raise ValueError(f"step_times = {step_times!r} must be four increasing times >= 0 [s]")
    t1, t2, t3, t4 = (float(v) for v in times)
    if not 0.0 <= t1 <= t2 <= t3 <= t4:
        raise ValueError(f"step_times = {step_times!r} must be four increasing times >= 0 [s]")
    return VectorSignal((
        Signal((Constant(0.5), Step(-1.0, t1), Step(1.0, t3))),
        Signal((Constant(1.5), Step(1.5, t2), Step(-2.0, t4))),
    ))


def maneuver_scenario(step_times=MANEUVER_STEP_TIMES, **changes) -> Scenario:
    """The paper's scenario with a manoeuvring target: θ of :func:`maneuver_theta` (steps
    at ``step_times``) in place of the smooth θ(t); ε, d̄, gains and image points as in §IV."""
    base = dict(name="maneuver", theta=maneuver_theta(step_times))
    base.update(changes)
    return paper_scenario(**base)


#: Named scenarios for the CLI and the reports.
SCENARIOS = {"paper": paper_scenario, "still": still_scenario,
             "world-line": world_line_scenario, "maneuver": maneuver_scenario,
             "robot": robot_scenario}


def get_scenario(name: str, **changes) -> Scenario:
    """The named scenario of :data:`SCENARIOS`, with optional field overrides."""
    try:
        factory = SCENARIOS[name]
    except KeyError:
        raise ValueError(f"scenario = {name!r} is not one of {sorted(SCENARIOS)}") from None
    return factory(**changes)
