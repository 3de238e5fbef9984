"""The controller's evaluation and its sampled step, each written once (kernels).

:func:`law_terms` is one evaluation of the law (eqs. 15–19, 22, 24–41): the virtual
wheel-speed command, the torque command, the voltage law, the voltage limit and the known
terms the observers are told, with the sampled observers' corrections where they belong
in that order. :class:`~ibvt_ctrl.laws.controller.ControllerCore` calls it with numpy
arrays (continuous blocks, linearization, batch axes); :func:`controller_step` calls it
on one run.

:func:`controller_step` is one frame of a sampled controller: the Kalman VSE's correction
(if any), :func:`law_terms`, the output row, the check of the controller state and the
state update to the next frame (δ̂ by eq. 19, the VSE's prediction, the observers'
predictions, the derivative memories). The sampled loop (:mod:`ibvt_ctrl.sim.loop`,
compiled or run as Python) and the python-control sampled block
(:meth:`~ibvt_ctrl.laws.controller.ControllerCore.step`) both run it.

The controller enters as two flat vectors (:meth:`ControllerCore.kernel_vectors`):
integer flags and block offsets (:data:`CONTROLLER_FLAGS`; the offsets come from the
layout table :data:`~ibvt_ctrl.laws.layout.STATE_BLOCKS`) and floats
(:data:`CONTROLLER_VECTOR`). Their indices are module constants, which numba freezes
into the compiled code.
"""
from __future__ import annotations

import numpy as np

from ..kernels import kernel, layout_offsets
from ..model.camera import depth_of_row, jacobian_entries
from .backstepping import (
    COMPENSATION_NONE,
    COMPENSATION_SGN,
    COMPENSATION_THETA,
    bound_rate_components,
    error_feedback,
    lyapunov_components,
    observer_known_terms,
    torque_command,
    transposed_product,
    voltage_command,
    wheel_speed_command,
)
from .eso import eso_correct, eso_predict_current, eso_predict_linear
from .kalman import do_correct, do_predict, vse_correct_entries, vse_predict_entries
from .layout import STATE_BLOCK_NAMES
from .measurement import gate_rejects, latency_compensated_point, vse_innovation_distance
from .options import CONTROLLER_OUTPUTS
from .robust import (
    bounded_bound_step,
    bounded_rate,
    command_scale,
    reference_step,
    reference_velocity,
)

#: Outputs of every controller (``CONTROLLER_OUTPUTS``); the Kalman VSE adds four.
N_LAW_OUTPUTS = len(CONTROLLER_OUTPUTS)

__all__ = ["CONTROLLER_FLAGS", "CONTROLLER_VECTOR", "STEP_STATUS", "CORRECTION_NONE",
           "CORRECTION_ESO", "CORRECTION_KALMAN", "command_rate", "next_command_memory",
           "saturate", "bound_estimate_step", "observer_correction", "law_terms", "controller_step",
           "step_work_arrays"]

#: Integer vector of a controller: its parts, realization flags, the VSE dimension, and
#: the offset of each state block (``at_<block>``, -1 when absent).
CONTROLLER_FLAGS = ("bound_estimator", "disturbance_observers", "visual_kalman",
                    "kalman_observers", "eso_linear", "derivative_filter", "voltage_limited",
                    "lyapunov_with_delta", "vse_dim", "visual_observer", "bounded_adaptation",
                    "scaled_layer", "command_limits", "reference_trajectory",
                    "visual_compensation", "gated", "latency_frames", "gate_max_rejects",
                    "gate_predictor") + tuple(
                        f"at_{b}" for b in STATE_BLOCK_NAMES)
(F_BOUND, F_OBSERVERS, F_VSE, F_KALMAN_OBSERVERS, F_ESO_LINEAR, F_DERIV_FILTER,
 F_LIMITED, F_WITH_DELTA, F_VSE_DIM, F_VISUAL, F_BOUNDED, F_SCALED_LAYER, F_CMD_LIMITS,
 F_REFERENCE, F_VIS_FF, F_GATED, F_LATENCY, F_MAX_REJECTS, F_GATE_PREDICTOR,
 AT_DELTA_HAT, AT_S_REF, AT_S_HAT, AT_ETA_HAT, AT_VSE_X, AT_VSE_P, AT_X1_HAT, AT_EPS_HAT,
 AT_Z1_HAT, AT_D_HAT, AT_DO_COV, AT_W_MEM, AT_TAU_MEM, AT_GATE_COUNT, AT_G_HAT, AT_G_ETA,
 AT_W_HIST) = range(len(CONTROLLER_FLAGS))
