"""Linear extended state observers (eqs. 24–25, 33–34) and their discrete forms.

The paper's ESOs act on the error coordinates: for ``ẋ1 = F + x2``, ``ẋ2 = h(t)`` with
measured ``x1 = y`` and known ``F``,

    x̂1̇ = F + x̂2 - 2ρ(x̂1 - y),   x̂2̇ = -ρ²(x̂1 - y)                     (eqs. 25, 34)

whose estimation error has the double pole ``-ρ``. Per channel, with leading batch axes.

Discrete forms at period ``Ts`` (for the sampled controller), selected by name:

``"current"``
    Predictor–corrector (current-estimator) form: correct the prior with the measurement
    of the same sample, use the corrected estimate in the control, then predict. Gains
    ``l1 = 1 - p²``, ``l2 = (1 - p)²`` with ``p = exp(-ρTs)`` put both error poles at
    ``p``, the exact image of ``-ρ``; stable for every ``Ts``.
``"zoh"``
    ZOH-exact discretization of the continuous observer (25) with ``F`` and ``y`` held:
    a predictor, so the control uses an estimate one sample old.
``"euler"``
    Forward Euler of (25), for comparison only: its poles ``1 - ρTs`` (double) leave the
    unit circle for ``ρTs > 2``.

The *ramp* ESO (a generalized ESO, not in the paper) adds the disturbance's rate as a third
state: ``ẋ1 = F + x2``, ``ẋ2 = x3``, ``ẋ3 = 0``,

    x̂1̇ = F + x̂2 - 3ρ(x̂1 - y),   x̂2̇ = x̂3 - 3ρ²(x̂1 - y),   x̂3̇ = -ρ³(x̂1 - y),

with the triple error pole ``-ρ``. It follows a disturbance that changes at a constant rate
without a steady error (with a known measurement delay too: :func:`current_form_gains`);
the two-state ESO lags a disturbance of frequency ω by about ``2ω/ρ`` of its size, this one
by about ``3(ω/ρ)²`` (``docs/robust.md``, "The ramp model of the visual observer"). Only the
``"current"`` form (:class:`DiscreteRampESO`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm

from ..kernels import kernel
from ..validation import nonnegative_number, positive_number

__all__ = [
    "ESO_FORMS",
    "eso_rhs",
    "DiscreteESO",
    "robot_eso_rhs",
    "motor_eso_rhs",
    "eso_correct",
    "eso_predict_current",
    "eso_predict_linear",
    "ramp_eso_rhs",
    "ramp_eso_correct",
    "ramp_eso_predict",
    "current_form_gains",
    "frame_transition",
    "delayed_measurement",
    "DiscreteRampESO",
]


@kernel
def eso_correct(x1_prior, x2_prior, y, l1, l2_per_s):
    """Current-form correction ``x̂ += [l1, l2/Ts](y - x̂1)`` (a kernel, elementwise);
    ``l2_per_s`` is ``l2 / Ts`` [1/s]."""
    innov = y - x1_prior
    return x1_prior + l1 * innov, x2_prior + l2_per_s * innov


@kernel
def eso_predict_current(x1, x2, known, step):
    """Current-form prediction over ``step`` [s]: ``x̂1 += step (F + x̂2)``, x̂2 held
    (a kernel, elementwise)."""
    return x1 + step * (known + x2), x2


@kernel
def eso_predict_linear(x1, x2, y, known, Ad, Bd):
    """``x̂[k+1] = Ad x̂[k] + Bd [F, y]`` of the ``"zoh"`` / ``"euler"`` forms (a kernel,
    elementwise; ``Ad``, ``Bd`` row-major 2 × 2)."""
    return (Ad[0] * x1 + Ad[1] * x2 + Bd[0] * known + Bd[1] * y,
            Ad[2] * x1 + Ad[3] * x2 + Bd[2] * known + Bd[3] * y)


@kernel
def ramp_eso_correct(x1_prior, x2_prior, x3_prior, y, k1, k2_per_s, k3_per_s2, half_d2):
    """The ramp ESO's current-form correction ``x̂ += [k1, k2/Ts, k3/Ts²]·r`` with the
    innovation ``r = y - x̂1 - (D²/2)·x̂3`` (a kernel, elementwise): ``y`` is the point seen
    D late and moved forward by ``D·x̂2`` (the measurement path's), ``half_d2`` = D²/2 [s²]
    (0 without a delay); the gains of :func:`current_form_gains` in those units."""
    innov = y - x1_prior - half_d2 * x3_prior
    return (x1_prior + k1 * innov, x2_prior + k2_per_s * innov,
            x3_prior + k3_per_s2 * innov)


@kernel
def ramp_eso_predict(x1, x2, x3, known, step, image):
    """The ramp ESO's current-form prediction over ``step`` [s] (a kernel, elementwise):
    ``x̂1 += step (F + x̂2) + step²/2 x̂3``, ``x̂2 += step x̂3``, x̂3 held (F held over the
    step). After a frame without an image (``image`` False) the prediction is the two-state
    ESO's, ``x̂1 += step (F + x̂2)`` with x̂2 and x̂3 held: a gap of N frames moves ŝ by
    N·Ts·η̂, not by the (N·Ts)²/2·η̂̇ more that integrating the rate open loop would add."""
    if image:
        return x1 + step * (known + x2) + 0.5 * step * step * x3, x2 + step * x3, x3
    return x1 + step * (known + x2), x2, x3


ESO_FORMS = ("current", "zoh", "euler")


def frame_transition(period: float, order: int) -> np.ndarray:
    """Φ of the ESOs' model over a frame of ``period`` [s]: x1 (measured), the disturbance
    x2 held or, ``order = 3``, moving at the rate x3: the leading ``order × order`` block of
    ``[[1, Ts, Ts²/2], [0, 1, Ts], [0, 0, 1]]``."""
    Ts = float(period)
    return np.array([[1.0, Ts, 0.5 * Ts * Ts], [0.0, 1.0, Ts], [0.0, 0.0, 1.0]])[:order, :order]


def delayed_measurement(delay_s: float, order: int) -> np.ndarray:
    """H of a measurement of x1 seen ``delay_s`` = D [s] late: ``x1(t - D) = x1 - D·x2 +
    (D²/2)·x3`` (exact for the ramp model), the leading ``order`` entries of
    ``[1, -D, D²/2]``."""
    D = float(delay_s)
    return np.array([1.0, -D, 0.5 * D * D])[:order]


def current_form_gains(rho: float, period: float, order: int = 2,
                       delay_s: float = 0.0) -> np.ndarray:
    """The current-form corrector gains that put every pole of the estimation error at
    ``p = exp(-ρTs)``, by Ackermann's formula.

    The model holds ``x1`` (measured), the disturbance ``x2`` and, for ``order = 3``, its
    rate ``x3`` over a frame (:func:`frame_transition`). The measurement is ``x1`` seen
    ``delay_s`` = D late (:func:`delayed_measurement`: ``H = [1, -D]``, ``[1, -D, D²/2]``;
    the measurement path moves the point forward by ``D·x̂2``, and the ramp ESO's
    innovation takes off the ``(D²/2)·x̂3`` left, :func:`ramp_eso_correct`). The corrected
    error evolves as ``(I - KH)Φ``, whose poles are those of ``Φ - K(HΦ)``: the observer
    pair ``(Φ, HΦ)``.

    Parameters
    ----------
    rho : float
        The error pole in continuous time [rad/s], > 0.
    period : float
        Ts [s], > 0.
    order : {2, 3}
        States of the observer: 2 (the ESO of eqs. 25, 34) or 3 (the ramp ESO).
    delay_s : float
        The known delay D [s], >= 0.

    Returns
    -------
    ndarray (order,)
        ``K`` in the units of the states: dimensionless, [1/s] and [1/s²]. For ``order = 2``
        and ``D = 0``: ``(1 - p², (1 - p)²/Ts)``, with D: ``(1 - p² + (D/Ts)(1 - p)²,
        (1 - p)²/Ts)`` (:func:`~ibvt_ctrl.laws.parts.visual_eso.delay_frames`).

    Raises
    ------
    ValueError
        A bound outside its range, or an order other than 2 or 3.
    """
    if isinstance(order, bool) or order not in (2, 3) or not isinstance(order, int):
        raise ValueError(f"current_form_gains: order = {order!r} must be 2 or 3")
    o = "current_form_gains"
    rho, Ts = positive_number(o, "rho", rho), positive_number(o, "period", period)
    D = nonnegative_number(o, "delay_s", delay_s)
    Phi = frame_transition(Ts, order)
    H = delayed_measurement(D, order)
    C = H @ Phi
    O = np.vstack([C @ np.linalg.matrix_power(Phi, k) for k in range(order)])
    p = np.exp(-rho * Ts)
    coeffs = np.poly(np.full(order, p))            # (z - p)^order
    alpha = sum(c * np.linalg.matrix_power(Phi, order - k) for k, c in enumerate(coeffs))
    unit = np.zeros(order)
    unit[-1] = 1.0
    return alpha @ np.linalg.solve(O, unit)


def ramp_eso_rhs(x1_hat, x2_hat, x3_hat, y, known, rho):
    """The continuous ramp ESO (module docstring): ``x̂1̇, x̂2̇, x̂3̇``, the error's triple
    pole at ``-rho`` [rad/s] (a scalar or one per channel); arrays ``(..., 2)``."""
    rho = np.asarray(rho, dtype=float)
    err = np.asarray(x1_hat, dtype=float) - np.asarray(y, dtype=float)
    return (np.asarray(known, dtype=float) + x2_hat - 3.0 * rho * err,
            np.asarray(x3_hat, dtype=float) - 3.0 * rho**2 * err, -(rho**3) * err)


def eso_rhs(x1_hat, x2_hat, y, known, rho: float):
    """Continuous ESO of eqs. 25 / 34.

    Parameters
    ----------
    x1_hat, x2_hat : array_like (..., 2)
        Estimates of the measured state and of the extended state (the disturbance).
    y : array_like (..., 2)
        Measured x1 (e2 for eq. 25, e3 for eq. 34).
    known : array_like (..., 2)
        The known part F of ẋ1 (f1 + g2, or f2 + g3).
    rho : float
        Observer pole [rad/s].

    Returns
    -------
    (ndarray, ndarray)
        ``x̂1̇, x̂2̇``.
    """
    err = np.asarray(x1_hat, dtype=float) - np.asarray(y, dtype=float)
    return (np.asarray(known, dtype=float) + x2_hat - 2.0 * rho * err, -(rho**2) * err)


@dataclass(frozen=True)
class DiscreteESO:
    """A discrete ESO of pole ``rho`` [rad/s] at period ``period`` [s] in form ``form``.

    Attributes
    ----------
    l1, l2 : float
        Corrector gains of the ``"current"`` form.
    Ad : ndarray (2, 2)
        State transition of the ``"zoh"`` / ``"euler"`` forms.
    Bd : ndarray (2, 2)
        Input matrix of those forms, columns for (F, y).
    """

    rho: float
    period: float
    form: str = "current"

    def __post_init__(self):
        if self.form not in ESO_FORMS:
            raise ValueError(f"DiscreteESO.form = {self.form!r} must be one of {ESO_FORMS}")
        for name in ("rho", "period"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"DiscreteESO.{name} = {v!r} must be finite and > 0")
        rho, Ts = self.rho, self.period
        p = np.exp(-rho * Ts)
        A = np.array([[-2.0 * rho, 1.0], [-(rho**2), 0.0]])
        B = np.array([[1.0, 2.0 * rho], [0.0, rho**2]])
        if self.form == "zoh":
            M = np.zeros((4, 4))
            M[:2, :2], M[:2, 2:] = A * Ts, B * Ts
            E = expm(M)
            Ad, Bd = E[:2, :2], E[:2, 2:]
        else:
            Ad, Bd = np.eye(2) + Ts * A, Ts * B
        object.__setattr__(self, "l1", 1.0 - p**2)
        object.__setattr__(self, "l2", (1.0 - p) ** 2)
        object.__setattr__(self, "Ad", Ad)
        object.__setattr__(self, "Bd", Bd)

    @property
    def poles(self) -> np.ndarray:
        """Discrete poles: of the estimation error (``"current"``: the corrector–predictor
        recursion on a constant disturbance), or of the observer itself (``Ad``)."""
        if self.form == "current":
            K = np.array([[self.l1], [self.l2 / self.period]])
            return np.linalg.eigvals((np.eye(2) - K @ np.array([[1.0, 0.0]]))
                                     @ frame_transition(self.period, 2))
        return np.linalg.eigvals(self.Ad)

    def correct(self, x1_prior, x2_prior, y):
        """Current-form correction with the measurement ``y`` of this sample; the other
        forms return the prior unchanged."""
        if self.form != "current":
            return x1_prior, x2_prior
        return eso_correct(x1_prior, x2_prior, np.asarray(y, dtype=float), self.l1,
                           self.l2 / self.period)

    def predict(self, x1, x2, y, known, dt: float | None = None):
        """Estimate at the next sample from this sample's (corrected) estimate.

        ``dt`` [s] is the actual interval to the next frame (jittered frame times); the
        ``"current"`` form's prediction uses it, the ``"zoh"`` / ``"euler"`` forms are
        built for the nominal period and ignore it.
        """
        if self.form == "current":
            step = self.period if dt is None else dt
            return eso_predict_current(x1, x2, np.asarray(known, dtype=float), step)
        Ad, Bd = self.Ad, self.Bd
        return eso_predict_linear(x1, x2, np.asarray(y, dtype=float),
                                  np.asarray(known, dtype=float),
                                  (Ad[0, 0], Ad[0, 1], Ad[1, 0], Ad[1, 1]),
                                  (Bd[0, 0], Bd[0, 1], Bd[1, 0], Bd[1, 1]))


@dataclass(frozen=True)
class DiscreteRampESO:
    """The ramp ESO (module docstring) of pole ``rho`` [rad/s] at period ``period`` [s], in
    the current form, for a measurement ``delay_s`` [s] late (:func:`current_form_gains`).

    Attributes
    ----------
    gains : ndarray (3,)
        ``(k1, k2/Ts, k3/Ts²)``: dimensionless, [1/s], [1/s²].
    half_d2 : float
        D²/2 [s²] of the innovation (:func:`ramp_eso_correct`).
    form : str
        ``"current"`` (the only form).
    """

    rho: float
    period: float
    delay_s: float = 0.0
    form: str = "current"
    gains: np.ndarray = field(init=False, repr=False, compare=False)
    half_d2: float = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        o = "DiscreteRampESO"
        if self.form != "current":
            raise ValueError(f"{o}.form = {self.form!r}: the ramp ESO has the 'current' "
                             f"form only")
        for name in ("rho", "period"):
            object.__setattr__(self, name, positive_number(o, name, getattr(self, name)))
        object.__setattr__(self, "delay_s", nonnegative_number(o, "delay_s", self.delay_s))
        object.__setattr__(self, "gains", current_form_gains(self.rho, self.period, 3,
                                                             self.delay_s))
        object.__setattr__(self, "half_d2", 0.5 * self.delay_s * self.delay_s)

    @property
    def poles(self) -> np.ndarray:
        """The poles of the corrected estimation error, ``(I - KH)Φ``."""
        K = self.gains.reshape(3, 1)
        H = delayed_measurement(self.delay_s, 3).reshape(1, 3)
        return np.linalg.eigvals((np.eye(3) - K @ H) @ frame_transition(self.period, 3))

    def correct(self, x1_prior, x2_prior, x3_prior, y):
        """The correction with this sample's point ``y``: the point seen ``delay_s`` late,
        already moved forward by ``delay_s`` times the prior ``x2`` (what the measurement
        path hands the observer; the point itself without a delay)."""
        k1, k2, k3 = self.gains
        return ramp_eso_correct(x1_prior, x2_prior, x3_prior, np.asarray(y, dtype=float),
                                k1, k2, k3, self.half_d2)

    def predict(self, x1, x2, x3, known, dt: float | None = None, image: bool = True):
        """The estimate at the next sample, over ``dt`` [s] (default the period). After a
        frame without an image (``image`` False) x2 is held, x3 kept (:func:`
        ramp_eso_predict`)."""
        return ramp_eso_predict(x1, x2, x3, np.asarray(known, dtype=float),
                                self.period if dt is None else dt, image)


def robot_eso_rhs(w_hat, eps_hat, w, tau, robot, rho: float):
    """ESO of the robot dynamics in plant coordinates (eq. 13 extended with ε):

    ``ŵ̇ = -M̄⁻¹C̄(ϖ)ϖ + M̄⁻¹τ + ε̂ - 2ρ(ŵ - ϖ)``, ``ε̂̇ = -ρ²(ŵ - ϖ)``.
    Equals eq. 25 under ``x̂1 = ŵ - ϖ_d`` when ϖ̇_d is exact (docs/design.md §5.3).
    """
    from ..model.robot import robot_rhs  # local: keeps the laws layer import-light

    known = robot_rhs(w, tau, np.zeros_like(np.asarray(w, dtype=float)), robot)
    return eso_rhs(w_hat, eps_hat, w, known, rho)


def motor_eso_rhs(tau_hat, d_hat, tau, w, u, motor, rho: float):
    """ESO of the motor dynamics in plant coordinates (eq. 14 extended with d):

    ``τ̂̇ = -Rτ - K1ϖ + K2u + d̂ - 2ρ(τ̂ - τ)``, ``d̂̇ = -ρ²(τ̂ - τ)``.
    """
    from ..model.motor import motor_rhs

    known = motor_rhs(tau, w, u, np.zeros_like(np.asarray(tau, dtype=float)), motor)
    return eso_rhs(tau_hat, d_hat, tau, known, rho)
