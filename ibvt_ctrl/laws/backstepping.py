"""The backstepping control law of §III as pure functions (eqs. 19, 39–42).

All vectors may carry leading batch axes ``(..., 2)``; matrices ``(..., 2, 2)``.
The three steps are kept apart so that the blocks, the engines and the analyses call the
same functions, and so that the standard backstepping baseline is the same law with the
compensation terms switched off (``adaptive=False``).
"""
from __future__ import annotations

import numpy as np

from ..model.camera import image_jacobian
from ..model.robot import coriolis_matrix
from ..params import CameraParams, GainParams, MotorParams, RobotParams

__all__ = [
    "smooth_sign",
    "bound_rate",
    "virtual_wheel_speed",
    "virtual_torque",
    "voltage_law",
    "motor_zoh_rate_gain",
    "lyapunov",
]


def _mv(A, v):
    """Matrix–vector product on the last axes, batch-broadcasting."""
    return (A @ np.asarray(v, dtype=float)[..., None])[..., 0]


def _mtv(A, v):
    """Aᵀ v on the last axes."""
    return (np.swapaxes(A, -1, -2) @ np.asarray(v, dtype=float)[..., None])[..., 0]


def smooth_sign(v, width: float):
    """``sgn(v)`` (``width == 0``, the paper's eq. 18) or the boundary layer ``tanh(v/width)``."""
    v = np.asarray(v, dtype=float)
    return np.sign(v) if width == 0.0 else np.tanh(v / width)


def bound_rate(Phi, e1, W_inv):
    """Update law of the target-motion bound estimate, ``δ̂̇ = W⁻¹|Φᵀe1|`` (eq. 19) [m/s²].

    Parameters
    ----------
    Phi : ndarray, shape (..., 2, 2)
        Target-motion matrix Φ (eq. 3).
    e1 : ndarray, shape (..., 2)
        Image error s - s_d [m].
    W_inv : ndarray, shape (2, 2)
        Inverse adaptation gain W⁻¹ [1/s²].
    """
    return _mv(W_inv, np.abs(_mtv(Phi, e1)))


def virtual_wheel_speed(s, sd, delta_hat, camera: CameraParams, robot: RobotParams,
                        gains: GainParams, *, adaptive: bool = True, Z=None, theta_hat=None):
    """Step 1: the virtual wheel-speed command (eqs. 15, 17, 18, 39).

    ``ϖ_d = -J⁻¹(Γ1 e1 + Φ sgn(Φᵀe1) ⊙ δ̂)``; without ``adaptive``, ``ϖ_d = -J⁻¹Γ1 e1``;
    with an estimate ``theta_hat`` of θ (the Kalman VSE), the certainty-equivalence
    feed-forward ``ϖ_d = -J⁻¹(Γ1 e1 + Φθ̂)`` in place of the sgn·δ̂ term.

    Parameters
    ----------
    s, sd : array_like, shape (..., 2)
        Measured and desired image points [m].
    delta_hat : array_like, shape (..., 2)
        Estimate δ̂ of the bound of θ [m/s] (ignored without ``adaptive``).
    camera, robot, gains
        The controller's model and gains.
    adaptive : bool
        Include the target-motion compensation g1 (eq. 18).
    Z : array_like, optional
        Measured depth [m]; default ``λh/y``.
    theta_hat : array_like (..., 2), optional
        Estimate of θ [m/s]; replaces the sgn·δ̂ term (``delta_hat`` and ``adaptive`` are
        then ignored).

    Returns
    -------
    e1 : ndarray (..., 2)
        Image error [m].
    Phi, J : ndarray (..., 2, 2)
        Φ and J = T J̄ at ``s``.
    w_d : ndarray (..., 2)
        Virtual wheel-speed command [rad/s].
    """
    s = np.asarray(s, dtype=float)
    e1 = s - np.asarray(sd, dtype=float)
    Phi, J = image_jacobian(s, camera, robot, Z)
    demand = _mv(gains.matrix("Gamma1"), e1)
    if theta_hat is not None:
        demand = demand + _mv(Phi, np.asarray(theta_hat, dtype=float))
    elif adaptive:
        sgn = smooth_sign(_mtv(Phi, e1), gains.sgn_boundary_layer)
        demand = demand + _mv(Phi, sgn * np.asarray(delta_hat, dtype=float))
    w_d = -np.linalg.solve(J, demand[..., None])[..., 0]
    return e1, Phi, J, w_d