assert CONTROLLER_FLAGS[AT_W_HIST] == "at_w_hist" and len(CONTROLLER_FLAGS) == 36
assert CONTROLLER_FLAGS[AT_S_HAT] == "at_s_hat" and CONTROLLER_FLAGS[F_REFERENCE] == (
    "reference_trajectory")

#: Float vector of a controller: (name, size) in order. The controller's model (camera,
#: robot, motor), its gains, the derived quantities (W⁻¹, κ, the observer gains) and the
#: true δ bound of the diagnostic V.
CONTROLLER_VECTOR = (
    ("lam", 1), ("h", 1), ("pixel_pitch", 1), ("J_bar", 4), ("M", 4), ("B", 4), ("c", 1),
    ("R", 2), ("K1", 2), ("K2", 2), ("Gamma1", 4), ("Gamma2", 4), ("Gamma3", 4), ("W", 4),
    ("W_inv", 4), ("sigma", 1), ("sgn_width", 1), ("kappa", 2), ("eso1_gains", 2),
    ("eso2_gains", 2), ("eso1_Ad", 4), ("eso1_Bd", 4), ("eso2_Ad", 4), ("eso2_Bd", 4),
    ("do1", 3), ("do2", 3), ("vse_q", 1), ("vse_r", 1), ("filter_rate", 1),
    ("voltage_limit", 1), ("delta_bound", 2), ("vis_gains", 2), ("vis_Ad", 4),
    ("vis_Bd", 4), ("delta_max", 2), ("leakage", 1), ("dead_zone", 1), ("ref_gain", 1),
    ("ref_speed", 1), ("w_max", 1), ("layer_gain", 1), ("gate", 1), ("gate_chi2", 1),
    ("gate_sigmas", 1), ("gate_forget", 1), ("gate_gains", 2))


VECTOR_OFFSETS, VECTOR_SIZE = layout_offsets(CONTROLLER_VECTOR)
(V_LAM, V_H, V_PITCH, V_JBAR, V_M, V_B, V_C, V_R, V_K1, V_K2, V_GAMMA1, V_GAMMA2, V_GAMMA3,
 V_W, V_W_INV, V_SIGMA, V_SGN_WIDTH, V_KAPPA, V_ESO1, V_ESO2, V_ESO1_AD, V_ESO1_BD,
 V_ESO2_AD, V_ESO2_BD, V_DO1, V_DO2, V_VSE_Q, V_VSE_R, V_FILTER_RATE, V_LIMIT,
 V_DELTA, V_VIS, V_VIS_AD, V_VIS_BD, V_DELTA_MAX, V_LEAKAGE, V_DEAD_ZONE, V_REF_GAIN,
 V_REF_SPEED, V_W_MAX, V_LAYER_GAIN, V_GATE, V_GATE_CHI2, V_GATE_SIGMAS, V_GATE_FORGET,
 V_GATE_GAINS) = (VECTOR_OFFSETS[name] for name, _ in CONTROLLER_VECTOR)

#: Status codes of :func:`controller_step` (0: fine), numbered as the loop's statuses.
STEP_STATUS = {4: "controller state not finite", 6: "J = T J̄ singular",
               7: "Kalman VSE estimate at or above the horizon"}

#: Observer corrections inside :func:`law_terms`: none (continuous time, or the ESOs'
#: predictor forms), the ESO current form, the Kalman disturbance observer.
CORRECTION_NONE, CORRECTION_ESO, CORRECTION_KALMAN = 0, 1, 2


# --------------------------------------------------------------------------- small kernels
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


@kernel
def _pair(v, i):
    return (v[i], v[i + 1])


@kernel
def _quad(v, i):
    return (v[i], v[i + 1], v[i + 2], v[i + 3])


