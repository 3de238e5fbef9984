"""ϖ̇_d and τ̇_d from the model and the estimates: ``derivative = "analytic"``.

The classic backstepping way (``docs/real-camera.md``, "Analytic derivatives"): the
derivatives the torque and voltage laws need are the time derivatives of the virtual
commands α1 = ϖ_d (step 1, eq. 39, with robust-eso's command limits) and α2 = τ_d (step 2,
eq. 40) along the controller's own model of the loop, with its estimates in place of what
it does not know:

    ṡ = Jϖ + m̂          (eq. 7; m̂ the estimate of the target's image motion: robust-eso's
                          η̂, the Kalman VSE's Φθ̂, none for the paper's designs)
    Ż = -Z ẏ / y         (the depth of the row, Z = λh/y)
    ϖ̇ = B(τ - C̄ϖ) + ε̂    (eq. 13 with the robot ESO's ε̂, :func:`~ibvt_ctrl.model.robot.
                          wheel_acceleration`)
    δ̂̇                    (the adaptation law: eq. 19, or robust-eso's bounded one)
    ṡ_r                  (robust-eso's reference trajectory, when on)

with η̂, θ̂ and ε̂ held (the observers' models of a disturbance: constant). So no measured
signal is differenced: pixel noise reaches ϖ̇_d only through the point's and η̂'s values
in these expressions, not through (s[k] - s[k-1])/Ts.

The derivative of a command along this vector field f is its Lie derivative ∇α·f. Written
out by hand it is the chain rule through J, Φ, the depth, the boundary layer's tanh and
its scaled width, the projection and the command scale (the last three switch, where
the derivative is one-sided); here it is evaluated by a central difference along f,

    α̇ ≈ [α(x + h f(x)) - α(x - h f(x))] / (2h),     h = :data:`ANALYTIC_STEP_S`,

which is the exact derivative to O(h²) (truncation about (hω)²/6 for a command that moves
at the rate ω [1/s] along the flow: 1e-6 at 200 /s) away from a switch. τ̇_d differentiates
α2, which contains ϖ̇_d: a difference of differences, whose round-off is about
ε|ϖ_d|·|M̄|/h² (1e-7 N·m/s at ϖ_d = 10 rad/s). ``tests/test_analytic.py`` checks both
against the commands evaluated along an accurately integrated trajectory of the flow.
"""
from __future__ import annotations

from ..kernels import kernel
from ..model.robot import wheel_acceleration
from .backstepping import (
    COMPENSATION_THETA,
    bound_rate_components,
    error_feedback,
    torque_command,
    transposed_product,
    wheel_speed_command,
)
from .robust import bounded_rate, command_scale, reference_velocity

__all__ = ["ANALYTIC_STEP_S", "NO_ANALYTIC", "virtual_wheel_command", "model_flow",
           "analytic_rates"]

#: The step h of the central differences along the model's flow [s]: 2e-5 s keeps the
#: truncation (hω)²/6 below 1.7e-5 for a command moving at ω = 2500 /s (the paper's fixed
#: boundary layer at 100 px/s) and the nested difference's round-off ε/h² at 2.5e-7.
ANALYTIC_STEP_S = 2e-5

#: The ``analytic`` argument of :func:`~ibvt_ctrl.laws.parts.law.law_terms` of a
#: controller without analytic derivatives (the same types as an analytic one's).
NO_ANALYTIC = (False, 0.0, False, False, (0.0, 0.0, 0.0, 0.0), 0.0, 0.0, (0.0, 0.0),
               False, 0.0, 0.0, (0.0, 0.0))


