"""DC wheel-motor dynamics in torque form (eqs. 9–11, 14).

Pure numpy functions on ``(..., 2)`` arrays (left, right motor).
"""
from __future__ import annotations

import numpy as np

from ..errors import DivergenceError
from ..kernels import kernel
from ..params import MotorParams

__all__ = ["motor_rhs", "torque_rate_disturbance", "torque_rate"]


@kernel
def torque_rate(tau, w, u, d, R, K1, K2):
    """``τ̇ = -Rτ - K1ϖ + K2u + d`` (eq. 14) for one motor, or elementwise (a kernel)."""
    return -R * tau - K1 * w + K2 * u + d


def motor_rhs(tau, w, u, d, motor: MotorParams, *, check: bool = True):
    """Torque rates ``τ̇ = -Rτ - K1ϖ + K2u + d`` (eq. 14) [N·m/s].

    Parameters
    ----------
    tau : array_like, shape (..., 2)
        Wheel torques τ [N·m].
    w : array_like, shape (..., 2)
        Wheel angular velocities ϖ [rad/s].
    u : array_like, shape (..., 2)
        Motor voltages [V].
    d : array_like, shape (..., 2)
        Disturbance d of eq. 14 [N·m/s] (a voltage disturbance d̄ enters as d = -K2 d̄,
        see :func:`torque_rate_disturbance`).
    motor : MotorParams
    check : bool
        Check that the arguments are finite (False: the caller has).

    Returns
    -------
    ndarray, shape (..., 2)
    """
    tau = np.asarray(tau, dtype=float)
    w = np.asarray(w, dtype=float)
    u = np.asarray(u, dtype=float)
    d = np.asarray(d, dtype=float)
    if check and not np.isfinite(tau.sum() + w.sum() + u.sum() + d.sum()):
        raise DivergenceError("motor state τ or input ϖ, u, d is not finite",
                              state=np.concatenate([np.ravel(a) for a in (tau, w, u, d)]),
                              signal="tau1, tau2, w1, w2, u1, u2, d1, d2")
    R, K1, K2 = motor.diagonals
    return torque_rate(tau, w, u, d, R, K1, K2)


def torque_rate_disturbance(d_bar, motor: MotorParams):
    """``d = -K2 d̄`` (eq. 11): the torque-rate disturbance of a voltage disturbance d̄ [V]."""
    return -motor.diagonals[2] * np.asarray(d_bar, dtype=float)
