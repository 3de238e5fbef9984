"""The controllers of §III–IV as one evaluation, in continuous or sampled time.

:class:`ControllerCore` strings the steps of :mod:`.backstepping` together with the bound
estimator (eq. 19), the two ESOs (eqs. 25, 34) and the derivative estimates of ϖ_d and τ_d.
The python-control blocks, the sampled engines (compiled or run as Python) and the
analyses all call it; its evaluation is :func:`~ibvt_ctrl.laws.parts.law.law_terms` and its
sampled step :func:`~ibvt_ctrl.laws.step.controller_step` (kernels), so each equation and
the order of the steps live in one place. Its state layout comes from the table
:func:`~ibvt_ctrl.laws.parts.base.state_blocks`.

Controllers (``CONTROLLERS``):

``"adaptive-eso"``
    eqs. 39–41 with the update law (19) and the ESOs (25), (34) — the paper's design.
``"backstepping"``
    the standard backstepping of §IV: same gains, no δ̂, no ESOs, no σ terms.
``"kalman-vse"``
    the competing baseline of the paper's ref. [9]: a discrete Kalman visual state
    estimator of ŝ and θ̂ (:mod:`.kalman`) and eqs. 39–41 with the certainty-equivalence
    feed-forward −Φθ̂ in place of the sgn·δ̂ term; ε and d by the ESOs or by Kalman
    disturbance observers (``KalmanVSEParams.disturbance_observer``). Sampled only.

Derivatives ϖ̇_d, τ̇_d (not specified by the paper; ``docs/design.md`` §4.6), ``derivative=``:

``"filter"``
    first-order command filter ``ṁ = (c - m)/T_f``, derivative ``(c - m)/T_f``
    (continuous; sampled: its ZOH-exact discretization).
``"backward"``
    backward difference ``(c[k] - c[k-1])/Ts`` (sampled controller only).
``"command-filtered"``
    command-filtered backstepping: the commands through second-order filters whose
    states give the derivatives, with compensating signals
    (:mod:`~ibvt_ctrl.laws.parts.command_filter`).
``"analytic"``
    the derivatives of the commands along the controller's model of the loop, with its
    estimates (:mod:`~ibvt_ctrl.laws.analytic`): nothing measured is differenced.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..kernels import components, stack
from ..model.camera import check_image_point
from ..params import Parameters
from . import camera_rule
from .backstepping import (
    COMPENSATION_NONE,
    COMPENSATION_SGN,
    COMPENSATION_THETA,
    lyapunov,
    motor_zoh_rate_gain,
)
from .eso import DiscreteESO, DiscreteRampESO
from .kalman import KalmanDisturbanceObserver, vse_dim
from .layout import ControllerLayout
from .options import (
    CONTROLLER_INPUTS,
    CONTROLLER_OUTPUTS,
    CONTROLLERS,
    DERIVATIVES,
    VSE_OUTPUTS,
    ControllerKind,
    ControllerOptions,
)
from .parts import analytic, command_filter
from .parts.base import (
    F_VISUAL_ESTIMATOR,
    F_WORK_SIZE,
    flag_names,
    parts,
    vector_offsets,
    vector_size,
    visual_estimator,
)
from .parts.law import law_constants
from .parts.visual_eso import delay_frames as visual_delay_frames
from .robust import reference_velocity
from .step import (
    bound_estimate_step,
    command_rate,
    controller_step,
    law_terms,
    next_command_memory,
    saturate,
    step_work_arrays,
)

__all__ = [
    "CONTROLLERS",
    "CONTROLLER_INPUTS",
    "CONTROLLER_OUTPUTS",
    "VSE_OUTPUTS",
    "DERIVATIVES",
    "ControllerKind",
    "ControllerOptions",
    "ControllerCore",
    "LawTerms",
    "command_rate",
    "next_command_memory",
    "saturate",
    "bound_estimate_step",
]


class LawTerms(NamedTuple):
    """Every intermediate of one evaluation of the law (SI units)."""

    e1: np.ndarray
    Phi: np.ndarray
    J: np.ndarray
    w_d: np.ndarray
    w_d_dot: np.ndarray
    e2: np.ndarray
    eps_hat: np.ndarray      # x̂2 used by the law (posterior in the "current" form)
    x1_hat: np.ndarray       # x̂1 matching eps_hat
    tau_d: np.ndarray
    tau_d_dot: np.ndarray
    e3: np.ndarray
    d_hat: np.ndarray        # ẑ2 used by the law
    z1_hat: np.ndarray
    u_cmd: np.ndarray
    u: np.ndarray            # after the voltage limit
    known1: np.ndarray       # f1 + g2 (eq. 24)
    known2: np.ndarray       # f2 + g3 (eq. 33), plus K2(u - u_cmd) under saturation
    vse_x: np.ndarray | None = None     # Kalman VSE posterior [s, θ(, θ̇)]
    vse_P: np.ndarray | None = None
    cov1: tuple | None = None           # Kalman disturbance observers' posterior covariances
    cov2: tuple | None = None
    s_hat: np.ndarray | None = None     # robust-eso's visual observer (posterior)
    eta_hat: np.ndarray | None = None
    eta_rate_hat: np.ndarray | None = None  # the ramp model's η̂ rate [m/s²] (posterior)
    s_ref_dot: np.ndarray | None = None  # robust-eso's reference velocity ṡ_r
    image_error: np.ndarray | None = None  # s - s_d [m] (e1 is s - s_r under a reference)


def _matrix(a):
    a = np.asarray(a, dtype=float)
    return a.reshape(a.shape[:-1] + (2, 2))


class ControllerCore:
    """One controller: its parts, its state layout, its evaluation and its time update.

    Parameters
    ----------
    name : {"adaptive-eso", "robust-eso", "backstepping", "kalman-vse"}
    params : Parameters
        The controller's model of the plant and its gains.
    options : ControllerOptions
    delta_bound : array_like (2,), optional
        The true bound δ (only for the diagnostic V of eq. 42; the law never uses it).

    Attributes
    ----------
    has_bound_estimator, has_disturbance_observers, has_visual_kalman, has_kalman_observers : bool
        The controller's parts (:class:`ControllerKind`; Kalman observers: the
        ``"kalman-vse"`` controller with ``kalman.disturbance_observer = "kalman"``).
    layout : ControllerLayout
        Its state blocks (:func:`~ibvt_ctrl.laws.parts.base.state_blocks`); ``state_names``.
    sampled : bool
        A sampled controller (``options.period``), else continuous.

    Notes
    -----
    :meth:`evaluate`, :meth:`outputs` and :meth:`derivative` take measurements (the
    vector of ``CONTROLLER_INPUTS``) with leading batch axes (not for ``"kalman-vse"``,
    whose filter is filterpy's, one run at a time). :meth:`step` is one frame of the
    sampled controller, one run, by the kernel the sampled engines run
    (:func:`~ibvt_ctrl.laws.step.controller_step`).
    """

    def __init__(self, name: str, params: Parameters, options: ControllerOptions | None = None,
                 delta_bound=None):
        if name not in CONTROLLERS:
            raise ValueError(f"controller = {name!r} is not one of {sorted(CONTROLLERS)}")
        if not isinstance(params, Parameters):
            raise ValueError(f"params = {params!r} must be a Parameters")
        self.name = name
        self.params = params
        self.options = options if options is not None else ControllerOptions()
        kind = CONTROLLERS[name]
        self.has_bound_estimator = kind.bound_estimator
        self.has_disturbance_observers = kind.disturbance_observers
        self.has_visual_kalman = kind.visual_kalman
        #: The camera's pixel noise the controller is told [px] (or assumes).
        self.camera_noise_px = camera_rule.told_noise_px(self.options.camera_noise_px)
        # The continuous controller sees an exact point (no frames, no pixel noise): it is
        # the ideal-camera design whatever it is told.
        ideal = camera_rule.is_ideal(self.camera_noise_px) or self.options.period is None
        if ideal:
            self.camera_noise_px = 0.0
        real = kind.real_camera and self.options.period is not None and not ideal
        #: robust-eso's modifications, each on or off (:data:`~.robust.MODIFICATIONS`).
        self.modifications = self.options.modifications(kind, ideal_camera=ideal)
        #: η̂ of the visual ESO fed to the law (robust-eso's visual observer).
        self.has_visual_compensation = self.modifications["visual_observer"]
        self.has_reference = self.modifications["reference_trajectory"]
        #: The measurement path, resolved: the options', or the kind's default.
        self.measurement = self.options.measurement or ("gated" if real else "raw")
        #: How the voltage limit is shared between the motors, resolved
        #: (:func:`~ibvt_ctrl.laws.parts.law.limit_voltages`).
        self.voltage_allocation = self.options.voltage_allocation or (
            "heading" if real else "independent")
        self.gated = self.measurement == "gated"
        #: The known latency: the frames of history the prediction runs across, the
        #: fraction of the oldest it covers, and the delay D/Ts in frames.
        self.latency_frames = self.options.known_latency_frames
        self.latency_fraction = 1.0
        if self.options.known_latency_s > 0.0 and self.options.period is not None:
            d = self.options.known_latency_s / self.options.period
            self.latency_frames = int(np.ceil(d - 1e-9))
            self.latency_fraction = d - (self.latency_frames - 1)
        elif self.options.known_latency_s > 0.0:
            self.latency_frames = 1         # (refused below: a continuous controller)
        self.delay_frames = (self.latency_frames - 1 + self.latency_fraction
                             if self.latency_frames else 0.0)
        if (self.gated or self.latency_frames) and self.options.period is None:
            raise ValueError(f"ControllerOptions(measurement={self.measurement!r}, "
                             f"known_latency_frames={self.latency_frames}) is the sampled "
                             f"controller's measurement path: give a period (engine "
                             f"'sampled'); the continuous controller takes the raw point")
        #: robust-eso's visual ESO (fed to the law).
        self.has_visual_observer = self.has_visual_compensation
        #: The gated path's own predictor of the image point (an ESO on ṡ = Jϖ + η): the
        #: same measurement path for every ESO controller (the Kalman VSE gates on its own).
        self.has_gate_predictor = self.gated and not (
            kind.visual_kalman or (kind.visual_estimator is not None
                                   and visual_estimator(kind.visual_estimator).gates_itself))
        Ts = self.options.period
        self.sampled = Ts is not None
        if self.has_visual_kalman and not self.sampled:
            raise ValueError(f"controller = {name!r} is a discrete Kalman filter at the camera "
                             f"period: give ControllerOptions(period=...) (e.g. 0.01 s) and "
                             f"use engine='sampled'")
        self.derivative_estimate = self.options.derivative or (
            "filter" if not self.sampled else
            camera_rule.derivative(self.camera_noise_px)
            if real else "backward")
        if self.derivative_estimate == "backward" and not self.sampled:
            raise ValueError("derivative = 'backward' needs a sampled controller "
                             "(options.period = None is continuous); use 'filter'")
        self.command_filtered = self.derivative_estimate == "command-filtered"
        #: ϖ̇_d, τ̇_d along the controller's model (:mod:`~ibvt_ctrl.laws.analytic`): no
        #: memories.
        self.analytic = self.derivative_estimate == "analytic"
        #: (ω_ϖ, ω_τ) of command-filtered backstepping [rad/s] (None without it).
        self.command_filter_bandwidth = None
        if self.command_filtered:
            self.command_filter_bandwidth = (
                self.options.command_filter_bandwidth
                or camera_rule.command_filter_bandwidth(kalman=self.has_visual_kalman))
        self._delta_bound = None if delta_bound is None else np.asarray(delta_bound,
                                                                         dtype=float)
        g = params.gains
        self.W = g.matrix("W")
        #: Γ3 of eq. 41: the paper's, or robust-eso's stiff torque loop (torque_gain·I).
        self.Gamma3 = (self.options.robust.torque_gain * np.eye(2)
                       if self.modifications["stiff_torque_loop"] else g.matrix("Gamma3"))
        self.W_inv = np.linalg.inv(self.W)
        self.filter_tc = g.derivative_filter_tc
        #: κ of the motor-ZOH compensation (1 in continuous time or without it).
        self.rate_gain = (motor_zoh_rate_gain(params.motor, Ts)
                          if self.sampled and self.options.motor_zoh_compensation else 1.0)
        #: The Kalman VSE's tuning with its values left at None resolved from what the
        #: controller is told (:meth:`~.kalman.KalmanVSEParams.resolved`).
        self.kalman = self.options.kalman.resolved(Ts, self.camera_noise_px)
        self.has_kalman_observers = (self.has_visual_kalman
                                     and self.options.kalman.disturbance_observer == "kalman")
        self.observer1 = self.observer2 = None
        rob = self.options.robust
        #: robust-eso's visual observer bandwidths (x, y) [rad/s] and scaled-layer gain
        #: [1/s]: the tuning's, or from the camera's noise (:mod:`.camera_rule`).
        self.visual_bandwidth = rob.visual_bandwidth or camera_rule.visual_bandwidth(
            self.camera_noise_px)
        self.layer_gain = (rob.layer_gain if rob.layer_gain is not None
                           else camera_rule.layer_gain(self.camera_noise_px))
        #: The image point robust-eso's law takes: ``RobustTuning.law_point``, or the
        #: observer's estimate (the measured point told σ = 0).
        self.law_point = rob.law_point or ("measured" if ideal else "estimate")
        #: The visual observer of each image axis, x and y (sampled; None without it).
        #: robust-eso's visual observer models the target's image velocity as a ramp
        #: (``RobustTuning.visual_motion_model = "ramp"``: the ramp ESO, three states).
        self.visual_ramp = self.has_visual_observer and rob.visual_motion_model == "ramp"
        if self.visual_ramp and self.sampled and self.options.eso_form != "current":
            raise ValueError(f"RobustTuning.visual_motion_model = 'ramp' with eso_form = "
                             f"{self.options.eso_form!r}: the ramp ESO has the 'current' "
                             f"form only")
        self.visual_esos = None
        self.gate_eso = None
        if self.sampled and self.visual_ramp:
            delay_s = visual_delay_frames(self, "visual") * Ts
            self.visual_esos = tuple(DiscreteRampESO(rho, Ts, delay_s)
                                     for rho in self.visual_bandwidth)
        elif self.sampled and self.has_visual_observer:
            self.visual_esos = tuple(DiscreteESO(rho, Ts, self.options.eso_form)
                                     for rho in self.visual_bandwidth)
        if self.sampled and self.has_gate_predictor:
            self.gate_eso = DiscreteESO(self.options.gate.predictor_bandwidth, Ts, "current")
        lim = self.options.voltage_limit
        #: ϖ_d cap of the command limits [rad/s] (inf without them or without a limit).
        self.wheel_speed_limit = np.inf
        if self.modifications["command_limits"] and lim is not None:
            R, K1, K2 = params.motor.diagonals
            self.wheel_speed_limit = float(rob.speed_margin * np.min(K2 * lim / K1))
        #: The torque-loop observers' coordinates, resolved (``"error"``: eqs. 25, 34 on
        #: e2, e3; ``"plant"``: on ϖ, τ; :mod:`~ibvt_ctrl.laws.parts.observers`).
        self.observer_coordinates = self.options.observer_coordinates or "error"
        if self.options.observer_coordinates == "plant":
            self._refuse_observer_option(name, "observer_coordinates", "plant")
        #: The torque-loop ESOs' structure, resolved (``"cascade"``: two levels,
        #: :mod:`~ibvt_ctrl.laws.parts.observers`).
        self.observer_structure = self.options.observer_structure or "single"
        self.cascade = self.has_disturbance_observers and self.observer_structure == "cascade"
        #: The cascade's poles (ρa, ρb) [rad/s] (None without it) and its second levels
        #: (robot, motor; the first levels are observer1, observer2).
        self.cascade_bandwidth = None
        self.observer1b = self.observer2b = None
        if self.options.observer_structure == "cascade":
            self._refuse_observer_option(name, "observer_structure", "cascade")
        if self.options.cascade_bandwidth is not None and not self.cascade:
            raise ValueError(f"ControllerOptions.cascade_bandwidth = "
                             f"{self.options.cascade_bandwidth!r} is the cascade ESO's; set "
                             f"observer_structure = 'cascade' (it is "
                             f"{self.observer_structure!r})")
        if self.cascade:
            self.cascade_bandwidth = (self.options.cascade_bandwidth
                                      or camera_rule.CASCADE_BANDWIDTH)
            self.observer1b = DiscreteESO(self.cascade_bandwidth[1], Ts, "current")
            self.observer2b = DiscreteESO(self.cascade_bandwidth[1], Ts, "current")
        if self.sampled and self.has_disturbance_observers:
            if self.has_kalman_observers:
                r_w, r_tau = self.options.kalman.do_noise
                self.observer1 = KalmanDisturbanceObserver(g.rho1, r_w, Ts)
                self.observer2 = KalmanDisturbanceObserver(g.rho2, r_tau, Ts)
            else:                           # (the cascade's first levels at its ρa)
                rho1, rho2 = ((self.cascade_bandwidth[0],) * 2 if self.cascade
                              else (g.rho1, g.rho2))
                self.observer1 = DiscreteESO(rho1, Ts, self.options.eso_form)
                self.observer2 = DiscreteESO(rho2, Ts, self.options.eso_form)
        if kind.visual_estimator is not None and (kind.visual_kalman
                                                  or self.has_visual_observer):
            raise ValueError(f"controller {name!r} names the visual estimator "
                             f"{kind.visual_estimator!r}; it cannot also have the Kalman VSE "
                             f"or the visual observer (visual_observer=False)")
        #: The visual estimator (:mod:`~ibvt_ctrl.laws.parts`): the Kalman VSE, robust-eso's
        #: visual ESO, one the controller kind names, or none.
        self.visual = visual_estimator(
            "kalman-vse" if self.has_visual_kalman else
            "visual-eso" if self.has_visual_observer else kind.visual_estimator or "none")
        subparts = {part for part, on in (
            ("bound_estimator", self.has_bound_estimator),
            ("reference_trajectory", self.has_reference),
            ("visual_observer", self.has_visual_observer),
            ("visual_ramp", self.visual_ramp),
            ("measurement_gate", self.gated),
            ("gate_predictor", self.has_gate_predictor),
            ("latency_compensation", self.latency_frames > 0),
            ("disturbance_observers", self.has_disturbance_observers),
            ("visual_kalman", self.has_visual_kalman),
            ("kalman_observers", self.has_kalman_observers),
            ("cascade_observers", self.cascade),
            ("command_filter", self.command_filtered),
            ("command_memories", not (self.command_filtered or self.analytic))) if on}
        if self.visual.needs is not None:
            subparts.add(self.visual.needs)
        self.layout = ControllerLayout(subparts, vse_dim(self.kalman.model),
                                       self.latency_frames)
        self.state_names = self.layout.state_names
        self.output_names = CONTROLLER_OUTPUTS + tuple(self.visual.outputs)
        self._cache_key = None
        self._cache_val = None
        self._vectors = None
        self._constants = None

    def _refuse_observer_option(self, name: str, option: str, value: str) -> None:
        """Raise ``ValueError`` when this controller's torque-loop observers cannot take
        ``ControllerOptions.<option> = value`` (``"plant"`` coordinates, the ``"cascade"``
        structure): the sampled current-form ESOs only (the plant coordinates the Kalman
        observers too), the cascade in error coordinates."""
        cascade = value == "cascade"
        why = None
        if not self.has_disturbance_observers:
            why = f"controller {name!r} has no torque-loop observers"
        elif not self.sampled:
            why = "it needs the sampled observers (give a period)"
        elif cascade and self.has_kalman_observers:
            why = "it is a structure of ESOs, not of the Kalman disturbance observers"
        elif not self.has_kalman_observers and self.options.eso_form != "current":
            why = (f"eso_form = {self.options.eso_form!r}: the cascade's levels are "
                   f"current-form ESOs; use 'current'" if cascade else
                   f"eso_form = {self.options.eso_form!r} predicts from e2, e3; use 'current'")
        elif cascade and self.observer_coordinates == "plant":
            why = "it runs in error coordinates (observer_coordinates = 'error')"
        if why:
            raise ValueError(f"ControllerOptions.{option} = {value!r}: {why}")

    @property
    def delta_bound(self):
        """The true bound δ [m/s] of the diagnostic V (eq. 42), or None; fixed at
        construction (the kernel vectors are built from it once)."""
        return self._delta_bound

    # ----------------------------------------------------------------- helpers
    @staticmethod
    def _unpack(meas):
        meas = np.asarray(meas, dtype=float)
        if meas.shape[-1] != len(CONTROLLER_INPUTS):
            raise ValueError(f"controller measurement has {meas.shape[-1]} entries; expected "
                             f"{len(CONTROLLER_INPUTS)}: {CONTROLLER_INPUTS}")
        return (meas[..., 0:2], meas[..., 2], meas[..., 3:5], meas[..., 5:7], meas[..., 7:9])

    def derivative_gain(self, elapsed: float | None = None) -> float:
        """Gain on ``(command - memory)`` giving the derivative estimate: 1/T_f (command
        filter) or 1/Δt (backward difference; ``elapsed`` [s], default the period)."""
        if self.derivative_estimate == "filter":
            return 1.0 / self.filter_tc
        if self.command_filtered or self.analytic:    # (the filters, the model give them)
            return 0.0
        return 1.0 / (self.options.period if elapsed is None else elapsed)

    def memory_keep(self, dt: float) -> float:
        """``exp(-Δt/T_f)`` of the command filter over ``dt`` [s] (0 for the backward
        difference, whose memory is the last command)."""
        if self.derivative_estimate == "filter":
            return float(np.exp(-dt / self.filter_tc))
        return 0.0

    # ----------------------------------------------------------------- evaluation
    def evaluate(self, state, meas, *, elapsed: float | None = None,
                 image: bool = True) -> LawTerms:
        """All terms of the law at one instant (:func:`~ibvt_ctrl.laws.parts.law.law_terms`),
        from the controller state and the measurement vector (``CONTROLLER_INPUTS``); a
        sampled controller's observers corrected with this frame's measurement.

        Parameters
        ----------
        elapsed : float, optional
            Time since the previous frame [s] (backward differences); default the period.
        image : bool
            False: this frame has no usable image (the Kalman VSE predicts only).

        Raises
        ------
        SingularInteractionError, DivergenceError
            The image point the law uses has y <= 0 or is not finite.
        numpy.linalg.LinAlgError
            J is singular (det J = 0).
        """
        p, g = self.params, self.params.gains
        blocks = self.layout.split(state)
        zeros = np.zeros(np.shape(state)[:-1] + (2,))
        delta = blocks.get("delta_hat", zeros)
        s, Z, w, tau, sd = self._unpack(meas)
        cam = p.camera
        vis = self.visual.evaluate(self, blocks, s, Z, image)
        s, Z = vis.s, vis.Z
        theta_hat = (0.0, 0.0)
        mode = COMPENSATION_SGN if self.has_bound_estimator else COMPENSATION_NONE
        if vis.theta_hat is not None:
            theta_hat, mode = vis.theta_hat, COMPENSATION_THETA
        eta, eta_on = (vis.eta, True) if vis.eta is not None else ((0.0, 0.0), False)
        observers = self.has_disturbance_observers
        x1 = blocks.get("x1_hat", zeros)
        x2 = blocks.get("eps_hat", zeros)
        z1 = blocks.get("z1_hat", zeros)
        z2 = blocks.get("d_hat", zeros)
        none3 = ((0.0, 0.0),) * 3
        cov1 = cov2 = none3
        if self.has_kalman_observers:
            c = blocks["do_cov"]
            cov1 = tuple(components(c[..., 2 * k:2 * k + 2]) for k in range(3))
            cov2 = tuple(components(c[..., 2 * k:2 * k + 2]) for k in range(3, 6))
        if self.cascade:                    # the second levels' (x̂1b, x̂2b), the third slot free
            c = blocks["cascade"]
            cov1 = (components(c[..., 0:2]), components(c[..., 2:4]), (0.0, 0.0))
            cov2 = (components(c[..., 4:6]), components(c[..., 6:8]), (0.0, 0.0))
        k = self._law_constants()
        gains1, correction, gains2 = k["observers"]
        sr, sr_dot = components(sd), (zeros[..., 0], zeros[..., 1])
        if self.has_reference:
            sr = components(blocks["s_ref"])
            rob = self.options.robust
            sr_dot = reference_velocity(sr, components(sd), rob.reference_gain,
                                        cam.from_px(rob.reference_speed_px))
        with np.errstate(divide="ignore", invalid="ignore"):
            r = law_terms(
                components(s), Z, components(w), components(tau), sr, sr_dot,
                components(delta), theta_hat, eta, eta_on, components(x1), components(x2),
                components(z1), components(z2), cov1, cov2,
                components(blocks.get("w_mem", zeros)), components(blocks.get("tau_mem", zeros)),
                self.derivative_gain(elapsed), command_filter.law_argument(self, blocks, zeros),
                analytic.law_argument(self, components(sd)), mode, observers, correction,
                observers and self.observer_coordinates == "plant", cam.focal_length,
                g.sgn_boundary_layer, *k["law"], gains1, gains2, *k["limits"])
        (e1, Phi, J, w_d, w_d_dot, e2, x1, x2, cov1, tau_d, tau_d_dot, e3, z1, z2, cov2, u_cmd,
         u, known1, known2) = r
        det = J[0] * J[3] - J[1] * J[2]
        if np.any(det == 0.0):
            raise np.linalg.LinAlgError("Singular matrix")   # numpy's words, as solve() said
        kalman = self.has_kalman_observers
        return LawTerms(
            stack(*e1), _matrix(stack(*Phi)), _matrix(stack(*J)), stack(*w_d), stack(*w_d_dot),
            stack(*e2), stack(*x2), stack(*x1), stack(*tau_d), stack(*tau_d_dot), stack(*e3),
            stack(*z2), stack(*z1), stack(*u_cmd), stack(*u), stack(*known1), stack(*known2),
            cov1=tuple(stack(*c) for c in cov1) if kalman else None,
            cov2=tuple(stack(*c) for c in cov2) if kalman else None,
            s_ref_dot=stack(*np.broadcast_arrays(*sr_dot)) if self.has_reference else None,
            image_error=np.asarray(s, dtype=float) - np.asarray(sd, dtype=float), **vis.extras)

    def _law_constants(self) -> dict:
        """The arguments of :func:`~ibvt_ctrl.laws.parts.law.law_terms` that do not change
        from one call to the next, built once (:func:`~ibvt_ctrl.laws.parts.law.
        law_constants`)."""
        if self._constants is None:
            self._constants = law_constants(self)
        return self._constants

    def evaluate_cached(self, state, meas) -> LawTerms:
        """:meth:`evaluate` with a one-entry cache (python-control evaluates a block's
        output several times per right-hand side at the same point)."""
        key = (np.asarray(state, dtype=float).tobytes(), np.asarray(meas, dtype=float).tobytes())
        if key != self._cache_key:
            self._cache_val = self.evaluate(state, meas)
            self._cache_key = key
        return self._cache_val

    def initial_state(self, meas) -> np.ndarray:
        """Controller state at t = 0: δ̂ = 0, the ESOs at the measured errors with zero
        disturbance estimates, derivative memories at the first commands (zero ϖ̇_d, τ̇_d);
        the Kalman VSE at the first measurement with θ̂ = 0, the Kalman disturbance
        observers at their steady-state covariance."""
        meas = np.asarray(meas, dtype=float)
        batch = meas.shape[:-1]
        fixed = {}
        for part in parts():
            if part.initial is not None:
                fixed.update(part.initial(self, meas))
        if self.visual.initial is not None:
            fixed.update(self.visual.initial(self, meas))
        join = self.layout.join
        state = join(fixed, batch)
        # Two passes: the first finds ϖ_d (independent of the memories), the second τ_d.
        t1 = self.evaluate(state, meas)
        obs = self.has_disturbance_observers
        first = "w_c" if self.command_filtered else "w_mem"     # the filters at α1, α2
        second = "tau_c" if self.command_filtered else "tau_mem"
        if not obs:
            def at(t, second_pass):
                return {}
        elif self.observer_coordinates == "plant":          # at the measured ϖ, τ
            _, _, w, tau, _ = self._unpack(meas)

            def at(t, second_pass):
                return {"x1_hat": w, "z1_hat": tau}
        else:                                               # at the measured e2, e3
            cascade = self.cascade

            def at(t, second_pass):
                out = {"x1_hat": t.e2, "z1_hat": t.e3 if second_pass else None}
                if cascade:                                 # (both levels at them)
                    zero = np.zeros_like(t.e2)
                    out["cascade"] = np.concatenate(
                        [t.e2, zero, t.e3 if second_pass else zero, zero], axis=-1)
                return out
        if self.analytic:                   # (no memories: the derivatives are the model's)
            state = join(dict(fixed, **at(t1, False)), batch)
            t2 = self.evaluate(state, meas)
            return join(dict(fixed, **at(t2, True)), batch)
        state = join(dict(fixed, **at(t1, False), **{first: t1.w_d}), batch)
        t2 = self.evaluate(state, meas)
        return join(dict(fixed, **at(t2, True), **{first: t2.w_d, second: t2.tau_d}), batch)

    # ----------------------------------------------------------------- time update
    def derivative(self, state, meas, terms: LawTerms | None = None) -> np.ndarray:
        """Continuous-time state derivative (eqs. 19, 25, 34 and the command filters)."""
        if self.sampled:
            raise ValueError(f"{self.name} is sampled (period {self.options.period} s); "
                             f"use step")
        t = self.evaluate(state, meas) if terms is None else terms
        blocks = self.layout.split(state)
        rates = {}
        for part in parts():                # each part's rates (eqs. 19, 25, 34, filters)
            if part.rates is not None:
                rates.update(part.rates(self, t, blocks, meas))
        if self.visual.rates is not None:
            rates.update(self.visual.rates(self, t, blocks, meas))
        return self.layout.join(rates)

    def kernel_vectors(self):
        """The controller as the flat vectors of the step kernel: integer flags and block
        offsets (:func:`~ibvt_ctrl.laws.parts.base.flag_names`) and floats
        (:func:`~ibvt_ctrl.laws.parts.base.vector_rows`), each part filling its own rows
        (``Part.configure``; the visual estimator's only for its controllers). Read-only,
        built once.

        Raises
        ------
        ValueError
            The controller is continuous (the step is a sampled controller's).
        """
        if not self.sampled:
            raise ValueError(f"controller {self.name!r} is continuous; the step kernel runs "
                             f"a sampled controller (ControllerOptions(period=...))")
        if self._vectors is not None:
            return self._vectors
        names = flag_names()
        flag = {name: 0 for name in names}
        offsets, sizes = vector_offsets(), dict(r for p in parts() for r in p.vector)
        v = np.zeros(vector_size())

        def put(name, value):
            a = np.ravel(np.asarray(value, dtype=float))
            v[offsets[name]:offsets[name] + sizes[name]] = (
                np.broadcast_to(a, (sizes[name],)) if a.size == 1 else a)

        for part in parts():                # each part's flags and numbers
            if part.configure is not None:
                part.configure(self, flag, put)
        flag["work_size"] = 1
        if self.visual.configure is not None:   # the visual estimator's, for its controllers
            self.visual.configure(self, flag, put)
        flag["visual_estimator"] = self.visual.index
        for name in names:                  # the offsets of the blocks (-1: absent)
            if name.startswith("at_"):
                flag[name] = self.layout.offset(name[3:])
        flags = np.array([int(flag[n]) for n in names], dtype=np.int64)
        assert flags[F_VISUAL_ESTIMATOR] == self.visual.index and flags[F_WORK_SIZE] >= 1
        flags.setflags(write=False)
        v.setflags(write=False)
        self._vectors = (flags, v)
        return self._vectors

    def step(self, state, meas, *, elapsed: float | None = None, dt: float | None = None,
             image: bool = True, last: bool = False):
        """One frame of the sampled controller (:func:`~ibvt_ctrl.laws.step.controller_step`,
        run as Python): the outputs at this frame and the state at the next.

        Parameters
        ----------
        state : array_like (n_c,)
        meas : array_like (9,)
            ``CONTROLLER_INPUTS``.
        elapsed, dt : float, optional
            Time since the previous frame and to the next one [s] (default: the period).
        image : bool
            This frame has a usable image.
        last : bool
            No state update (the state is returned unchanged).

        Returns
        -------
        outputs : ndarray (len(output_names),)
        next_state : ndarray (n_c,)

        Raises
        ------
        SimulationError, numpy.linalg.LinAlgError
            What :meth:`evaluate` raises for this frame, or a
            :class:`~ibvt_ctrl.errors.DivergenceError` for a state that is not finite.
        """
        flags, cv = self.kernel_vectors()
        Ts = self.options.period
        xc = np.array(state, dtype=float)
        meas = np.asarray(meas, dtype=float)
        if xc.shape != (self.layout.size,) or meas.shape != (len(CONTROLLER_INPUTS),):
            raise ValueError(f"step takes one run: state ({self.layout.size},) and "
                             f"measurement ({len(CONTROLLER_INPUTS)},); got {xc.shape} and "
                             f"{meas.shape}")
        dt = Ts if dt is None else float(dt)
        if not self.has_visual_kalman:     # (the VSE's estimate is checked by the kernel)
            check_image_point(meas[0:2], self.params.camera)
        out = np.empty(len(self.output_names))
        with np.errstate(all="ignore"):
            code = controller_step(xc, meas[0:2], meas[2], meas[3:5], meas[5:7], meas[7:9],
                                   bool(image), Ts if elapsed is None else float(elapsed), dt,
                                   self.memory_keep(dt), bool(last), flags, cv, out,
                                   *step_work_arrays(flags))
        if code != 0:
            raise step_failure(self, int(code), state, meas, image)
        return out, xc

    # ----------------------------------------------------------------- outputs
    def outputs(self, state, terms: LawTerms) -> np.ndarray:
        """The output vector of :attr:`output_names`.

        ``d_hat`` is the estimate of d in N·m/s: the ESO state ẑ2 times κ for a sampled
        controller with the motor-ZOH compensation (κ = 1 otherwise).
        """
        zeros = np.zeros(np.shape(state)[:-1] + (2,))
        delta = self.layout.split(state).get("delta_hat", zeros)
        cam = self.params.camera
        e1_px = cam.to_px(terms.e1 if terms.image_error is None else terms.image_error)
        dt = (None if self.delta_bound is None or not self.has_bound_estimator
              else self.delta_bound - delta)
        V = lyapunov(terms.e1, terms.e2, terms.e3, dt, self.W)
        d_hat = self.rate_gain * terms.d_hat
        parts = [terms.u, e1_px, terms.e2, terms.e3, delta, terms.eps_hat, d_hat,
                 V[..., None], terms.u_cmd]
        if self.visual.output_values is not None:
            parts += self.visual.output_values(self, terms)
        return np.concatenate(parts, axis=-1)

    def measurement_is_valid(self, meas) -> bool:
        """False for a measurement the law cannot use (y <= 0 or non-finite)."""
        meas = np.asarray(meas, dtype=float)
        return bool(np.all(np.isfinite(meas)) and np.all(meas[..., 1] > 0.0)
                    and np.all(meas[..., 2] > 0.0))


def step_failure(core: ControllerCore, code: int, state, meas, image: bool = True):
    """The exception for a step that returned status ``code``
    (:data:`~ibvt_ctrl.laws.step.STEP_STATUS`) on ``state`` and ``meas``: what the numpy
    evaluation raises there (a :class:`~ibvt_ctrl.errors.SimulationError`, or numpy's
    ``LinAlgError`` for a singular J), or a :class:`~ibvt_ctrl.errors.DivergenceError`."""
    from ..errors import DivergenceError

    state = np.asarray(state, dtype=float)
    if code == 4:
        col = int(np.argmin(np.isfinite(state)))
        return DivergenceError("controller state is not finite", state=state,
                               signal=core.state_names[col])
    try:
        core.evaluate(state, meas, image=image)
    except Exception as exc:   # noqa: BLE001 - the numpy evaluation's own exception
        return exc
    from .step import STEP_STATUS

    return DivergenceError(STEP_STATUS.get(code, f"status {code}"), state=state)