def virtual_torque(w, e1, J, e2, w_d_dot, eps_hat, robot: RobotParams, gains: GainParams,
                   *, adaptive: bool = True):
    """Step 2: the virtual torque command (eqs. 22, 27, 29, 40).

    ``τ_d = B⁻¹(ϖ̇_d + Cϖ - Γ2e2 - Jᵀe1 - x̂2 - e2/(4σ))`` with ``B⁻¹ = M̄`` and
    ``B⁻¹C = C̄`` (eq. 8); without ``adaptive`` the ESO estimate x̂2 and the damping term
    are dropped.

    Parameters
    ----------
    w : array_like (..., 2)
        Wheel speeds ϖ [rad/s].
    e1, J
        From :func:`virtual_wheel_speed`.
    e2 : array_like (..., 2)
        ϖ - ϖ_d [rad/s].
    w_d_dot : array_like (..., 2)
        Estimate of ϖ̇_d [rad/s²] (command filter or backward difference).
    eps_hat : array_like (..., 2)
        ESO estimate x̂2 of ε [rad/s²].

    Returns
    -------
    ndarray (..., 2)
        τ_d [N·m].
    """
    w = np.asarray(w, dtype=float)
    accel = (np.asarray(w_d_dot, dtype=float) - _mv(gains.matrix("Gamma2"), e2)
             - _mtv(J, e1))
    if adaptive:
        accel = accel - np.asarray(eps_hat, dtype=float) - np.asarray(e2) / (4.0 * gains.sigma)
    return _mv(robot.M_matrix, accel) + _mv(coriolis_matrix(w, robot), w)


def voltage_law(tau, w, e2, e3, tau_d_dot, d_hat, robot: RobotParams, motor: MotorParams,
                gains: GainParams, *, adaptive: bool = True, rate_gain=1.0):
    """Step 3: the motor voltages (eqs. 31, 37, 41; Γ3 where eq. 41 misprints Γ2).

    ``u = K2⁻¹(κ(τ̇_d - Γ3e3 - Bᵀe2 - ẑ2 - e3/(4σ)) + Rτ + K1ϖ)``; without
    ``adaptive`` the ESO estimate ẑ2 and the damping term are dropped.

    Parameters
    ----------
    rate_gain : float or array_like (2,)
        κ, 1 in the paper. A sampled controller holding u for Ts can set
        ``κ = RTs / (1 - exp(-RTs))`` so that the exact ZOH response of the motor's
        electrical pole (eq. 14) gives the commanded torque increment over one sample
        (:func:`motor_zoh_rate_gain`).

    Returns
    -------
    ndarray (..., 2)
        u [V].
    """
    rate = (np.asarray(tau_d_dot, dtype=float) - _mv(gains.matrix("Gamma3"), e3)
            - _mtv(robot.B_matrix, e2))
    if adaptive:
        rate = rate - np.asarray(d_hat, dtype=float) - np.asarray(e3) / (4.0 * gains.sigma)
    cancel = np.asarray(motor.R) * tau + np.asarray(motor.K1) * w
    return (np.asarray(rate_gain) * rate + cancel) / np.asarray(motor.K2)


def motor_zoh_rate_gain(motor: MotorParams, period: float) -> np.ndarray:
    """κ = RTs / (1 - exp(-RTs)) per motor: the factor by which a torque-rate command must
    be scaled when u is held for ``period`` [s] against the electrical pole -R (eq. 14).
    Tends to 1 as RTs → 0 (1.82 for the paper's R = 135.25 /s at 10 ms)."""
    x = np.asarray(motor.R) * float(period)
    return x / -np.expm1(-x)


def lyapunov(e1, e2, e3, delta_tilde=None, W=None):
    """``V = ½(e1ᵀe1 + δ̃ᵀWδ̃ + e2ᵀe2 + e3ᵀe3)`` (eq. 42), in the SI units of each error.

    Without ``delta_tilde`` the δ̃ term is left out (the controller does not know δ).
    """
    V = 0.5 * sum(np.sum(np.asarray(e, dtype=float) ** 2, axis=-1) for e in (e1, e2, e3))
    if delta_tilde is not None:
        dt = np.asarray(delta_tilde, dtype=float)
        V = V + 0.5 * np.sum(dt * _mv(W, dt), axis=-1)
    return V
