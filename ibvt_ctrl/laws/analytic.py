"""ϖ̇_d and τ̇_d from the model and the estimates: ``derivative = "analytic"``.

The classic backstepping way (``docs/real-camera.md``, "Analytic derivatives"): the
derivatives the torque and voltage laws need are the time derivatives of the virtual
commands α1 = ϖ_d (step 1, eq. 39, with robust-eso's command limits) and α2 = τ_d (step 2,
eq. 40) along the controller's own model of the loop, with its estimates in place of what
it does not know::

    ṡ = Jϖ + m̂          (eq. 7; m̂ the estimate of the target's image motion: robust-eso's
                          η̂, the Kalman VSE's Φθ̂, none for the paper's designs)
    Ż = -Z ẏ / y         (the depth of the row, Z = λh/y)
    ϖ̇ = B(τ - C̄ϖ) + ε̂    (eq. 13 with the robot ESO's ε̂: model.robot.wheel_acceleration)
    δ̂̇                    (the adaptation law: eq. 19, or robust-eso's bounded one)
    ṡ_r                  (robust-eso's reference trajectory, when on)

with η̂, θ̂ and ε̂ held (the observers' models of a disturbance: constant). So no measured
signal is differenced: pixel noise reaches ϖ̇_d only through the point's and η̂'s values
in these expressions, not through (s[k] - s[k-1])/Ts.

The derivative of a command along this vector field f is its Lie derivative ∇α·f. For α1
it is written out (:func:`_wheel_command_rate`): the chain rule through J and Φ (eq. 3's
entries and the depth's rate), the compensation (the boundary layer's tanh and its scaled
width, or Φθ̂) and the command scale, each max() or min() on the branch where it is
attained (at a switch the derivative is one-sided). For α2, which contains ϖ̇_d, it is a
central difference along f, with h = :data:`ANALYTIC_STEP_S`::

    τ̇_d ≈ [α2(x + h f(x)) - α2(x - h f(x))] / (2h),

exact to O(h²): a truncation of about (hω)²/6 for a command that moves at the rate ω [1/s]
along the flow (1e-6 at 25 /s, robust-eso's layer and torque gains), a round-off of about
ε|τ_d|/h (1e-12 relative), so a run reproduces to the last digits as the other
derivative estimates do. ``tests/test_analytic.py`` checks both against the commands
evaluated along an accurately integrated trajectory of the flow.
"""
from __future__ import annotations

import numpy as np

from ..kernels import kernel
from ..model.robot import wheel_acceleration
from .backstepping import (
    COMPENSATION_SGN,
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

#: The step h of τ̇_d's central difference along the model's flow [s]: 1e-4 s (a hundredth
#: of a 10 ms frame) keeps the truncation (hω)²/6 at 1e-6 for ω = 25 /s and the round-off
#: ε/h at 1e-12.
ANALYTIC_STEP_S = 1e-4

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
    kernel). Returns ``e1, Φ, J, ϖ_d`` as :func:`wheel_speed_command`, and the command
    before the limits' scale and the scale (1 where they do not bind)."""
    ff = (-sr_dot[0], -sr_dot[1])
    if eta_on:
        ff = (eta[0] - sr_dot[0], eta[1] - sr_dot[1])
    e1, Phi, J, u = wheel_speed_command(s, sr, Z, lam, compensation, delta_hat, theta_hat,
                                        width, Gamma1, J_bar, ff, layer_gain)
    scale = command_scale(u, w_max)
    return e1, Phi, J, (u[0] * scale, u[1] * scale), u, scale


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
    eps = (0.0 * w[0], 0.0 * w[1])        # (ε̂ where the controller has the robot ESO)
    if observers:
        eps = (eps_hat[0] + eps[0], eps_hat[1] + eps[1])
    w_dot = wheel_acceleration(w[0], w[1], tau[0], tau[1], eps[0], eps[1], c, B)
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
def _ratio_rate(a, a_dot, Z, Z_dot):
    """d(a/Z)/dt."""
    return (a_dot * Z - a * Z_dot) / (Z * Z)


@kernel
def _reference_acceleration(sr, sr_dot, analytic):
    """s̈_r: the derivative of ṡ_r = sat_v(-k_r(s_r - s_d)) along ṡ_r (zero without the
    reference; the cap's branch where it is attained)."""
    if not analytic[8]:
        return (0.0 * sr[0], 0.0 * sr[1])
    gain, speed, sd = analytic[9], analytic[10], analytic[11]
    v1 = -gain * (sr[0] - sd[0])
    v2 = -gain * (sr[1] - sd[1])
    d1 = -gain * sr_dot[0]
    d2 = -gain * sr_dot[1]
    n = np.sqrt(v1 * v1 + v2 * v2)
    if n <= speed:
        return (d1, d2)
    proj = (v1 * d1 + v2 * d2) / (n * n)
    return (speed * (d1 - v1 * proj) / n, speed * (d2 - v2 * proj) / n)