# --------------------------------------------------------------------------- the law
@kernel
def observer_correction(x1, x2, y, cov, gains, correction):
    """A sampled observer's correction with this frame's measurement ``y`` of x1 (a
    kernel, both channels): none, the ESO current form (``gains = (l1, l2/Ts)``) or the
    Kalman disturbance observer (``gains = (r/Ts, -)``, covariance ``cov`` = ``(p11,
    p12, p22)`` per channel). Returns the posterior ``x̂1, x̂2, cov``."""
    if correction == CORRECTION_ESO:
        a1, b1 = eso_correct(x1[0], x2[0], y[0], gains[0], gains[1])
        a2, b2 = eso_correct(x1[1], x2[1], y[1], gains[0], gains[1])
        return (a1, a2), (b1, b2), cov
    if correction == CORRECTION_KALMAN:
        a1, b1, p11a, p12a, p22a = do_correct(x1[0], x2[0], y[0], cov[0][0], cov[1][0],
                                              cov[2][0], gains[0])
        a2, b2, p11b, p12b, p22b = do_correct(x1[1], x2[1], y[1], cov[0][1], cov[1][1],
                                              cov[2][1], gains[0])
        return (a1, a2), (b1, b2), ((p11a, p11b), (p12a, p12b), (p22a, p22b))
    return x1, x2, cov


@kernel
def law_terms(s, Z, w, tau, sr, sr_dot, delta_hat, theta_hat, v1, v2, x1, x2, z1, z2, cov1,
              cov2, w_mem, tau_mem, gain, compensation, observers, correction,
              vis_correction, vis_ff, lam, sgn_width, layer_gain,
              Gamma1, Gamma2, Gamma3, J_bar, M, c, B, R, K1, K2, kappa, sigma, vis, eso1, eso2,
              w_max, limit, limited):
    """One evaluation of the law, in components (a kernel; arrays broadcast).

    Parameters
    ----------
    s : 2 components
        Image point used by the law (measured, or the VSE's ŝ) [m].
    sr, sr_dot : 2 components
        The point the law tracks [m] (s_d, or robust-eso's reference s_r) and its
        velocity ṡ_r fed forward [m/s] (zero for s_d).
    Z : float
        Depth used by the law [m].
    w, tau : 2 components
        Measured wheel speeds [rad/s] and torques [N·m].
    delta_hat, theta_hat : 2 components
        δ̂ (eq. 18) and θ̂ (the VSE's feed-forward) [m/s]; ``compensation`` picks one.
    v1, v2 : 2 components
        The visual observer's ŝ [m] and η̂ [m/s] (priors in sampled time; zero without
        it), corrected by ``vis_correction`` with gains ``vis``; η̂ is fed forward with
        ``vis_ff`` (robust-eso's visual observer; not the gated path's predictor alone).
    x1, x2, z1, z2 : 2 components
        Observer states (priors in sampled time; ignored without ``observers``).
    cov1, cov2 : 3 × 2 components
        Kalman disturbance observers' ``(p11, p12, p22)`` per channel.
    w_mem, tau_mem : 2 components
        Memories of the derivative estimates; ``gain`` turns ``command - memory`` into
        the derivative (:func:`command_rate`).
    compensation : int
        ``COMPENSATION_NONE``, ``_SGN`` (eq. 18) or ``_THETA``.
    observers : bool
        ESOs' estimates and the σ terms in the law (eqs. 27, 29, 37).
    correction : int
        :data:`CORRECTION_NONE`, ``_ESO`` (current form: ``eso1``/``eso2`` = ``(l1,
        l2/Ts)``) or ``_KALMAN`` (``eso1``/``eso2`` = ``(r/Ts, ...)``).
    lam, sgn_width, Gamma1..3, J_bar, M, c, B, R, K1, K2, kappa, sigma
        The controller's model and gains (matrices row-major, motor values per channel).
    limit, limited : float, bool
        The voltage limit [V] and whether it applies.

    Returns
    -------
    tuple
        ``(e1, Φ, J, ϖ_d, ϖ̇_d, e2, x̂1, x̂2, cov1, τ_d, τ̇_d, e3, ẑ1, ẑ2, cov2, u_cmd, u,
        known1, known2, ŝ, η̂)``, the observer entries posterior where corrected; e1 is
        ``s - sr``. J is not checked: a caller tests ``det J = 0``.
    """
    v1, v2, _ = observer_correction(v1, v2, s, ((0.0, 0.0),) * 3, vis, vis_correction)
    ff = (-sr_dot[0], -sr_dot[1])
    if vis_ff:
        ff = (v2[0] - sr_dot[0], v2[1] - sr_dot[1])
    e1, Phi, J, w_d = wheel_speed_command(s, sr, Z, lam, compensation, delta_hat, theta_hat,
                                          sgn_width, Gamma1, J_bar, ff, layer_gain)
    scale = command_scale(w_d, w_max)    # robust-eso's command limits (1 without them)
    w_d = (w_d[0] * scale, w_d[1] * scale)
    e2 = (w[0] - w_d[0], w[1] - w_d[1])
    w_d_dot = (command_rate(w_d[0], w_mem[0], gain), command_rate(w_d[1], w_mem[1], gain))
    x1, x2, cov1 = observer_correction(x1, x2, e2, cov1, eso1, correction)
    feedback2 = error_feedback(e2, Gamma2, transposed_product(J, e1), x2, observers, sigma)
    tau_d = torque_command(w, w_d_dot, feedback2, M, c)
    e3 = (tau[0] - tau_d[0], tau[1] - tau_d[1])
    tau_d_dot = (command_rate(tau_d[0], tau_mem[0], gain),
                 command_rate(tau_d[1], tau_mem[1], gain))
    z1, z2, cov2 = observer_correction(z1, z2, e3, cov2, eso2, correction)
    feedback3 = error_feedback(e3, Gamma3, transposed_product(B, e2), z2, observers, sigma)
    u_cmd = voltage_command(tau, w, tau_d_dot, feedback3, R, K1, K2, kappa)
    if limited:
        u = (saturate(u_cmd[0], limit), saturate(u_cmd[1], limit))
    else:
        u = u_cmd
    known1, known2 = observer_known_terms(feedback2, feedback3, e3, B, u, u_cmd, K2, kappa)
    return (e1, Phi, J, w_d, w_d_dot, e2, x1, x2, cov1, tau_d, tau_d_dot, e3, z1, z2, cov2,
            u_cmd, u, known1, known2, v1, v2)


