"""The sampled-data closed loop as one kernel, compiled by numba for the fast engines.

:func:`sampled_loop` is the loop of the ``"sampled"`` engine (:mod:`.engines`) for the
ideal camera: at each camera frame the sample check, the controller of
:class:`~ibvt_ctrl.laws.controller.ControllerCore` (``"adaptive-eso"`` or
``"backstepping"``, every :class:`~ibvt_ctrl.laws.controller.ControllerOptions`), its
state update, and ``n_sub`` classical RK4 steps of the plant with the voltages held. It
is written with the kernels of the model (:func:`~ibvt_ctrl.model.plant.plant_derivative`)
and of the law (:mod:`ibvt_ctrl.laws.backstepping`, :mod:`ibvt_ctrl.laws.eso`), so no
equation is restated here; what it adds is the order of the steps, which is the order of
``ControllerCore.evaluate`` / ``next_state`` and of the sampled engine's loop. The
engines run its compiled version (:func:`ibvt_ctrl.kernels.compiled`); run as plain
Python it is the reference the compiled code is tested against.

The controller enters as two flat vectors built from a ``ControllerCore`` by
:func:`controller_vectors` (so the derived quantities, W⁻¹, κ, the ESO gains, come from
the core itself): integer flags (:data:`CONTROLLER_FLAGS`) and floats
(:data:`CONTROLLER_VECTOR`).

A run that fails stops at once and reports a status code (:data:`STATUS_NAMES`), the
sample, the substep and the state there; :func:`failure_exception` turns that into the
exception the numpy sampled engine raises, by re-running the failing check in numpy.
"""
from __future__ import annotations

import numpy as np

from ..kernels import kernel, prange
from ..laws.backstepping import (COMPENSATION_NONE, COMPENSATION_SGN, bound_rate_components,
                                 lyapunov_components, observer_known_terms, torque_command,
                                 voltage_command, wheel_speed_command)
from ..laws.controller import (CONTROLLER_OUTPUTS, bound_estimate_step, command_rate,
                               next_command_memory, saturate)
from ..laws.eso import eso_correct, eso_predict_current, eso_predict_linear
from ..model.camera import depth_of_row
from ..model.plant import plant_derivative, world_plant_derivative
from .integrators import rk4_stage_point, rk4_update

__all__ = ["CONTROLLER_FLAGS", "CONTROLLER_VECTOR", "STATUS_NAMES", "controller_vectors",
           "sample_status", "sampled_loop", "batch_loop", "N_OUTPUTS"]

#: Integer flags of the controller: δ̂ and the sgn·δ̂ term; ESOs and σ terms; ESO form
#: (0 current, 1 zoh/euler); derivative estimate (0 backward, 1 filter); voltage limit;
#: the δ̃ term of V (the true bound known).
CONTROLLER_FLAGS = ("bound", "adaptive", "eso_linear", "deriv_filter", "has_limit",
                    "with_delta")

_F = {name: i for i, name in enumerate(CONTROLLER_FLAGS)}


def _layout(entries):
    index, k = {}, 0
    for name, size in entries:
        index[name] = k
        k += size
    return index, k


#: Float vector of the controller: (name, size) in order.
CONTROLLER_VECTOR = (
    ("lam", 1), ("h", 1), ("pixel_pitch", 1), ("J_bar", 4), ("M", 4), ("B", 4), ("c", 1),
    ("R", 2), ("K1", 2), ("K2", 2), ("Gamma1", 4), ("Gamma2", 4), ("Gamma3", 4), ("W", 4),
    ("W_inv", 4), ("sigma", 1), ("width", 1), ("kappa", 2), ("eso1_l1", 1),
    ("eso1_l2_per_s", 1), ("eso2_l1", 1), ("eso2_l2_per_s", 1), ("Ad1", 4), ("Bd1", 4),
    ("Ad2", 4), ("Bd2", 4), ("deriv_gain", 1), ("keep", 1), ("limit", 1), ("delta", 2))
_C, _NC = _layout(CONTROLLER_VECTOR)

#: Number of controller outputs (``CONTROLLER_OUTPUTS``; the loop writes them in that order).
N_OUTPUTS = len(CONTROLLER_OUTPUTS)

#: Status codes of a run.
STATUS_NAMES = ("ok", "state not finite", "image point beyond the divergence limit",
                "target lost", "controller state not finite", "between samples",
                "J = T J̄ singular")

