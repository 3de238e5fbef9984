"""The backstepping control law of §III as pure functions (eqs. 19, 39–42).

All vectors may carry leading batch axes ``(..., 2)``; matrices ``(..., 2, 2)``.
Each equation is a kernel (:mod:`ibvt_ctrl.kernels`, the ``*_command`` / ``*_components``
functions, written in components); the numpy functions call them, and so do the
compiled engines.
The three steps are kept apart so that the blocks, the engines and the analyses call the
same functions, and so that the standard backstepping baseline is the same law with the
compensation terms switched off (``adaptive=False``).
"""
from __future__ import annotations

import numpy as np

from ..kernels import components, kernel, matrix_components, stack
from ..model.camera import check_image_point, depth_of_row, jacobian_entries
from ..model.robot import coriolis_torque
from ..params import CameraParams, GainParams, MotorParams, RobotParams

__all__ = [
    "smooth_sign",
    "bound_rate",
    "virtual_wheel_speed",
    "virtual_torque",
    "voltage_law",
    "motor_zoh_rate_gain",
    "lyapunov",
    "COMPENSATION_NONE",
    "COMPENSATION_SGN",
    "COMPENSATION_THETA",
    "sign_function",
    "bound_rate_components",
    "wheel_speed_command",
    "error_feedback",
    "transposed_product",
    "torque_command",
    "voltage_command",
    "observer_known_terms",
    "lyapunov_components",
]

#: Target-motion compensation of :func:`wheel_speed_command`: none (standard
#: backstepping), ``Φ sgn(Φᵀe1) ⊙ δ̂`` (eq. 18), or ``Φθ̂`` (certainty equivalence).
COMPENSATION_NONE, COMPENSATION_SGN, COMPENSATION_THETA = 0, 1, 2


def _scalar(a):
    """A per-run scalar as ``()`` or ``(N,)`` (the batch engine stores some as ``(N, 1)``)."""
    a = np.asarray(a, dtype=float)
    return a[..., 0] if a.ndim == 2 and a.shape[-1] == 1 else a


def _pair(a):
    """A per-channel value (scalar, ``(2,)`` or ``(N, 2)``) as two components."""
    a = np.asarray(a, dtype=float)
    return (a, a) if a.ndim == 0 else components(a)


# --------------------------------------------------------------------------- kernels
@kernel
def sign_function(v, width):
    """``sgn(v)`` (``width == 0``, the paper's eq. 18) or the boundary layer
    ``tanh(v/width)`` (a kernel)."""
    if width == 0.0:
        return np.sign(v)
    return np.tanh(v / width)


@kernel
def bound_rate_components(Phi, e1, W_inv):
    """``δ̂̇ = W⁻¹|Φᵀe1|`` (eq. 19) in components (a kernel); ``Phi``, ``W_inv`` row-major."""
    q1 = np.abs(Phi[0] * e1[0] + Phi[2] * e1[1])
    q2 = np.abs(Phi[1] * e1[0] + Phi[3] * e1[1])
    return W_inv[0] * q1 + W_inv[1] * q2, W_inv[2] * q1 + W_inv[3] * q2


