"""The controllers of §III–IV as one evaluation, in continuous or sampled time.

:class:`ControllerCore` strings the steps of :mod:`.backstepping` together with the bound
estimator (eq. 19), the two ESOs (eqs. 25, 34) and the derivative estimates of ϖ_d and τ_d.
The python-control blocks, the sampled engine and (later) the batch engine all call it, so
each equation lives in one place.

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

Derivatives ϖ̇_d, τ̇_d (not specified by the paper; DESIGN.md §3), ``derivative=``:

``"filter"``
    first-order command filter ``ṁ = (c - m)/T_f``, derivative ``(c - m)/T_f``
    (continuous; sampled: its ZOH-exact discretization).
``"backward"``
    backward difference ``(c[k] - c[k-1])/Ts`` (sampled controller only).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..params import Parameters
from ..kernels import components, kernel, matrix_components, stack
from .backstepping import (bound_rate, lyapunov, motor_zoh_rate_gain, observer_known_terms,
                           virtual_torque, virtual_wheel_speed, voltage_law, _pair, _scalar)
from .eso import ESO_FORMS, DiscreteESO, eso_rhs
from .kalman import (KalmanDisturbanceObserver, KalmanVSEParams, vse_dim, vse_initial,
                     vse_predict, vse_update)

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



@kernel
def command_rate(command, memory, gain):
    """Estimate of ϖ̇_d or τ̇_d, ``(c - m)·gain`` (a kernel, elementwise): the command
    filter ``ṁ = (c - m)/T_f`` (gain 1/T_f) or the backward difference (memory: the last
    command, gain 1/Δt)."""
    return (command - memory) * gain


@kernel
def next_command_memory(command, memory, keep, filtered):
    """The memory at the next frame (a kernel, elementwise): the command filter held
    over the interval, ``keep·m + (1 - keep)·c`` with ``keep = exp(-Δt/T_f)`` (ZOH-exact),
    or (backward difference) the command itself."""
    if filtered:
        return keep * memory + (1.0 - keep) * command
    return command


@kernel
def saturate(u, limit):
    """The symmetric voltage limit, ``min(max(u, -limit), limit)`` (a kernel, elementwise)."""
    return np.minimum(np.maximum(u, -limit), limit)


@kernel
def bound_estimate_step(delta_hat, rate, dt):
    """δ̂ at the next frame, ``δ̂ + Δt·δ̂̇`` (eq. 19 by forward Euler; a kernel)."""
    return delta_hat + dt * rate


@dataclass(frozen=True)
class ControllerKind:
    """What a controller is made of.

    Attributes
    ----------
    bound_estimator : bool
        δ̂ of eq. 19 and the sgn·δ̂ term of eq. 18.
    disturbance_observers : bool
        Estimates of ε and d (ESOs 25, 34 or Kalman observers) and the σ damping terms.
    visual_kalman : bool
        The Kalman visual state estimator of ŝ, θ̂ and the −Φθ̂ feed-forward.
    """

    bound_estimator: bool
    disturbance_observers: bool
    visual_kalman: bool


#: name -> what the controller is made of.
CONTROLLERS = {
    "adaptive-eso": ControllerKind(True, True, False),
    "backstepping": ControllerKind(False, False, False),
    "kalman-vse": ControllerKind(False, True, True),
}
DERIVATIVES = ("filter", "backward")

CONTROLLER_INPUTS = ("x", "y", "Z", "w1", "w2", "tau1", "tau2", "x_d", "y_d")
CONTROLLER_OUTPUTS = ("u1", "u2", "e1_x_px", "e1_y_px", "e2_1", "e2_2", "e3_1", "e3_2",
                      "delta_hat1", "delta_hat2", "eps_hat1", "eps_hat2", "d_hat1", "d_hat2",
                      "V", "u_cmd1", "u_cmd2")
#: Extra outputs of ``"kalman-vse"``: θ̂ [m/s] and the filtered image point ŝ [px].
VSE_OUTPUTS = ("theta_hat1", "theta_hat2", "x_hat_px", "y_hat_px")


@dataclass(frozen=True)
class ControllerOptions:
    """How a controller is realised (the gains are in :class:`~ibvt_ctrl.params.GainParams`).

    Parameters
    ----------
    period : float or None
        Sample period of a sampled controller [s]; None for continuous time.
    derivative : {"filter", "backward"} or None
        Estimate of ϖ̇_d and τ̇_d. None: ``"filter"`` in continuous time, ``"backward"``
        for a sampled controller (DESIGN.md §3); ``"backward"`` needs a period.
    eso_form : {"current", "zoh", "euler"}
        Discretization of the ESOs of a sampled controller (:mod:`.eso`).
    voltage_limit : float or None
        Symmetric motor voltage limit [V]; None (the paper) for none. The motor ESO is told
        the applied voltage, so saturation is not mistaken for a disturbance.
    motor_zoh_compensation : bool
        Sampled controller only: scale the torque-rate command by
        κ = RTs/(1 - exp(-RTs)) (:func:`~ibvt_ctrl.laws.backstepping.motor_zoh_rate_gain`)
        so that the held voltage yields the intended torque increment although the
        motor's electrical pole (R = 135 /s) is faster than a 100 Hz sampling. κ → 1 as
        Ts → 0, so this is eq. 41 discretized for a held voltage rather than a new law;
        without it the paper's design diverges at 10 ms (``ibvt-ctrl report paper``).
        Default on; no effect in continuous time.
    kalman : KalmanVSEParams
        Tuning of the ``"kalman-vse"`` controller's filters (ignored by the others).
    """

    period: float | None = None
    derivative: str | None = None
    eso_form: str = "current"
    voltage_limit: float | None = None
    motor_zoh_compensation: bool = True
    kalman: KalmanVSEParams = field(default_factory=KalmanVSEParams)

    def __post_init__(self):
        o = "ControllerOptions"
        if self.period is not None:
            v = float(self.period)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{o}.period = {self.period!r} must be None or finite and > 0 [s]")
            object.__setattr__(self, "period", v)
        if self.derivative is not None and self.derivative not in DERIVATIVES:
            raise ValueError(f"{o}.derivative = {self.derivative!r} must be one of {DERIVATIVES}")
        if self.eso_form not in ESO_FORMS:
            raise ValueError(f"{o}.eso_form = {self.eso_form!r} must be one of {ESO_FORMS}")
        if self.voltage_limit is not None:
            v = float(self.voltage_limit)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{o}.voltage_limit = {self.voltage_limit!r} must be None or "
                                 f"finite and > 0 [V]")
            object.__setattr__(self, "voltage_limit", v)
        if not isinstance(self.kalman, KalmanVSEParams):
            raise ValueError(f"{o}.kalman = {self.kalman!r} must be a KalmanVSEParams")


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


class ControllerCore:
    """One controller: its states, its evaluation, and its continuous or sampled update.

    Parameters
    ----------
    name : {"adaptive-eso", "backstepping", "kalman-vse"}
    params : Parameters
        The controller's model of the plant and its gains.
    options : ControllerOptions
    delta_bound : array_like (2,), optional
        The true bound δ (only for the diagnostic V of eq. 42; the law never uses it).

    Notes
    -----
    State vectors (``state_names``): ``adaptive-eso`` has δ̂ (2), the ESO of eq. 25
    (x̂1, x̂2 = ε̂), the ESO of eq. 34 (ẑ1, ẑ2 = d̂), and the memories of the two
    derivative estimates; ``backstepping`` has only the memories; ``kalman-vse`` has the
    VSE prior (n = 4 or 6) and its covariance (n²), the two observers (and, for Kalman
    disturbance observers, their covariances p11, p12, p22 per channel), and the
    memories. Measurements are the vector of ``CONTROLLER_INPUTS`` with a leading batch
    axis allowed (not for ``kalman-vse``, whose filter is filterpy's, one run at a time).

    A sampled controller normally steps by its period; :meth:`evaluate` and
    :meth:`next_state` take the actual frame interval (``elapsed``, ``dt``) for cameras
    with jittered frame times, and ``image=False`` for a frame without a usable image
    (dropped or occluded): the Kalman VSE then predicts only, and the other controllers
    use the measurement they are given (the sampled engine holds the last image).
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
        self.kind = kind
        self.bound = kind.bound_estimator
        self.adaptive = kind.disturbance_observers     # ESOs and σ terms
        self.vse = kind.visual_kalman
        Ts = self.options.period
        self.sampled = Ts is not None
        if self.vse and not self.sampled:
            raise ValueError(f"controller = {name!r} is a discrete Kalman filter at the camera "
                             f"period: give ControllerOptions(period=...) (e.g. 0.01 s) and "
                             f"use engine='sampled'")
        self.derivative_estimate = self.options.derivative or (
            "filter" if not self.sampled else "backward")
        if self.derivative_estimate == "backward" and not self.sampled:
            raise ValueError("derivative = 'backward' needs a sampled controller "
                             "(options.period = None is continuous); use 'filter'")
        self.delta_bound = None if delta_bound is None else np.asarray(delta_bound, dtype=float)
        g = params.gains
        self._W = g.matrix("W")
        self._W_inv = np.linalg.inv(self._W)
        self._tc = g.derivative_filter_tc
        self._rate_gain = (motor_zoh_rate_gain(params.motor, Ts)
                           if self.sampled and self.options.motor_zoh_compensation else 1.0)
        self._kdo = self.vse and self.options.kalman.disturbance_observer == "kalman"
        if self.sampled and self.adaptive:
            if self._kdo:
                r_w, r_tau = self.options.kalman.do_noise
                self._eso1 = KalmanDisturbanceObserver(g.rho1, r_w, Ts)
                self._eso2 = KalmanDisturbanceObserver(g.rho2, r_tau, Ts)
            else:
                self._eso1 = DiscreteESO(g.rho1, Ts, self.options.eso_form)
                self._eso2 = DiscreteESO(g.rho2, Ts, self.options.eso_form)
        names = []
        if self.bound:
            names += ["delta_hat1", "delta_hat2"]
        if self.vse:
            self._n_vse = vse_dim(self.options.kalman.model)
            labels = ["x", "y", "theta1", "theta2", "theta_dot1", "theta_dot2"][:self._n_vse]
            names += [f"vse_{a}" for a in labels]
            names += [f"vse_P{i}{j}" for i in range(self._n_vse) for j in range(self._n_vse)]
        if self.adaptive:
            names += ["x1_hat1", "x1_hat2", "eps_hat1", "eps_hat2",
                      "z1_hat1", "z1_hat2", "d_hat1", "d_hat2"]
        if self._kdo:
            names += [f"{o}_{c}{k}" for o in ("eso1", "eso2") for c in ("p11", "p12", "p22")
                      for k in (1, 2)]
        names += ["w_mem1", "w_mem2", "tau_mem1", "tau_mem2"]
        self.state_names = tuple(names)
        self.output_names = CONTROLLER_OUTPUTS + (VSE_OUTPUTS if self.vse else ())
        self._cache_key = None
        self._cache_val = None

    # ----------------------------------------------------------------- state layout
    def _split(self, state):
        """``(delta, x1, x2, z1, z2, w_mem, tau_mem)`` and a dict of the extras
        (``vse_x``, ``vse_P``, ``cov1``, ``cov2``)."""
        state = np.asarray(state, dtype=float)
        if state.shape[-1] != len(self.state_names):
            raise ValueError(f"controller state has {state.shape[-1]} entries; "
                             f"{self.name} has {len(self.state_names)}: {self.state_names}")
        zeros = np.zeros(state.shape[:-1] + (2,))
        i = 0
        delta = zeros
        if self.bound:
            delta, i = state[..., 0:2], 2
        extras = {}
        if self.vse:
            n = self._n_vse
            extras["vse_x"] = state[..., i:i + n]
            extras["vse_P"] = state[..., i + n:i + n + n * n].reshape(state.shape[:-1] + (n, n))
            i += n + n * n
        x1 = x2 = z1 = z2 = zeros
        if self.adaptive:
            x1, x2, z1, z2 = (state[..., i:i + 2], state[..., i + 2:i + 4],
                              state[..., i + 4:i + 6], state[..., i + 6:i + 8])
            i += 8
        if self._kdo:
            c = [state[..., i + 2 * k:i + 2 * k + 2] for k in range(6)]
            extras["cov1"], extras["cov2"] = tuple(c[0:3]), tuple(c[3:6])
            i += 12
        return (delta, x1, x2, z1, z2, state[..., i:i + 2], state[..., i + 2:i + 4]), extras

    def _join(self, delta, x1, x2, z1, z2, w_mem, tau_mem, vse_x=None, vse_P=None,
              cov1=None, cov2=None):
        parts = [delta] if self.bound else []
        if self.vse:
            parts += [vse_x, np.reshape(vse_P, np.shape(vse_P)[:-2] + (-1,))]
        if self.adaptive:
            parts += [x1, x2, z1, z2]
        if self._kdo:
            parts += list(cov1) + list(cov2)
        return np.concatenate(parts + [w_mem, tau_mem], axis=-1)

    @staticmethod
    def _unpack(meas):
        meas = np.asarray(meas, dtype=float)
        if meas.shape[-1] != len(CONTROLLER_INPUTS):
            raise ValueError(f"controller measurement has {meas.shape[-1]} entries; expected "
                             f"{len(CONTROLLER_INPUTS)}: {CONTROLLER_INPUTS}")
        return (meas[..., 0:2], meas[..., 2], meas[..., 3:5], meas[..., 5:7], meas[..., 7:9])

    def _deriv_gain(self, elapsed):
        """Gain on ``(command - memory)`` giving the derivative estimate."""
        if self.derivative_estimate == "filter":
            return 1.0 / self._tc
        return 1.0 / (self.options.period if elapsed is None else elapsed)

    def _memory_keep(self, dt: float) -> float:
        """``exp(-Δt/T_f)`` of the command filter over ``dt`` [s] (0 for the backward
        difference, whose memory is the last command)."""
        if self.derivative_estimate == "filter":
            return np.exp(-dt / self._tc)
        return 0.0

    # ----------------------------------------------------------------- evaluation
    def evaluate(self, state, meas, *, elapsed: float | None = None,
                 image: bool = True) -> LawTerms:
        """All terms of the law at one instant (eqs. 39–41), from the controller state and
        the measurement vector (``CONTROLLER_INPUTS``).

        Parameters
        ----------
        elapsed : float, optional
            Time since the previous frame [s] (backward differences); default the period.
        image : bool
            False: this frame has no usable image (the Kalman VSE predicts only).
        """
        p, g, adaptive = self.params, self.params.gains, self.adaptive
        (delta, x1, x2, z1, z2, w_mem, tau_mem), ex = self._split(state)
        s, Z, w, tau, sd = self._unpack(meas)
        vse_x = vse_P = theta_hat = None
        if self.vse:
            if np.ndim(s) != 1:
                raise ValueError("kalman-vse runs one filter at a time (no batch axis)")
            vp = self.options.kalman
            vse_x, vse_P = vse_update(ex["vse_x"], ex["vse_P"], s if image else None,
                                      p.camera, vp)
            s, Z, theta_hat = vse_x[0:2], None, vse_x[2:4]
        e1, Phi, J, w_d = virtual_wheel_speed(s, sd, delta, p.camera, p.robot, g,
                                              adaptive=self.bound, Z=Z, theta_hat=theta_hat)
        gain = self._deriv_gain(elapsed)
        e2 = w - w_d
        w_d_dot = command_rate(w_d, w_mem, gain)
        cov1 = cov2 = None
        if adaptive and self.sampled:
            if self._kdo:
                x1, x2, cov1 = self._eso1.correct(x1, x2, e2, ex["cov1"])
            else:
                x1, x2 = self._eso1.correct(x1, x2, e2)
        tau_d = virtual_torque(w, e1, J, e2, w_d_dot, x2, p.robot, g, adaptive=adaptive)
        e3 = tau - tau_d
        tau_d_dot = command_rate(tau_d, tau_mem, gain)
        if adaptive and self.sampled:
            if self._kdo:
                z1, z2, cov2 = self._eso2.correct(z1, z2, e3, ex["cov2"])
            else:
                z1, z2 = self._eso2.correct(z1, z2, e3)
        u_cmd = voltage_law(tau, w, e2, e3, tau_d_dot, z2, p.robot, p.motor, g,
                            adaptive=adaptive, rate_gain=self._rate_gain)
        lim = self.options.voltage_limit
        u = u_cmd if lim is None else saturate(u_cmd, lim)
        # Under the motor-ZOH compensation a held voltage moves τ by Ts/κ per unit rate, so
        # the saturation shortfall enters the ESO's model divided by κ (and the ESO's ẑ2
        # estimates d/κ; the law applies κẑ2 = d̂, see outputs()).
        known1, known2 = observer_known_terms(
            components(e1), matrix_components(J), components(e2), components(e3),
            components(x2), components(z2), components(u), components(u_cmd), adaptive,
            _scalar(g.sigma), matrix_components(g.matrix("Gamma2")),
            matrix_components(g.matrix("Gamma3")), matrix_components(p.robot.B_matrix),
            _pair(p.motor.diagonals[2]), _pair(self._rate_gain))
        known1, known2 = stack(*known1), stack(*known2)
        return LawTerms(e1, Phi, J, w_d, w_d_dot, e2, x2, x1, tau_d, tau_d_dot, e3, z2, z1,
                        u_cmd, u, known1, known2, vse_x, vse_P, cov1, cov2)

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
        zeros = np.zeros(batch + (2,))
        ex = {}
        if self.vse:
            ex["vse_x"], ex["vse_P"] = vse_initial(meas[0:2], self.params.camera,
                                                   self.options.kalman)
        if self._kdo:
            ex["cov1"] = self._eso1.initial_covariance(batch + (2,))
            ex["cov2"] = self._eso2.initial_covariance(batch + (2,))
        state = self._join(zeros, zeros, zeros, zeros, zeros, zeros, zeros, **ex)
        # Two passes: the first finds ϖ_d (independent of the memories), the second τ_d.
        t1 = self.evaluate(state, meas)
        state = self._join(zeros, t1.e2, zeros, zeros, zeros, t1.w_d, zeros, **ex)
        t2 = self.evaluate(state, meas)
        return self._join(zeros, t2.e2, zeros, t2.e3, zeros, t2.w_d, t2.tau_d, **ex)

    # ----------------------------------------------------------------- time update
    def derivative(self, state, meas, terms: LawTerms | None = None) -> np.ndarray:
        """Continuous-time state derivative (eqs. 19, 25, 34 and the command filters)."""
        if self.sampled:
            raise ValueError(f"{self.name} is sampled (period {self.options.period} s); "
                             f"use next_state")
        t = self.evaluate(state, meas) if terms is None else terms
        (_, _, _, _, _, w_mem, tau_mem), _ = self._split(state)
        gain = self._deriv_gain(None)
        w_mem_dot = command_rate(t.w_d, w_mem, gain)
        tau_mem_dot = command_rate(t.tau_d, tau_mem, gain)
        if not self.adaptive:
            return self._join(None, None, None, None, None, w_mem_dot, tau_mem_dot)
        g = self.params.gains
        delta_dot = bound_rate(t.Phi, t.e1, self._W_inv)
        x1_dot, x2_dot = eso_rhs(t.x1_hat, t.eps_hat, t.e2, t.known1, g.rho1)
        z1_dot, z2_dot = eso_rhs(t.z1_hat, t.d_hat, t.e3, t.known2, g.rho2)
        return self._join(delta_dot, x1_dot, x2_dot, z1_dot, z2_dot, w_mem_dot, tau_mem_dot)

    def next_state(self, state, meas, terms: LawTerms | None = None, *,
                   dt: float | None = None) -> np.ndarray:
        """Sampled-time state update to the next frame, ``dt`` [s] later (default: the
        period). ``terms`` must come from :meth:`evaluate` at this frame."""
        if not self.sampled:
            raise ValueError(f"{self.name} is continuous; use derivative")
        Ts = self.options.period
        dt = Ts if dt is None else float(dt)
        if terms is None and self.vse:
            raise ValueError("kalman-vse: pass the terms of evaluate() at this frame (it knows "
                             "whether the frame had an image); next_state cannot re-evaluate")
        t = self.evaluate(state, meas) if terms is None else terms
        (delta, _, _, _, _, w_mem, tau_mem), _ = self._split(state)
        filtered, keep = self.derivative_estimate == "filter", self._memory_keep(dt)
        w_mem = next_command_memory(t.w_d, w_mem, keep, filtered)
        tau_mem = next_command_memory(t.tau_d, tau_mem, keep, filtered)
        if not self.adaptive:
            return self._join(None, None, None, None, None, w_mem, tau_mem)
        if self.bound:
            delta = bound_estimate_step(delta, bound_rate(t.Phi, t.e1, self._W_inv), dt)
        ex = {}
        if self.vse:
            w = np.asarray(meas, dtype=float)[3:5]
            ex["vse_x"], ex["vse_P"] = vse_predict(t.vse_x, t.vse_P, w, dt, self.params.camera,
                                                   self.params.robot, self.options.kalman)
        if self._kdo:
            x1, x2, ex["cov1"] = self._eso1.predict(t.x1_hat, t.eps_hat, t.known1, t.cov1, dt)
            z1, z2, ex["cov2"] = self._eso2.predict(t.z1_hat, t.d_hat, t.known2, t.cov2, dt)
        else:
            x1, x2 = self._eso1.predict(t.x1_hat, t.eps_hat, t.e2, t.known1, dt=dt)
            z1, z2 = self._eso2.predict(t.z1_hat, t.d_hat, t.e3, t.known2, dt=dt)
        return self._join(delta, x1, x2, z1, z2, w_mem, tau_mem, **ex)

    # ----------------------------------------------------------------- outputs
    def outputs(self, state, terms: LawTerms) -> np.ndarray:
        """The output vector of :attr:`output_names`.

        ``d_hat`` is the estimate of d in N·m/s: the ESO state ẑ2 times κ for a sampled
        controller with the motor-ZOH compensation (κ = 1 otherwise).
        """
        delta = self._split(state)[0][0]
        cam = self.params.camera
        e1_px = cam.to_px(terms.e1)
        dt = None if self.delta_bound is None or not self.bound else self.delta_bound - delta
        V = lyapunov(terms.e1, terms.e2, terms.e3, dt, self._W)
        d_hat = self._rate_gain * terms.d_hat
        parts = [terms.u, e1_px, terms.e2, terms.e3, delta, terms.eps_hat, d_hat,
                 V[..., None], terms.u_cmd]
        if self.vse:
            parts += [terms.vse_x[2:4], cam.to_px(terms.vse_x[0:2])]
        return np.concatenate(parts, axis=-1)

    def measurement_is_valid(self, meas) -> bool:
        """False for a measurement the law cannot use (y <= 0 or non-finite)."""
        meas = np.asarray(meas, dtype=float)
        return bool(np.all(np.isfinite(meas)) and np.all(meas[..., 1] > 0.0)
                    and np.all(meas[..., 2] > 0.0))