# Indices into the float vector (module constants: numba freezes them into the code).
_LAM, _H, _PITCH, _JB, _M, _B, _CC = (_C[k] for k in ("lam", "h", "pixel_pitch", "J_bar", "M",
                                                       "B", "c"))
_R, _K1, _K2, _G1, _G2, _G3, _W, _WI = (_C[k] for k in ("R", "K1", "K2", "Gamma1", "Gamma2",
                                                         "Gamma3", "W", "W_inv"))
_SIG, _WID, _KAP, _E1L1, _E1L2, _E2L1, _E2L2 = (_C[k] for k in (
    "sigma", "width", "kappa", "eso1_l1", "eso1_l2_per_s", "eso2_l1", "eso2_l2_per_s"))
_AD1, _BD1, _AD2, _BD2, _DG, _KEEP, _LIM, _DEL = (_C[k] for k in (
    "Ad1", "Bd1", "Ad2", "Bd2", "deriv_gain", "keep", "limit", "delta"))


def controller_vectors(core):
    """The flags and floats of :func:`sampled_loop` for a sampled ``ControllerCore``.

    Raises
    ------
    ValueError
        ``core`` is continuous, or the Kalman VSE controller (filterpy, not compiled).
    """
    if not core.sampled:
        raise ValueError(f"controller {core.name!r} is continuous; the compiled loop runs "
                         f"a sampled controller (ControllerOptions(period=...))")
    if core.vse:
        raise ValueError(f"controller {core.name!r}: its Kalman filter (filterpy) is not "
                         f"compiled; use the numpy backend")
    p, g, o = core.params, core.params.gains, core.options
    flags = np.zeros(len(CONTROLLER_FLAGS), dtype=np.int64)
    flags[_F["bound"]] = core.bound
    flags[_F["adaptive"]] = core.adaptive
    flags[_F["deriv_filter"]] = core.derivative_estimate == "filter"
    flags[_F["has_limit"]] = o.voltage_limit is not None
    flags[_F["with_delta"]] = core.bound and core.delta_bound is not None
    v = np.zeros(_NC)

    def put(name, value):
        a = np.ravel(np.asarray(value, dtype=float))
        size = dict(CONTROLLER_VECTOR)[name]
        v[_C[name]:_C[name] + size] = np.broadcast_to(a, (size,)) if a.size == 1 else a

    put("lam", p.camera.focal_length)
    put("h", p.camera.height)
    put("pixel_pitch", p.camera.pixel_pitch)
    put("J_bar", p.robot.J_bar_matrix)
    put("M", p.robot.M_matrix)
    put("B", p.robot.B_matrix)
    put("c", p.robot.coriolis_coeff)
    R, K1, K2 = p.motor.diagonals
    put("R", R)
    put("K1", K1)
    put("K2", K2)
    for name in ("Gamma1", "Gamma2", "Gamma3", "W"):
        put(name, g.matrix(name))
    put("W_inv", core._W_inv)
    put("sigma", g.sigma)
    put("width", g.sgn_boundary_layer)
    put("kappa", core._rate_gain)
    if core.adaptive:
        e1, e2 = core._eso1, core._eso2
        flags[_F["eso_linear"]] = e1.form != "current"
        put("eso1_l1", e1.l1)
        put("eso1_l2_per_s", e1.l2 / e1.period)
        put("eso2_l1", e2.l1)
        put("eso2_l2_per_s", e2.l2 / e2.period)
        put("Ad1", e1.Ad)
        put("Bd1", e1.Bd)
        put("Ad2", e2.Ad)
        put("Bd2", e2.Bd)
    put("deriv_gain", core._deriv_gain(None))
    put("keep", core._memory_keep(o.period))
    put("limit", np.inf if o.voltage_limit is None else o.voltage_limit)
    if core.delta_bound is not None:
        put("delta", core.delta_bound)
    return flags, v


# --------------------------------------------------------------------------- kernels
@kernel
def _vec(v, i):
    return v[i], v[i + 1]


@kernel
def _mat(v, i):
    return v[i], v[i + 1], v[i + 2], v[i + 3]


@kernel
def _stage(x, u, exo, q, prm, world, out):
    """Plant (and pose) derivative at ``x`` into ``out``."""
    if world:
        d9 = world_plant_derivative(x, u, exo, q, prm)
        for i in range(9):
            out[i] = d9[i]
    else:
        d6 = plant_derivative(x, u, exo, prm)
        for i in range(6):
            out[i] = d6[i]