@kernel
def wheel_speed_command(s, sd, Z, lam, compensation, delta_hat, theta_hat, width, Gamma1,
                        J_bar, feedforward, layer_gain):
    """Step 1 (eqs. 15, 17, 18, 39) in components (a kernel):
    ``ϖ_d = -J⁻¹(Γ1 e1 + g + f)`` with J = T J̄ (eq. 7), the compensation g: none, the
    sgn·δ̂ term ``Φ sgn(Φᵀe1) ⊙ δ̂`` (eq. 18), or ``Φθ̂`` (``compensation`` = 0, 1, 2),
    and an image-velocity feed-forward f [m/s] (robust-eso's ``η̂ - ṡ_r``,
    :mod:`.robust`; zero in the paper's law). ``sd`` is the point e1 is taken from.
    ``layer_gain`` > 0 (robust-eso's scaled boundary layer) widens channel i's layer to
    ``max(width, δ̂_i|Φ_i|²/layer_gain)`` (Φ_i the i-th column of Φ), so that each
    channel's part of the sgn·δ̂ term has a gain on e1 of at most ``layer_gain`` [1/s]
    whatever δ̂ and the depth (the two together at most twice that, where x ≠ 0 makes
    the columns of Φ not orthogonal; at x = 0 at most ``layer_gain``); 0 keeps the fixed
    width (the paper's layer).

    Returns
    -------
    e1 : tuple (2)
        Image error [m].
    Phi : tuple (4)
        Φ row-major (Φ22 = 0).
    J : tuple (4)
        J = T J̄, row-major.
    w_d : tuple (2)
        Virtual wheel-speed command [rad/s].
    """
    e1x = s[0] - sd[0]
    e1y = s[1] - sd[1]
    p11, p12, p21, j11, j12, j21, j22 = jacobian_entries(s[0], s[1], Z, lam, J_bar)
    dem1 = Gamma1[0] * e1x + Gamma1[1] * e1y + feedforward[0]
    dem2 = Gamma1[2] * e1x + Gamma1[3] * e1y + feedforward[1]
    if compensation == 2:
        dem1 = dem1 + (p11 * theta_hat[0] + p12 * theta_hat[1])
        dem2 = dem2 + p21 * theta_hat[0]
    elif compensation == 1:
        w1 = width
        w2 = width
        if layer_gain > 0.0:
            # (a floor of 1e-15 m keeps the layer a tanh at δ̂ = 0 for any width)
            w1 = np.maximum(max(width, 1e-15), delta_hat[0] * (p11 * p11 + p21 * p21)
                            / layer_gain)
            w2 = np.maximum(max(width, 1e-15), delta_hat[1] * (p12 * p12) / layer_gain)
        if layer_gain > 0.0:       # (the scaled widths are > 0: a tanh, array-safe)
            c1 = np.tanh((p11 * e1x + p21 * e1y) / w1) * delta_hat[0]
            c2 = np.tanh((p12 * e1x) / w2) * delta_hat[1]
        else:
            c1 = sign_function(p11 * e1x + p21 * e1y, w1) * delta_hat[0]
            c2 = sign_function(p12 * e1x, w2) * delta_hat[1]
        dem1 = dem1 + (p11 * c1 + p12 * c2)
        dem2 = dem2 + p21 * c1
    det = j11 * j22 - j12 * j21
    w_d1 = -(j22 * dem1 - j12 * dem2) / det
    w_d2 = -(j11 * dem2 - j21 * dem1) / det
    return (e1x, e1y), (p11, p12, p21, 0.0), (j11, j12, j21, j22), (w_d1, w_d2)


@kernel
def error_feedback(e, Gamma, cross, estimate, observers, sigma):
    """The designed error dynamics of steps 2 and 3 without the next step's coupling (a
    kernel): ``-Γe - cross - x̂ - e/(4σ)``, per channel. For e2 (eq. 30) ``cross = Jᵀe1``
    and ``x̂ = x̂2`` (ε̂); for e3 (eq. 38) ``cross = Bᵀe2`` and ``x̂ = ẑ2`` (d̂). Without
    ``observers`` the estimate and σ terms are dropped (the standard backstepping). The
    torque and voltage laws and the observers' known terms all use it."""
    r1 = -(Gamma[0] * e[0] + Gamma[1] * e[1]) - cross[0]
    r2 = -(Gamma[2] * e[0] + Gamma[3] * e[1]) - cross[1]
    if observers:
        r1 = r1 - estimate[0] - e[0] / (4.0 * sigma)
        r2 = r2 - estimate[1] - e[1] / (4.0 * sigma)
    return r1, r2


@kernel
def transposed_product(A, v):
    """``Aᵀv`` for a row-major 2 × 2 ``A`` (a kernel): Jᵀe1, Bᵀe2."""
    return A[0] * v[0] + A[2] * v[1], A[1] * v[0] + A[3] * v[1]


@kernel
def torque_command(w, w_d_dot, feedback2, M, c):
    """Step 2 (eqs. 22, 27, 29, 40) in components (a kernel):
    ``τ_d = M̄(ϖ̇_d + f2) + C̄ϖ`` with ``f2`` = :func:`error_feedback` of e2
    (``-Γ2e2 - Jᵀe1 - x̂2 - e2/(4σ)``); ``M`` row-major; ``c`` of C̄.

    Returns
    -------
    tuple (2)
        τ_d [N·m].
    """
    a1 = w_d_dot[0] + feedback2[0]
    a2 = w_d_dot[1] + feedback2[1]
    cw1, cw2 = coriolis_torque(w[0], w[1], c)
    return M[0] * a1 + M[1] * a2 + cw1, M[2] * a1 + M[3] * a2 + cw2