@kernel
def _wheel_command_rate(s, Z, w, tau, delta_hat, sr, theta_hat, eta, eta_on, compensation,
                        eps_hat, observers, lam, width, layer_gain, Gamma1, J_bar, B, c,
                        w_max, analytic):
    """``(ϖ̇_d, f(x), e1, J, ϖ_d)`` at x: α1's derivative along the flow by the chain rule
    through eq. 7's J, Φ (eq. 3's entries), the compensation (the boundary layer's tanh and
    its scaled width, or Φθ̂) and the command scale, each on the branch of a max() or min()
    where it is attained (exact to round-off; ``tests/test_analytic.py``)."""
    sr_dot = _reference_rate(sr, analytic)
    e1, Phi, J, w_d, u, scale = virtual_wheel_command(
        s, Z, sr, sr_dot, delta_hat, theta_hat, eta, eta_on, compensation, lam, width,
        layer_gain, Gamma1, J_bar, w_max)
    flow = model_flow(s, Z, w, tau, delta_hat, e1, Phi, J, theta_hat, eta, eta_on,
                      compensation, eps_hat, observers, B, c, sr, analytic)
    s_dot, Z_dot, w_dot, d_dot, sr_dot = flow
    x, y = s[0], s[1]
    xd, yd = s_dot[0], s_dot[1]
    # eq. 3's entries and their rates: Φ = [[-x/Z, λ/Z], [-y/Z, 0]], T = [[x/Z, -(λ²+x²)/λ],
    # [y/Z, -xy/λ]]
    rx = _ratio_rate(x, xd, Z, Z_dot)
    ry = _ratio_rate(y, yd, Z, Z_dot)
    p11, p12, p21 = Phi[0], Phi[1], Phi[2]
    dp11, dp12, dp21 = -rx, -lam * Z_dot / (Z * Z), -ry
    dt11, dt12, dt21, dt22 = rx, -2.0 * x * xd / lam, ry, -(xd * y + x * yd) / lam
    dJ = (dt11 * J_bar[0] + dt12 * J_bar[2], dt11 * J_bar[1] + dt12 * J_bar[3],
          dt21 * J_bar[0] + dt22 * J_bar[2], dt21 * J_bar[1] + dt22 * J_bar[3])
    s_ddot_r = _reference_acceleration(sr, sr_dot, analytic)
    de1x = xd - sr_dot[0]
    de1y = yd - sr_dot[1]
    dd1 = Gamma1[0] * de1x + Gamma1[1] * de1y - s_ddot_r[0]
    dd2 = Gamma1[2] * de1x + Gamma1[3] * de1y - s_ddot_r[1]
    if compensation == COMPENSATION_THETA:
        dd1 = dd1 + (dp11 * theta_hat[0] + dp12 * theta_hat[1])
        dd2 = dd2 + dp21 * theta_hat[0]
    elif compensation == COMPENSATION_SGN:
        q1 = p11 * e1[0] + p21 * e1[1]
        q2 = p12 * e1[0]
        dq1 = dp11 * e1[0] + p11 * de1x + dp21 * e1[1] + p21 * de1y
        dq2 = dp12 * e1[0] + p12 * de1x
        w1 = width + 0.0 * q1
        w2 = width + 0.0 * q2
        dw1 = 0.0 * q1
        dw2 = 0.0 * q2
        if layer_gain > 0.0:       # the scaled widths (wheel_speed_command's), where attained
            floor = max(width, 1e-15)
            g1 = delta_hat[0] * (p11 * p11 + p21 * p21) / layer_gain
            g2 = delta_hat[1] * (p12 * p12) / layer_gain
            w1 = np.maximum(floor, g1)
            w2 = np.maximum(floor, g2)
            dw1 = (g1 > floor) * (d_dot[0] * (p11 * p11 + p21 * p21)
                                  + delta_hat[0] * 2.0 * (p11 * dp11 + p21 * dp21)) / layer_gain
            dw2 = (g2 > floor) * (d_dot[1] * (p12 * p12)
                                  + delta_hat[1] * 2.0 * (p12 * dp12)) / layer_gain
        th1 = np.tanh(q1 / w1)
        th2 = np.tanh(q2 / w2)
        if layer_gain <= 0.0 and width == 0.0:    # the exact sgn: its rate is zero a.e.
            th1 = np.sign(q1)
            th2 = np.sign(q2)
            k1 = 0.0 * q1
            k2 = 0.0 * q2
        else:
            k1 = (1.0 - th1 * th1) * (dq1 * w1 - q1 * dw1) / (w1 * w1)
            k2 = (1.0 - th2 * th2) * (dq2 * w2 - q2 * dw2) / (w2 * w2)
        c1 = th1 * delta_hat[0]
        c2 = th2 * delta_hat[1]
        dc1 = k1 * delta_hat[0] + th1 * d_dot[0]
        dc2 = k2 * delta_hat[1] + th2 * d_dot[1]
        dd1 = dd1 + (dp11 * c1 + p11 * dc1 + dp12 * c2 + p12 * dc2)
        dd2 = dd2 + (dp21 * c1 + p21 * dc1)
    # the unscaled command u = -J⁻¹ dem: J u = -dem, so u̇ = -J⁻¹(ḋem + J̇u)
    det = J[0] * J[3] - J[1] * J[2]
    r1 = dd1 + (dJ[0] * u[0] + dJ[1] * u[1])
    r2 = dd2 + (dJ[2] * u[0] + dJ[3] * u[1])
    du1 = -(J[3] * r1 - J[1] * r2) / det
    du2 = -(J[0] * r2 - J[2] * r1) / det
    # the command scale w_max/|u_k| (k the larger wheel) where it is below 1
    big1 = np.abs(u[0]) >= np.abs(u[1])
    lead = big1 * u[0] + (1.0 - big1) * u[1]
    dlead = big1 * du1 + (1.0 - big1) * du2
    scaled = scale < 1.0
    dscale = scaled * (-scale * dlead / (lead + (lead == 0.0)))
    rate = (dscale * u[0] + scale * du1, dscale * u[1] + scale * du2)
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
    """``(ϖ̇_d, τ̇_d)``: the derivatives of α1 (the chain rule) and α2 (a central
    difference) along the model's flow (a kernel, both channels; the module docstring). Arguments as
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

