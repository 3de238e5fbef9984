"""Differential-drive robot kinematics and dynamics (eqs. 4–6, 8, 13).

Pure numpy functions; ``w`` (ϖ, wheel angular velocities [left, right] [rad/s]) and the
other vectors may carry leading batch axes ``(..., 2)``.
"""
from __future__ import annotations

import numpy as np

from ..errors import DivergenceError
from ..kernels import kernel, matrix_components, stack
from ..params import RobotParams

__all__ = ["wheel_to_body", "coriolis_matrix", "coriolis_torque", "robot_rhs", "body_velocity",
           "wheel_acceleration"]


@kernel
def body_velocity(w1, w2, J_bar):
    """``η = [ν, ω] = J̄ϖ`` (eqs. 4, 5) in components (a kernel); ``J_bar`` row-major.

    Returns
    -------
    tuple
        ``(ν, ω)`` [m/s, rad/s].
    """
    return J_bar[0] * w1 + J_bar[1] * w2, J_bar[2] * w1 + J_bar[3] * w2


@kernel
def coriolis_torque(w1, w2, c):
    """``C̄ϖ = c(ω1 - ω2)[ω2, -ω1]`` [N·m] (§IV, the C̄ of ref. [10]) in components (a
    kernel)."""
    k = c * (w1 - w2)
    return k * w2, -(k * w1)


@kernel
def wheel_acceleration(w1, w2, tau1, tau2, eps1, eps2, c, B):
    """``ϖ̇ = B(τ - C̄ϖ) + ε`` (eq. 13, B = M̄⁻¹, eq. 8) in components (a kernel), with
    ``C̄ϖ = c(ω1 - ω2)[ω2, -ω1]``; ``B`` row-major.

    Returns
    -------
    tuple
        ``(ϖ̇1, ϖ̇2)`` [rad/s²].
    """
    cw1, cw2 = coriolis_torque(w1, w2, c)
    f1 = tau1 - cw1
    f2 = tau2 - cw2
    return B[0] * f1 + B[1] * f2 + eps1, B[2] * f1 + B[3] * f2 + eps2


def wheel_to_body(w, robot: RobotParams):
    """Robot velocities ``η = [ν, ω] = J̄ ϖ`` (eqs. 4, 5) [m/s, rad/s]; ω > 0 turns right."""
    w = np.asarray(w, dtype=float)
    return stack(*body_velocity(w[..., 0], w[..., 1], matrix_components(robot.J_bar_matrix)))


def coriolis_matrix(w, robot: RobotParams):
    """C̄ = [[0, c(ω1-ω2)], [-c(ω1-ω2), 0]] (§IV; the form of ref. [10]) [N·m·s/rad].

    Returns
    -------
    ndarray, shape (..., 2, 2)
    """
    w = np.asarray(w, dtype=float)
    k = robot.coriolis_coeff * (w[..., 0] - w[..., 1])
    C = np.zeros(w.shape[:-1] + (2, 2))
    C[..., 0, 1] = k
    C[..., 1, 0] = -k
    return C


def robot_rhs(w, tau, eps, robot: RobotParams, *, check: bool = True):
    """Wheel accelerations ``ϖ̇ = -M̄⁻¹C̄ϖ + M̄⁻¹τ + ε`` (eq. 13) [rad/s²].

    Parameters
    ----------
    w : array_like, shape (..., 2)
        Wheel angular velocities ϖ [rad/s].
    tau : array_like, shape (..., 2)
        Wheel torques τ [N·m].
    eps : array_like, shape (..., 2)
        Disturbance ε of eq. 13 (= -M̄⁻¹ε̄) [rad/s²].
    robot : RobotParams
    check : bool
        Check that the arguments are finite (False: the caller has).

    Returns
    -------
    ndarray, shape (..., 2)
    """
    w = np.asarray(w, dtype=float)
    tau = np.asarray(tau, dtype=float)
    eps = np.asarray(eps, dtype=float)
    if check and not np.isfinite(w.sum() + tau.sum() + eps.sum()):
        raise DivergenceError("robot state ϖ or input τ, ε is not finite",
                              state=np.concatenate([np.ravel(w), np.ravel(tau), np.ravel(eps)]),
                              signal="w1, w2, tau1, tau2, eps1, eps2")
    return stack(*wheel_acceleration(w[..., 0], w[..., 1], tau[..., 0], tau[..., 1],
                                     eps[..., 0], eps[..., 1], robot.coriolis_coeff,
                                     matrix_components(robot.B_matrix)))