@kernel
def voltage_command(tau, w, tau_d_dot, feedback3, R, K1, K2, kappa):
    """Step 3 (eqs. 31, 37, 41; Γ3 where eq. 41 misprints Γ2) in components (a kernel):
    ``u = K2⁻¹(κ(τ̇_d + f3) + Rτ + K1ϖ)`` with ``f3`` = :func:`error_feedback` of e3
    (``-Γ3e3 - Bᵀe2 - ẑ2 - e3/(4σ)``); ``R``, ``K1``, ``K2``, ``kappa`` per motor.

    Returns
    -------
    tuple (2)
        u [V].
    """
    r1 = tau_d_dot[0] + feedback3[0]
    r2 = tau_d_dot[1] + feedback3[1]
    return ((kappa[0] * r1 + (R[0] * tau[0] + K1[0] * w[0])) / K2[0],
            (kappa[1] * r2 + (R[1] * tau[1] + K1[1] * w[1])) / K2[1])


@kernel
def observer_known_terms(feedback2, feedback3, e3, B, u, u_cmd, K2, kappa):
    """The known parts F of the error dynamics that the ESOs are told (a kernel):
    ``ė2 = f2 + Be3 + ε̃`` (eq. 24: f1 + g2) and ``ė3 = f3 + K2(u - u_cmd)/κ + d̃``
    (eq. 33: f2 + g3, plus the voltage-limit shortfall, scaled by 1/κ under the motor-ZOH
    compensation), with ``f2``, ``f3`` of :func:`error_feedback`.

    Returns
    -------
    known1, known2 : tuple (2)
    """
    k1_1 = feedback2[0] + (B[0] * e3[0] + B[1] * e3[1])
    k1_2 = feedback2[1] + (B[2] * e3[0] + B[3] * e3[1])
    k2_1 = feedback3[0] + K2[0] * (u[0] - u_cmd[0]) / kappa[0]
    k2_2 = feedback3[1] + K2[1] * (u[1] - u_cmd[1]) / kappa[1]
    return (k1_1, k1_2), (k2_1, k2_2)


@kernel
def lyapunov_components(e1, e2, e3, delta_tilde, W, with_delta):
    """``V = ½(e1ᵀe1 + δ̃ᵀWδ̃ + e2ᵀe2 + e3ᵀe3)`` (eq. 42) from components (a kernel);
    the δ̃ term only ``with_delta``."""
    V = 0.5 * ((e1[0] * e1[0] + e1[1] * e1[1]) + (e2[0] * e2[0] + e2[1] * e2[1])
               + (e3[0] * e3[0] + e3[1] * e3[1]))
    if with_delta:
        Wd1 = W[0] * delta_tilde[0] + W[1] * delta_tilde[1]
        Wd2 = W[2] * delta_tilde[0] + W[3] * delta_tilde[1]
        V = V + 0.5 * (delta_tilde[0] * Wd1 + delta_tilde[1] * Wd2)
    return V


# --------------------------------------------------------------------------- numpy
def smooth_sign(v, width: float):
    """``sgn(v)`` (``width == 0``, the paper's eq. 18) or the boundary layer ``tanh(v/width)``."""
    return sign_function(np.asarray(v, dtype=float), width)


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
    return stack(*bound_rate_components(matrix_components(Phi), components(e1),
                                        matrix_components(W_inv)))


def _expand(Phi4, J4):
    Phi = stack(*Phi4)
    J = stack(*J4)
    return Phi.reshape(Phi.shape[:-1] + (2, 2)), J.reshape(J.shape[:-1] + (2, 2))


