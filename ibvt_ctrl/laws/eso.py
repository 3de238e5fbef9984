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
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from ..kernels import kernel

__all__ = [
    "ESO_FORMS",
    "eso_rhs",
    "DiscreteESO",
    "robot_eso_rhs",
    "motor_eso_rhs",
    "eso_correct",
    "eso_predict_current",
    "eso_predict_linear",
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

ESO_FORMS = ("current", "zoh", "euler")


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
            Ts = self.period
            Phi = np.array([[1.0, Ts], [0.0, 1.0]])
            K = np.array([[self.l1], [self.l2 / Ts]])
            return np.linalg.eigvals((np.eye(2) - K @ np.array([[1.0, 0.0]])) @ Phi)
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