@kernel
def virtual_wheel_command(s, Z, sr, sr_dot, delta_hat, theta_hat, eta, eta_on, compensation,
                          lam, width, layer_gain, Gamma1, J_bar, w_max):
    """α1: step 1's ϖ_d (eq. 39, :func:`~ibvt_ctrl.laws.backstepping.wheel_speed_command`)
    with the feed-forward ``η̂ - ṡ_r`` (``-ṡ_r`` without η̂) and robust-eso's command
    limits (:func:`~ibvt_ctrl.laws.robust.command_scale`; ``w_max = inf``: none) (a
    kernel). Returns ``e1, Φ, J, ϖ_d`` as :func:`wheel_speed_command`."""
    ff = (-sr_dot[0], -sr_dot[1])
    if eta_on:
        ff = (eta[0] - sr_dot[0], eta[1] - sr_dot[1])
    e1, Phi, J, w_d = wheel_speed_command(s, sr, Z, lam, compensation, delta_hat, theta_hat,
                                          width, Gamma1, J_bar, ff, layer_gain)
    scale = command_scale(w_d, w_max)
    return e1, Phi, J, (w_d[0] * scale, w_d[1] * scale)


@kernel
def _reference_rate(sr, analytic):
    """ṡ_r at ``sr`` (zero without the reference trajectory)."""
    if analytic[8]:
        return reference_velocity(sr, analytic[11], analytic[9], analytic[10])
    return (0.0 * sr[0], 0.0 * sr[1])


@kernel
def model_flow(s, Z, w, tau, delta_hat, e1, Phi, J, theta_hat, eta, eta_on, compensation,
               eps_hat, observers, B, c, sr, analytic):
    """The controller's model of the loop, ``f(x)`` for x = (s, Z, ϖ, δ̂, s_r) (a kernel;
    the module docstring): returns ``(ṡ, Ż, ϖ̇, δ̂̇, ṡ_r)``. ``e1, Φ, J`` at x (of
    :func:`virtual_wheel_command`); ``analytic`` the tuple of
    :func:`~ibvt_ctrl.laws.parts.analytic.analytic_priors`."""
    m1 = 0.0 * s[0]
    m2 = 0.0 * s[1]
    if eta_on:
        m1 = m1 + eta[0]
        m2 = m2 + eta[1]
    elif compensation == COMPENSATION_THETA:
        m1 = m1 + (Phi[0] * theta_hat[0] + Phi[1] * theta_hat[1])
        m2 = m2 + (Phi[2] * theta_hat[0] + Phi[3] * theta_hat[1])
    s_dot = (J[0] * w[0] + J[1] * w[1] + m1, J[2] * w[0] + J[3] * w[1] + m2)
    Z_dot = -Z * s_dot[1] / s[1]
    e1_ = (0.0 * w[0], 0.0 * w[1])
    if observers:
        e1_ = (eps_hat[0] + e1_[0], eps_hat[1] + e1_[1])
    w_dot = wheel_acceleration(w[0], w[1], tau[0], tau[1], e1_[0], e1_[1], c, B)
    d_dot = (0.0 * delta_hat[0], 0.0 * delta_hat[1])
    if analytic[2]:
        r1, r2 = bound_rate_components(Phi, e1, analytic[4])
        d_dot = (r1, r2)
        if analytic[3]:
            d_dot = bounded_rate(delta_hat, (r1, r2), e1, analytic[5], analytic[6],
                                 analytic[7])
    return s_dot, Z_dot, w_dot, d_dot, _reference_rate(sr, analytic)


@kernel
def _moved(s, Z, w, delta_hat, sr, flow, h):
    """x + h·f(x) for x = (s, Z, ϖ, δ̂, s_r)."""
    s_dot, Z_dot, w_dot, d_dot, sr_dot = flow
    return ((s[0] + h * s_dot[0], s[1] + h * s_dot[1]), Z + h * Z_dot,
            (w[0] + h * w_dot[0], w[1] + h * w_dot[1]),
            (delta_hat[0] + h * d_dot[0], delta_hat[1] + h * d_dot[1]),
            (sr[0] + h * sr_dot[0], sr[1] + h * sr_dot[1]))