def virtual_wheel_speed(s, sd, delta_hat, camera: CameraParams, robot: RobotParams,
                        gains: GainParams, *, adaptive: bool = True, Z=None, theta_hat=None):
    """Step 1: the virtual wheel-speed command (eqs. 15, 17, 18, 39).

    ``ϖ_d = -J⁻¹(Γ1 e1 + Φ sgn(Φᵀe1) ⊙ δ̂)``; without ``adaptive``, ``ϖ_d = -J⁻¹Γ1 e1``;
    with an estimate ``theta_hat`` of θ (the Kalman VSE), the certainty-equivalence
    feed-forward ``ϖ_d = -J⁻¹(Γ1 e1 + Φθ̂)`` in place of the sgn·δ̂ term.
    (:func:`wheel_speed_command` in components.)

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

    Raises
    ------
    numpy.linalg.LinAlgError
        J is singular (det J = 0).
    """
    s = np.asarray(s, dtype=float)
    check_image_point(s, camera)
    lam = camera.focal_length
    Z = depth_of_row(s[..., 1], lam, camera.height) if Z is None else np.asarray(Z, dtype=float)
    if theta_hat is not None:
        mode, th = COMPENSATION_THETA, components(theta_hat)
    else:
        mode, th = (COMPENSATION_SGN if adaptive else COMPENSATION_NONE), (0.0, 0.0)
    dh = components(delta_hat) if mode == COMPENSATION_SGN else (0.0, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        e1, Phi4, J4, w_d = wheel_speed_command(
            components(s), components(sd), Z, lam, mode, dh, th,
            gains.sgn_boundary_layer, matrix_components(gains.matrix("Gamma1")),
            matrix_components(robot.J_bar_matrix), (0.0, 0.0), 0.0)
    det = J4[0] * J4[3] - J4[1] * J4[2]
    if np.any(det == 0.0):
        raise np.linalg.LinAlgError("Singular matrix")   # numpy's words, as solve() said
    Phi, J = _expand(Phi4, J4)
    return stack(*e1), Phi, J, stack(*w_d)


def virtual_torque(w, e1, J, e2, w_d_dot, eps_hat, robot: RobotParams, gains: GainParams,
                   *, adaptive: bool = True):
    """Step 2: the virtual torque command (eqs. 22, 27, 29, 40).

    ``τ_d = B⁻¹(ϖ̇_d + Cϖ - Γ2e2 - Jᵀe1 - x̂2 - e2/(4σ))`` with ``B⁻¹ = M̄`` and
    ``B⁻¹C = C̄`` (eq. 8); without ``adaptive`` the ESO estimate x̂2 and the damping term
    are dropped (:func:`torque_command` in components).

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
    feedback2 = error_feedback(components(e2), matrix_components(gains.matrix("Gamma2")),
                               transposed_product(matrix_components(J), components(e1)),
                               components(eps_hat), adaptive, _scalar(gains.sigma))
    return stack(*torque_command(components(w), components(w_d_dot), feedback2,
                                 matrix_components(robot.M_matrix),
                                 _scalar(robot.coriolis_coeff)))


def voltage_law(tau, w, e2, e3, tau_d_dot, d_hat, robot: RobotParams, motor: MotorParams,
                gains: GainParams, *, adaptive: bool = True, rate_gain=1.0):
    """Step 3: the motor voltages (eqs. 31, 37, 41; Γ3 where eq. 41 misprints Γ2).

    ``u = K2⁻¹(κ(τ̇_d - Γ3e3 - Bᵀe2 - ẑ2 - e3/(4σ)) + Rτ + K1ϖ)``; without
    ``adaptive`` the ESO estimate ẑ2 and the damping term are dropped
    (:func:`voltage_command` in components).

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
    R, K1, K2 = motor.diagonals
    feedback3 = error_feedback(components(e3), matrix_components(gains.matrix("Gamma3")),
                               transposed_product(matrix_components(robot.B_matrix),
                                                  components(e2)),
                               components(d_hat), adaptive, _scalar(gains.sigma))
    return stack(*voltage_command(components(tau), components(w), components(tau_d_dot),
                                  feedback3, _pair(R), _pair(K1), _pair(K2),
                                  _pair(rate_gain)))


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
    with_delta = delta_tilde is not None
    dt = components(delta_tilde) if with_delta else (0.0, 0.0)
    Wc = matrix_components(W) if with_delta else (0.0, 0.0, 0.0, 0.0)
    return lyapunov_components(components(e1), components(e2), components(e3), dt, Wc,
                               with_delta)