@kernel
def _stage_ok(x, u, exo, q, world):
    """The numpy plant right-hand side would accept this stage: everything finite, y > 0."""
    total = u[0] + u[1]
    for i in range(x.shape[0]):
        total += x[i]
    for i in range(6):
        total += exo[i]
    if world:
        total += q[0] + q[1]
    return np.isfinite(total) and x[1] > 0.0


@kernel
def sample_status(x, fov, half_x, half_y, factor):
    """What a sample state ``x`` violates, as a status code (:data:`STATUS_NAMES`): 1 not
    finite; 2 (field-of-view check off) the image point beyond ``factor`` image
    half-widths; 3 the target lost: y <= 0, or (``fov``) outside the image; 0 none."""
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            return 1
    sx = x[0]
    sy = x[1]
    if not fov and (abs(sx) > factor * half_x or abs(sy) > factor * half_y):
        return 2
    inside = abs(sx) <= half_x and abs(sy) <= half_y
    if not (sy > 0.0 and (not fov or inside)):
        return 3
    return 0


@kernel
def sampled_loop(x0, xc0, exo_half, q_half, n, n_sub, Ts, prm, flags, cv, sd, fov, half_x,
                 half_y, factor, world, states, outs, fail_x, fail_xc, fail_u):
    """One sampled-data closed-loop run (the ``"sampled"`` engine's loop, ideal camera).

    Parameters
    ----------
    x0 : ndarray (6 or 9,)
        Initial plant (and pose) state.
    xc0 : ndarray (n_c,)
        Initial controller state (``ControllerCore.initial_state``).
    exo_half : ndarray (2 n n_sub + 1, 6)
        Exogenous inputs on the RK4 half-step grid.
    q_half : ndarray (2 n n_sub + 1, 2)
        Target world velocity on the same grid (world-frame runs; else unused).
    n, n_sub : int
        Frames after t = 0, RK4 substeps per frame.
    Ts : float
        Camera period [s].
    prm : ndarray (17,)
        Plant vector (:func:`~ibvt_ctrl.model.plant.plant_vector`).
    flags, cv : ndarray
        :func:`controller_vectors`.
    sd : ndarray (2,)
        Desired image point [m].
    fov : bool
        Field-of-view check.
    half_x, half_y : float
        Image half extent [m].
    factor : float
        Divergence limit in image half-widths (field-of-view check off).
    world : bool
        World-frame run (9 states).
    states : ndarray (n + 1, 6 or 9)
        Out: the sampled states.
    outs : ndarray (n + 1, N_OUTPUTS)
        Out: the controller outputs.
    fail_x, fail_xc, fail_u : ndarray
        Out: the plant state, controller state and voltages where a run failed.

    Returns
    -------
    status, k, j : int
        Status code (:data:`STATUS_NAMES`), the frame and the RK4 substep of a failure.
    """
    nx = x0.shape[0]
    x = x0.copy()
    xc = xc0.copy()
    k1 = np.empty(nx)
    k2 = np.empty(nx)
    k3 = np.empty(nx)
    k4 = np.empty(nx)
    xs = np.empty(nx)
    u = np.zeros(2)
    bound = flags[0] == 1
    adaptive = flags[1] == 1
    eso_linear = flags[2] == 1
    deriv_filter = flags[3] == 1
    has_limit = flags[4] == 1
    with_delta = flags[5] == 1
    mode = COMPENSATION_SGN if bound else COMPENSATION_NONE
    lam_c = cv[_LAM]
    sigma = cv[_SIG]
    width = cv[_WID]
    gain = cv[_DG]
    keep = cv[_KEEP]
    lim = cv[_LIM]
    Jb = _mat(cv, _JB)
    Mc = _mat(cv, _M)
    Bc = _mat(cv, _B)
    cc = cv[_CC]
    Rc = _vec(cv, _R)
    K1c = _vec(cv, _K1)
    K2c = _vec(cv, _K2)
    G1 = _mat(cv, _G1)
    G2 = _mat(cv, _G2)
    G3 = _mat(cv, _G3)
    Wm = _mat(cv, _W)
    Wi = _mat(cv, _WI)
    kap = _vec(cv, _KAP)
    Ad1 = _mat(cv, _AD1)
    Bd1 = _mat(cv, _BD1)
    Ad2 = _mat(cv, _AD2)
    Bd2 = _mat(cv, _BD2)
    h = Ts / n_sub
    off = 0
    if bound:
        off = 2
    for k in range(n + 1):
        code = sample_status(x, fov, half_x, half_y, factor)
        if code != 0:
            fail_x[:nx] = x
            return code, k, 0
        for i in range(nx):
            states[k, i] = x[i]
        # ---- controller (ControllerCore.evaluate)
        s = (x[0], x[1])
        Z = depth_of_row(x[1], prm[0], prm[1])   # the depth the camera gives
        w = (x[2], x[3])
        tau = (x[4], x[5])
        if bound:
            delta = (xc[0], xc[1])
        else:
            delta = (0.0, 0.0)
        if adaptive:
            x1 = (xc[off], xc[off + 1])
            x2 = (xc[off + 2], xc[off + 3])
            z1 = (xc[off + 4], xc[off + 5])
            z2 = (xc[off + 6], xc[off + 7])
            mem = off + 8
        else:
            x1 = x2 = z1 = z2 = (0.0, 0.0)
            mem = off
        w_mem = (xc[mem], xc[mem + 1])
        tau_mem = (xc[mem + 2], xc[mem + 3])
        e1, Phi, J, w_d = wheel_speed_command(s, sd, Z, lam_c, mode, delta, (0.0, 0.0), width,
                                              G1, Jb)
        if J[0] * J[3] - J[1] * J[2] == 0.0:   # numpy's solve raises here
            fail_x[:nx] = x
            fail_xc[:xc.shape[0]] = xc
            return 6, k, 0
        e2 = (w[0] - w_d[0], w[1] - w_d[1])
        w_d_dot = (command_rate(w_d[0], w_mem[0], gain), command_rate(w_d[1], w_mem[1], gain))
        if adaptive and not eso_linear:
            a, b = eso_correct(x1[0], x2[0], e2[0], cv[_E1L1], cv[_E1L2])
            c_, d_ = eso_correct(x1[1], x2[1], e2[1], cv[_E1L1], cv[_E1L2])
            x1 = (a, c_)
            x2 = (b, d_)
        tau_d = torque_command(w, e1, J, e2, w_d_dot, x2, adaptive, sigma, G2, Mc, cc)
        e3 = (tau[0] - tau_d[0], tau[1] - tau_d[1])
        tau_d_dot = (command_rate(tau_d[0], tau_mem[0], gain),
                     command_rate(tau_d[1], tau_mem[1], gain))
        if adaptive and not eso_linear:
            a, b = eso_correct(z1[0], z2[0], e3[0], cv[_E2L1], cv[_E2L2])
            c_, d_ = eso_correct(z1[1], z2[1], e3[1], cv[_E2L1], cv[_E2L2])
            z1 = (a, c_)
            z2 = (b, d_)
        u_cmd = voltage_command(tau, w, e2, e3, tau_d_dot, z2, adaptive, sigma, G3, Bc, Rc,
                                K1c, K2c, kap)
        if has_limit:
            u[0] = saturate(u_cmd[0], lim)
            u[1] = saturate(u_cmd[1], lim)
        else:
            u[0] = u_cmd[0]
            u[1] = u_cmd[1]
        known1, known2 = observer_known_terms(e1, J, e2, e3, x2, z2, (u[0], u[1]), u_cmd,
                                              adaptive, sigma, G2, G3, Bc, K2c, kap)
        # ---- outputs (ControllerCore.outputs)
        if with_delta:
            dtil = (cv[_DEL] - delta[0], cv[_DEL + 1] - delta[1])
        else:
            dtil = (0.0, 0.0)
        V = lyapunov_components(e1, e2, e3, dtil, Wm, with_delta)
        pitch = cv[_PITCH]
        row = (u[0], u[1], e1[0] / pitch, e1[1] / pitch, e2[0], e2[1], e3[0], e3[1],
               delta[0], delta[1], x2[0], x2[1], kap[0] * z2[0], kap[1] * z2[1], V,
               u_cmd[0], u_cmd[1])
        for i in range(N_OUTPUTS):
            outs[k, i] = row[i]
        if k == n:
            break
        for i in range(xc.shape[0]):
            if not np.isfinite(xc[i]):
                fail_x[:nx] = x
                fail_xc[:xc.shape[0]] = xc
                return 4, k, 0
        # ---- controller state update (ControllerCore.next_state)
        for ch in range(2):
            xc[mem + ch] = next_command_memory(w_d[ch], w_mem[ch], keep, deriv_filter)
            xc[mem + 2 + ch] = next_command_memory(tau_d[ch], tau_mem[ch], keep, deriv_filter)
        if adaptive:
            if bound:
                r1, r2 = bound_rate_components(Phi, e1, Wi)
                xc[0] = bound_estimate_step(delta[0], r1, Ts)
                xc[1] = bound_estimate_step(delta[1], r2, Ts)
            for ch in range(2):
                if eso_linear:
                    a, b = eso_predict_linear(x1[ch], x2[ch], e2[ch], known1[ch], Ad1, Bd1)
                    c_, d_ = eso_predict_linear(z1[ch], z2[ch], e3[ch], known2[ch], Ad2, Bd2)
                else:
                    a, b = eso_predict_current(x1[ch], x2[ch], known1[ch], Ts)
                    c_, d_ = eso_predict_current(z1[ch], z2[ch], known2[ch], Ts)
                xc[off + ch] = a
                xc[off + 2 + ch] = b
                xc[off + 4 + ch] = c_
                xc[off + 6 + ch] = d_
        # ---- plant: n_sub RK4 steps with u held. The four stages are written out: as a
        # loop over a stage array, or with the check and the failure record in helper
        # kernels, the compiled loop ran 1.6-1.8× slower (measured 2026-12-13: 22 against
        # 13 ms per paper run; a batch of 1000 in 5 against 3 s).
        base = 2 * n_sub * k
        for j in range(n_sub):
            i0 = base + 2 * j
            if not _stage_ok(x, u, exo_half[i0], q_half[i0], world):
                fail_x[:nx] = x
                fail_u[0] = u[0]
                fail_u[1] = u[1]
                return 5, k, j
            _stage(x, u, exo_half[i0], q_half[i0], prm, world, k1)
            for i in range(nx):
                xs[i] = rk4_stage_point(x[i], k1[i], h / 2)
            if not _stage_ok(xs, u, exo_half[i0 + 1], q_half[i0 + 1], world):
                fail_x[:nx] = x
                fail_u[0] = u[0]
                fail_u[1] = u[1]
                return 5, k, j
            _stage(xs, u, exo_half[i0 + 1], q_half[i0 + 1], prm, world, k2)
            for i in range(nx):
                xs[i] = rk4_stage_point(x[i], k2[i], h / 2)
            if not _stage_ok(xs, u, exo_half[i0 + 1], q_half[i0 + 1], world):
                fail_x[:nx] = x
                fail_u[0] = u[0]
                fail_u[1] = u[1]
                return 5, k, j
            _stage(xs, u, exo_half[i0 + 1], q_half[i0 + 1], prm, world, k3)
            for i in range(nx):
                xs[i] = rk4_stage_point(x[i], k3[i], h)
            if not _stage_ok(xs, u, exo_half[i0 + 2], q_half[i0 + 2], world):
                fail_x[:nx] = x
                fail_u[0] = u[0]
                fail_u[1] = u[1]
                return 5, k, j
            _stage(xs, u, exo_half[i0 + 2], q_half[i0 + 2], prm, world, k4)
            for i in range(nx):
                x[i] = rk4_update(x[i], k1[i], k2[i], k3[i], k4[i], h)
    return 0, n, 0


@kernel
def batch_loop(x0, xc0, exo_all, exo_idx, q_all, q_idx, n, n_sub, Ts, prm, flags, cv, sd,
               fov, half_x, half_y, factor, world, states, outs, fail_x, fail_xc, fail_u,
               result):
    """:func:`sampled_loop` for each run ``r`` of a chunk (threads over runs when compiled
    with ``parallel=True``): per-run arrays along the first axis; ``exo_all[exo_idx[r]]``
    and ``q_all[q_idx[r]]`` are run r's inputs; ``result[r]`` = (status, k, j)."""
    for r in prange(x0.shape[0]):
        st, kf, jf = sampled_loop(x0[r], xc0[r], exo_all[exo_idx[r]], q_all[q_idx[r]], n,
                                  n_sub, Ts, prm[r], flags[r], cv[r], sd[r], fov[r],
                                  half_x[r], half_y[r], factor, world, states[r], outs[r],
                                  fail_x[r], fail_xc[r], fail_u[r])
        result[r, 0] = st
        result[r, 1] = kf
        result[r, 2] = jf