@kernel
def _wheel_command_rate(s, Z, w, tau, delta_hat, sr, theta_hat, eta, eta_on, compensation,
                        eps_hat, observers, lam, width, layer_gain, Gamma1, J_bar, B, c,
                        w_max, analytic):
    """``(ϖ̇_d, f(x), e1, J, ϖ_d)`` at x: α1's central difference along the flow."""
    h = analytic[1]
    e1, Phi, J, w_d = virtual_wheel_command(
        s, Z, sr, _reference_rate(sr, analytic), delta_hat, theta_hat, eta, eta_on,
        compensation, lam, width, layer_gain, Gamma1, J_bar, w_max)
    flow = model_flow(s, Z, w, tau, delta_hat, e1, Phi, J, theta_hat, eta, eta_on,
                      compensation, eps_hat, observers, B, c, sr, analytic)
    sp, Zp, wp, dp, rp = _moved(s, Z, w, delta_hat, sr, flow, h)
    a = virtual_wheel_command(sp, Zp, rp, _reference_rate(rp, analytic), dp, theta_hat, eta,
                              eta_on, compensation, lam, width, layer_gain, Gamma1, J_bar,
                              w_max)[3]
    sm, Zm, wm, dm, rm = _moved(s, Z, w, delta_hat, sr, flow, -h)
    b = virtual_wheel_command(sm, Zm, rm, _reference_rate(rm, analytic), dm, theta_hat, eta,
                              eta_on, compensation, lam, width, layer_gain, Gamma1, J_bar,
                              w_max)[3]
    rate = ((a[0] - b[0]) / (2.0 * h), (a[1] - b[1]) / (2.0 * h))
    return rate, flow, e1, J, w_d


@kernel
def _torque_command_at(s, Z, w, tau, delta_hat, sr, theta_hat, eta, eta_on, compensation,
                       eps_hat, observers, lam, width, layer_gain, Gamma1, Gamma2, J_bar, M,
                       B, c, sigma, w_max, analytic):
    """α2 at x: step 2's τ_d (eq. 40) with this module's ϖ̇_d."""
    w_d_dot, flow, e1, J, w_d = _wheel_command_rate(
        s, Z, w, tau, delta_hat, sr, theta_hat, eta, eta_on, compensation, eps_hat,
        observers, lam, width, layer_gain, Gamma1, J_bar, B, c, w_max, analytic)
    e2 = (w[0] - w_d[0], w[1] - w_d[1])
    feedback2 = error_feedback(e2, Gamma2, transposed_product(J, e1), eps_hat, observers,
                               sigma)
    return torque_command(w, w_d_dot, feedback2, M, c)


@kernel
def analytic_rates(s, Z, w, tau, delta_hat, sr, theta_hat, eta, eta_on, compensation,
                   eps_hat, observers, lam, width, layer_gain, Gamma1, Gamma2, J_bar, M, B,
                   c, sigma, w_max, analytic):
    """``(ϖ̇_d, τ̇_d)``: the derivatives of α1 and α2 along the model's flow (a kernel,
    both channels; the module docstring). Arguments as
    :func:`~ibvt_ctrl.laws.parts.law.law_terms` names them; ``eps_hat`` the robot ESO's
    posterior ε̂ (held along the flow), ``analytic`` the tuple of
    :func:`~ibvt_ctrl.laws.parts.analytic.analytic_priors`."""
    h = analytic[1]
    w_d_dot, flow, e1, J, w_d = _wheel_command_rate(
        s, Z, w, tau, delta_hat, sr, theta_hat, eta, eta_on, compensation, eps_hat,
        observers, lam, width, layer_gain, Gamma1, J_bar, B, c, w_max, analytic)
    sp, Zp, wp, dp, rp = _moved(s, Z, w, delta_hat, sr, flow, h)
    a = _torque_command_at(sp, Zp, wp, tau, dp, rp, theta_hat, eta, eta_on, compensation,
                           eps_hat, observers, lam, width, layer_gain, Gamma1, Gamma2, J_bar,
                           M, B, c, sigma, w_max, analytic)
    sm, Zm, wm, dm, rm = _moved(s, Z, w, delta_hat, sr, flow, -h)
    b = _torque_command_at(sm, Zm, wm, tau, dm, rm, theta_hat, eta, eta_on, compensation,
                           eps_hat, observers, lam, width, layer_gain, Gamma1, Gamma2, J_bar,
                           M, B, c, sigma, w_max, analytic)
    return w_d_dot, ((a[0] - b[0]) / (2.0 * h), (a[1] - b[1]) / (2.0 * h))