# --------------------------------------------------------------------------- the step
@kernel
def step_work_arrays(flags):
    """The work arrays of :func:`controller_step` for a controller's ``flags`` (a kernel):
    the Kalman VSE's state and covariance (size 1 without the VSE)."""
    n = max(flags[F_VSE_DIM], 1)
    return np.zeros(n), np.zeros((n, n))


@kernel
def controller_step(xc, s, Z, w, tau, sd, image, elapsed, dt_next, keep, last, flags, cv,
                    out, vse_x, vse_P):
    """One frame of a sampled controller (a kernel, one run).

    Parameters
    ----------
    xc : ndarray (n_c,)
        Controller state at this frame (its layout); overwritten by the state at the next
        frame unless ``last``.
    s : 2 components
        Measured image point [m] (the last usable one on a frame without an image).
    Z : float
        Measured depth [m].
    w, tau, sd : 2 components
        Wheel speeds [rad/s], torques [N·m], desired image point [m].
    image : bool
        This frame carries a usable image (the Kalman VSE corrects only then).
    elapsed : float
        Time since the previous frame [s] (the backward difference; the period at the
        first frame).
    dt_next : float
        Time to the next frame [s].
    keep : float
        ``exp(-dt_next/T_f)`` of the command filter (unused for the backward difference).
    last : bool
        The last frame: outputs only, no state update.
    flags, cv : ndarray
        :meth:`~ibvt_ctrl.laws.controller.ControllerCore.kernel_vectors`.
    out : ndarray (n_outputs,)
        Out: the output row (``ControllerCore.output_names``).
    vse_x, vse_P : ndarray (n,), (n, n)
        Work arrays of the Kalman VSE's state dimension n (:func:`step_work_arrays`;
        unused without the VSE), allocated once per run by the caller.

    Returns
    -------
    int
        0, or a code of :data:`STEP_STATUS` (the state is then left as it was).
    """
    bound = flags[F_BOUND] == 1
    observers = flags[F_OBSERVERS] == 1
    vse = flags[F_VSE] == 1
    kalman_obs = flags[F_KALMAN_OBSERVERS] == 1
    eso_linear = flags[F_ESO_LINEAR] == 1
    deriv_filter = flags[F_DERIV_FILTER] == 1
    visual = flags[F_VISUAL] == 1
    reference = flags[F_REFERENCE] == 1
    lam = cv[V_LAM]
    J_bar = _quad(cv, V_JBAR)
    zero2 = (0.0, 0.0)
    delta = zero2
    if bound:
        delta = _pair(xc, flags[AT_DELTA_HAT])
    # ---- robust-eso: the reference s_r the law tracks, the visual observer's prior
    sr = (sd[0], sd[1])
    sr_dot = zero2
    if reference:
        sr = _pair(xc, flags[AT_S_REF])
        sr_dot = reference_velocity(sr, sd, cv[V_REF_GAIN], cv[V_REF_SPEED])
    v1 = v2 = zero2
    if visual:
        v1 = _pair(xc, flags[AT_S_HAT])
        v2 = _pair(xc, flags[AT_ETA_HAT])
    n_v = flags[F_VSE_DIM]
    xv = vse_x
    Pv = vse_P
    if vse:                              # the Kalman VSE's prior
        a = flags[AT_VSE_X]
        b = flags[AT_VSE_P]
        for i in range(n_v):
            xv[i] = xc[a + i]
            for j in range(n_v):
                Pv[i, j] = xc[b + n_v * i + j]
    # ---- the measurement path (laws/measurement.py): the known latency, then the gate
    predictor = flags[F_GATE_PREDICTOR] == 1
    g1 = g2 = zero2
    if predictor:                        # the gate's own predictor: prior ĝ, its η̂
        g1 = _pair(xc, flags[AT_G_HAT])
        g2 = _pair(xc, flags[AT_G_ETA])
    sm = (s[0], s[1])
    Zm = Z
    n_lat = flags[F_LATENCY]
    if n_lat > 0 and image:
        motion = zero2                   # the controller's own target-motion estimate
        if predictor:                    # the measurement path's own estimate
            motion = g2
        elif visual:
            motion = v2
        elif vse:
            pm = jacobian_entries(s[0], s[1], Z, lam, J_bar)
            motion = (pm[0] * xv[2] + pm[1] * xv[3], pm[2] * xv[2])
        aw = flags[AT_W_HIST]
        sm = latency_compensated_point(sm, Z, lam, J_bar, xc[aw:aw + 3 * n_lat], n_lat,
                                       motion)
        if sm[1] > 0.0 and np.isfinite(sm[0]) and np.isfinite(sm[1]):
            Zm = depth_of_row(sm[1], lam, cv[V_H])
        else:                            # predicted past the horizon: no usable image
            image = False
            sm = (s[0], s[1])
    gated = flags[F_GATED] == 1
    count = 0.0
    scale2 = 0.0
    gap = 0.0
    if gated:
        count = xc[flags[AT_GATE_COUNT]]
        scale2 = xc[flags[AT_GATE_COUNT] + 1]       # σ̂² of the accepted innovations [m²]
        gap = xc[flags[AT_GATE_COUNT] + 2]          # frames since the last accepted image
        # The gate widens with the frames the predictor has run open loop (lost or
        # rejected), as the Kalman VSE's P grows while it predicts.
        widen = 1.0 + gap
        if image:
            nu = (sm[0] - g1[0], sm[1] - g1[1])
            if vse:     # χ² on its own innovation, scaled by the mean NIS it has seen
                d2 = vse_innovation_distance(xv, Pv, sm[0], sm[1], cv[V_VSE_R])
                reject = d2 > cv[V_GATE_CHI2] * max(1.0, scale2)      # (P has grown)
                stat = 0.5 * d2                          # NIS per degree of freedom
            else:       # per coordinate against max(gate, k σ̂) of its own innovations
                reject = gate_rejects(nu, widen * max(cv[V_GATE], cv[V_GATE_SIGMAS]
                                                      * np.sqrt(scale2)))
                stat = 0.5 * (nu[0] * nu[0] + nu[1] * nu[1])
            if reject and count < flags[F_MAX_REJECTS]:
                image = False
                count = count + 1.0
            else:                        # accepted (after max_rejects: corrected as usual,
                count = 0.0              # so that the predictor learns the motion it missed)
                a_f = cv[V_GATE_FORGET]
                if gap == 0.0:           # (an innovation after a gap is not a one-frame one)
                    scale2 = (1.0 - a_f) * scale2 + a_f * stat
        if predictor:
            if image:                    # corrected with the accepted point
                ga, gb = eso_correct(g1[0], g2[0], sm[0], cv[V_GATE_GAINS], cv[V_GATE_GAINS + 1])
                gc, gd = eso_correct(g1[1], g2[1], sm[1], cv[V_GATE_GAINS], cv[V_GATE_GAINS + 1])
                g1 = (ga, gc)
                g2 = (gb, gd)
            elif gap < flags[F_MAX_REJECTS]:     # the prediction, in place of a missing point
                sm = g1                  # (through a longer gap: the held image, as raw)
            if g1[1] > 0.0:              # the depth from the filtered ŷ
                Zm = depth_of_row(g1[1], lam, cv[V_H])
    vis_correction = CORRECTION_NONE
    if visual and image and not eso_linear:
        vis_correction = CORRECTION_ESO
    vis_ff = flags[F_VIS_FF] == 1
    # ---- the Kalman VSE's correction: the law then uses ŝ, Z(ŷ) and θ̂
    s_law = sm
    Z_law = Zm
    theta_hat = zero2
    compensation = COMPENSATION_SGN if bound else COMPENSATION_NONE
    if vse:
        if image:
            vse_correct_entries(xv, Pv, sm[0], sm[1], cv[V_VSE_R])
        if not (np.isfinite(xv[0]) and np.isfinite(xv[1]) and xv[1] > 0.0):
            return 7
        s_law = (xv[0], xv[1])
        Z_law = depth_of_row(xv[1], lam, cv[V_H])
        theta_hat = (xv[2], xv[3])
        compensation = COMPENSATION_THETA
    # ---- observers and memories
    x1 = x2 = z1 = z2 = zero2
    if observers:
        x1 = _pair(xc, flags[AT_X1_HAT])
        x2 = _pair(xc, flags[AT_EPS_HAT])
        z1 = _pair(xc, flags[AT_Z1_HAT])
        z2 = _pair(xc, flags[AT_D_HAT])
    cov1 = cov2 = (zero2, zero2, zero2)
    if kalman_obs:
        o = flags[AT_DO_COV]
        cov1 = (_pair(xc, o), _pair(xc, o + 2), _pair(xc, o + 4))
        cov2 = (_pair(xc, o + 6), _pair(xc, o + 8), _pair(xc, o + 10))
    w_mem = _pair(xc, flags[AT_W_MEM])
    tau_mem = _pair(xc, flags[AT_TAU_MEM])
    gain = cv[V_FILTER_RATE] if deriv_filter else 1.0 / elapsed
    correction = CORRECTION_NONE
    if observers and not eso_linear:
        correction = CORRECTION_KALMAN if kalman_obs else CORRECTION_ESO
    gains1 = _pair(cv, V_ESO1)          # ESO current form: (l1, l2/Ts)
    gains2 = _pair(cv, V_ESO2)
    if kalman_obs:                      # Kalman observers: (r/Ts, -)
        gains1 = (cv[V_DO1], 0.0)
        gains2 = (cv[V_DO2], 0.0)
    kappa = _pair(cv, V_KAPPA)
    w_max = np.inf
    if flags[F_CMD_LIMITS] == 1:
        w_max = cv[V_W_MAX]
    layer_gain = 0.0
    if flags[F_SCALED_LAYER] == 1:
        layer_gain = cv[V_LAYER_GAIN]
    B = _quad(cv, V_B)
    sigma = cv[V_SIGMA]
    (e1, Phi, J, w_d, w_d_dot, e2, x1, x2, cov1, tau_d, tau_d_dot, e3, z1, z2, cov2, u_cmd, u,
     known1, known2, v1, v2) = law_terms(
        s_law, Z_law, w, tau, sr, sr_dot, delta, theta_hat, v1, v2, x1, x2, z1, z2, cov1,
        cov2, w_mem, tau_mem, gain, compensation, observers, correction, vis_correction,
        vis_ff, lam, cv[V_SGN_WIDTH], layer_gain, _quad(cv, V_GAMMA1), _quad(cv, V_GAMMA2),
        _quad(cv, V_GAMMA3), J_bar,
        _quad(cv, V_M), cv[V_C], B, _pair(cv, V_R), _pair(cv, V_K1), _pair(cv, V_K2), kappa,
        sigma, _pair(cv, V_VIS), gains1, gains2, w_max, cv[V_LIMIT], flags[F_LIMITED] == 1)
    if J[0] * J[3] - J[1] * J[2] == 0.0:   # numpy's solve raises here
        return 6
    # ---- outputs, in the order of CONTROLLER_OUTPUTS (then VSE_OUTPUTS)
    dtil = zero2
    with_delta = flags[F_WITH_DELTA] == 1
    if with_delta:
        dtil = (cv[V_DELTA] - delta[0], cv[V_DELTA + 1] - delta[1])
    V = lyapunov_components(e1, e2, e3, dtil, _quad(cv, V_W), with_delta)
    pitch = cv[V_PITCH]
    # the tracking error s - s_d (e1 of the law is s - s_r under a reference trajectory)
    row = (u[0], u[1], (s_law[0] - sd[0]) / pitch, (s_law[1] - sd[1]) / pitch, e2[0], e2[1],
           e3[0], e3[1],
           delta[0], delta[1], x2[0], x2[1], kappa[0] * z2[0], kappa[1] * z2[1], V,
           u_cmd[0], u_cmd[1])
    for i in range(N_LAW_OUTPUTS):
        out[i] = row[i]
    if vse:                                  # VSE_OUTPUTS
        out[N_LAW_OUTPUTS] = xv[2]
        out[N_LAW_OUTPUTS + 1] = xv[3]
        out[N_LAW_OUTPUTS + 2] = xv[0] / pitch
        out[N_LAW_OUTPUTS + 3] = xv[1] / pitch
    if last:
        return 0
    for i in range(xc.shape[0]):
        if not np.isfinite(xc[i]):
            return 4
    # ---- the state at the next frame
    am = flags[AT_W_MEM]
    at = flags[AT_TAU_MEM]
    for ch in range(2):
        xc[am + ch] = next_command_memory(w_d[ch], w_mem[ch], keep, deriv_filter)
        xc[at + ch] = next_command_memory(tau_d[ch], tau_mem[ch], keep, deriv_filter)
    if gated:
        xc[flags[AT_GATE_COUNT]] = count
        xc[flags[AT_GATE_COUNT] + 1] = scale2
        xc[flags[AT_GATE_COUNT] + 2] = 0.0 if image else gap + 1.0
    if predictor:                        # the gate's predictor to the next frame
        known_g = (J[0] * w[0] + J[1] * w[1], J[2] * w[0] + J[3] * w[1])
        ag = flags[AT_G_HAT]
        bg = flags[AT_G_ETA]
        # Through a long gap (more frames than max_rejects without an image) the target's
        # motion estimate η̂ is not extrapolated: the prediction follows the robot's own
        # motion Jϖ, which is measured, and η̂ waits for the next image.
        eta_w = 1.0 if gap < flags[F_MAX_REJECTS] else 0.0
        for ch in range(2):
            pa, pb = eso_predict_current(g1[ch], eta_w * g2[ch], known_g[ch], dt_next)
            pb = g2[ch]
            xc[ag + ch] = pa
            xc[bg + ch] = pb
    if n_lat > 0:                        # the last N frames' wheel speeds, oldest first
        aw = flags[AT_W_HIST]
        for i in range(3 * (n_lat - 1)):
            xc[aw + i] = xc[aw + i + 3]
        xc[aw + 3 * (n_lat - 1)] = w[0]
        xc[aw + 3 * (n_lat - 1) + 1] = w[1]
        xc[aw + 3 * (n_lat - 1) + 2] = dt_next
    if bound:
        r1, r2 = bound_rate_components(Phi, e1, _quad(cv, V_W_INV))
        ad = flags[AT_DELTA_HAT]
        if flags[F_BOUNDED] == 1:
            dmax = _pair(cv, V_DELTA_MAX)
            r1, r2 = bounded_rate(delta, (r1, r2), e1, cv[V_DEAD_ZONE], cv[V_LEAKAGE], dmax)
            xc[ad] = bounded_bound_step(delta[0], r1, dt_next, dmax[0])
            xc[ad + 1] = bounded_bound_step(delta[1], r2, dt_next, dmax[1])
        else:
            xc[ad] = bound_estimate_step(delta[0], r1, dt_next)
            xc[ad + 1] = bound_estimate_step(delta[1], r2, dt_next)
    if reference:
        a = flags[AT_S_REF]
        r1, r2 = reference_step(sr, sr_dot, dt_next)
        xc[a] = r1
        xc[a + 1] = r2
    if visual:
        known_v = (J[0] * w[0] + J[1] * w[1], J[2] * w[0] + J[3] * w[1])     # Jϖ (eq. 7)
        if eso_linear and image:
            p1, q1 = eso_predict_linear(v1[0], v2[0], s_law[0], known_v[0],
                                        _quad(cv, V_VIS_AD), _quad(cv, V_VIS_BD))
            p2, q2 = eso_predict_linear(v1[1], v2[1], s_law[1], known_v[1],
                                        _quad(cv, V_VIS_AD), _quad(cv, V_VIS_BD))
        else:       # the current form, or a frame without an image: no measurement
            # enters, the ESO predicts open loop (ŝ += Δt(Jϖ + η̂), η̂ held)
            p1, q1 = eso_predict_current(v1[0], v2[0], known_v[0], dt_next)
            p2, q2 = eso_predict_current(v1[1], v2[1], known_v[1], dt_next)
        a = flags[AT_S_HAT]
        b = flags[AT_ETA_HAT]
        xc[a] = p1
        xc[a + 1] = p2
        xc[b] = q1
        xc[b + 1] = q2
    if vse:
        vse_predict_entries(xv, Pv, w[0], w[1], dt_next, cv[V_VSE_Q], lam, cv[V_H], J_bar)
        a = flags[AT_VSE_X]
        b = flags[AT_VSE_P]
        for i in range(n_v):
            xc[a + i] = xv[i]
            for j in range(n_v):
                xc[b + n_v * i + j] = Pv[i, j]
    if not observers:
        return 0
    ax1 = flags[AT_X1_HAT]
    ax2 = flags[AT_EPS_HAT]
    az1 = flags[AT_Z1_HAT]
    az2 = flags[AT_D_HAT]
    for ch in range(2):
        if kalman_obs:
            o = flags[AT_DO_COV]
            a1, b1, p11, p12, p22 = do_predict(x1[ch], x2[ch], known1[ch], cov1[0][ch],
                                               cov1[1][ch], cov1[2][ch], cv[V_DO1 + 1],
                                               cv[V_DO1 + 2], dt_next)
            xc[o + ch] = p11
            xc[o + 2 + ch] = p12
            xc[o + 4 + ch] = p22
            a2, b2, p11, p12, p22 = do_predict(z1[ch], z2[ch], known2[ch], cov2[0][ch],
                                               cov2[1][ch], cov2[2][ch], cv[V_DO2 + 1],
                                               cv[V_DO2 + 2], dt_next)
            xc[o + 6 + ch] = p11
            xc[o + 8 + ch] = p12
            xc[o + 10 + ch] = p22
        elif eso_linear:
            a1, b1 = eso_predict_linear(x1[ch], x2[ch], e2[ch], known1[ch],
                                        _quad(cv, V_ESO1_AD), _quad(cv, V_ESO1_BD))
            a2, b2 = eso_predict_linear(z1[ch], z2[ch], e3[ch], known2[ch],
                                        _quad(cv, V_ESO2_AD), _quad(cv, V_ESO2_BD))
        else:
            a1, b1 = eso_predict_current(x1[ch], x2[ch], known1[ch], dt_next)
            a2, b2 = eso_predict_current(z1[ch], z2[ch], known2[ch], dt_next)
        xc[ax1 + ch] = a1
        xc[ax2 + ch] = b1
        xc[az1 + ch] = a2
        xc[az2 + ch] = b2
    return 0
