"""The sampled-data closed loop, written once, as kernels: compiled by numba or run as Python.

:func:`sampled_loop` is the loop of the ``"sampled"`` and ``"batch"`` engines for every
controller and every camera condition. At each camera frame: the sample check
(:func:`sample_status`), the image point the camera delivers (the true point, or the
point captured ``latency`` frames earlier, from a ring buffer, with the run's pixel noise
and outliers added and, for a lost frame, the last usable image held), one step of the
controller (:func:`~ibvt_ctrl.laws.step.controller_step`: law, outputs, state update),
and the plant integrated over the frame interval by classical RK4 with the voltages held.
Everything random about the camera (frame times, losses, noise, outliers) is drawn before
the run (:func:`ibvt_ctrl.sim.sampling.prepare_run`) and passed in as arrays, so the loop
itself is deterministic.

The engines run its compiled version (:func:`ibvt_ctrl.kernels.compiled`) or, with
``backend="numpy"``, the same code as Python; :func:`batch_loop` runs it over the runs of
a chunk (numba's threads when compiled in parallel). A run that fails stops at once and
reports a status code (:data:`STATUS_NAMES`), the frame, the substep and the states there;
:func:`ibvt_ctrl.sim.sampling.failure_exception` turns that into the exception the
engines raise.
"""
from __future__ import annotations

import numpy as np

from ..kernels import kernel, prange
from ..laws.step import STEP_STATUS, controller_step, step_work_arrays
from ..model.camera import depth_of_row
from ..model.plant import PLANT_H, PLANT_LAM, plant_derivative, world_plant_derivative
from .integrators import rk4_stage_point, rk4_update

__all__ = ["STATUS_NAMES", "sample_status", "camera_point", "usable_point", "sampled_loop",
           "batch_loop"]

#: Status codes of a run (4, 6 and 7 are the controller step's, :data:`STEP_STATUS`).
STATUS_NAMES = ("ok", "state not finite", "image point beyond the divergence limit",
                "target lost", STEP_STATUS[4], "between samples", STEP_STATUS[6],
                STEP_STATUS[7])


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
    """The numpy plant right-hand side would accept this stage: everything finite, y > 0
    (the domain :func:`~ibvt_ctrl.model.plant.plant_rhs` checks)."""
    total = u[0] + u[1]
    for i in range(x.shape[0]):
        total += x[i]
    for i in range(6):
        total += exo[i]
    if world:
        total += q[0] + q[1]
    return np.isfinite(total) and x[1] > 0.0


@kernel(inline=True)
def _plant_steps(x, u, exo_half, q_half, base, m, h, prm, world, nx, k1, k2, k3, k4, xs):
    """``m`` RK4 steps of ``h`` [s] of the plant (and pose) state ``x`` (``nx``
    components; ``world``: a world-frame run), in place, with the voltages ``u`` held and
    the exogenous inputs of the half-step grid from row ``base`` on; ``k1`` … ``k4``,
    ``xs``: work arrays. Returns -1, or the step at whose stage the state or an input was
    not one the plant accepts (:func:`_stage_ok`; ``x`` is then the state at that step's
    start).

    Inlined into :func:`sampled_loop` at two call sites that pass ``world`` and ``nx`` as
    constants, so the compiler unrolls the component loops and drops the other case's
    branches: a 600 s run's loop took 0.099 s instead of 0.196 s with the steps written
    out in the loop on run-time ``world`` and ``nx`` (the same arithmetic, the same
    results to the last bit; measured 2026-12-18). The four stages are written out: as a
    loop over a stage array, or with the check and the failure record in helper kernels,
    the compiled loop ran 1.6-1.8× slower (measured 2026-12-13)."""
    for j in range(m):
        i0 = base + 2 * j
        if not _stage_ok(x, u, exo_half[i0], q_half[i0], world):
            return j
        _stage(x, u, exo_half[i0], q_half[i0], prm, world, k1)
        for i in range(nx):
            xs[i] = rk4_stage_point(x[i], k1[i], h / 2)
        if not _stage_ok(xs, u, exo_half[i0 + 1], q_half[i0 + 1], world):
            return j
        _stage(xs, u, exo_half[i0 + 1], q_half[i0 + 1], prm, world, k2)
        for i in range(nx):
            xs[i] = rk4_stage_point(x[i], k2[i], h / 2)
        if not _stage_ok(xs, u, exo_half[i0 + 1], q_half[i0 + 1], world):
            return j
        _stage(xs, u, exo_half[i0 + 1], q_half[i0 + 1], prm, world, k3)
        for i in range(nx):
            xs[i] = rk4_stage_point(x[i], k3[i], h)
        if not _stage_ok(xs, u, exo_half[i0 + 2], q_half[i0 + 2], world):
            return j
        _stage(xs, u, exo_half[i0 + 2], q_half[i0 + 2], prm, world, k4)
        for i in range(nx):
            x[i] = rk4_update(x[i], k1[i], k2[i], k3[i], k4[i], h)
    return -1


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
def camera_point(x, y, pitch, noise, outlier, quantize):
    """The image point [m] a camera reports for the true point ``(x, y)`` [m]: in pixels
    ``(x/pitch + noise) + outlier``, rounded to whole pixels with ``quantize``
    (:func:`~ibvt_ctrl.sensing.measured_image_px` with this frame's draws)."""
    px = (x / pitch + noise[0]) + outlier[0]
    py = (y / pitch + noise[1]) + outlier[1]
    if quantize:
        px = np.round(px)
        py = np.round(py)
    return px * pitch, py * pitch


@kernel
def usable_point(x, y):
    """A reported image point the controller can use: finite and below the horizon
    (y > 0, so that Z = λh/y > 0); noise can push one past it."""
    return y > 0.0 and np.isfinite(x) and np.isfinite(y)


@kernel
def _fail(fail, x, xc, u, s, fresh):
    """Record the states of a failure: plant (and pose) state, controller state,
    voltages, the image point and depth the controller was given, and whether it was a
    fresh image (1.0) or the last one held (0.0)."""
    for i in range(x.shape[0]):
        fail[i] = x[i]
    for i in range(xc.shape[0]):
        fail[9 + i] = xc[i]
    n = 9 + xc.shape[0]
    fail[n] = u[0]
    fail[n + 1] = u[1]
    fail[n + 2] = s[0]
    fail[n + 3] = s[1]
    fail[n + 4] = s[2]
    fail[n + 5] = 1.0 if fresh else 0.0


@kernel
def sampled_loop(x0, xc0, held0, exo_half, q_half, n_sub, offsets, elapsed, dt_next, keep,
                 camera_on, delivered, source, noise, outlier, quantize, latency, prm, pitch,
                 flags, cv, sd, fov, half_x, half_y, factor, world, states, outs, measured,
                 fail):
    """One sampled-data closed-loop run.

    Parameters
    ----------
    x0 : ndarray (6 or 9,)
        Initial plant (and pose) state.
    xc0 : ndarray (n_c,)
        Initial controller state (``ControllerCore.initial_state``).
    held0 : ndarray (2 or more,)
        The image point [m] the controller holds until a first usable image arrives
        (entries 0 and 1): the engines pass ``x0`` (the exact first point); a run driven
        frame by frame (:mod:`ibvt_ctrl.sim.rendered`) passes the last image it detected.
    exo_half, q_half : ndarray (n_half, 6), (n_half, 2)
        Exogenous inputs and (world-frame runs) the target's world velocity on the RK4
        half-step grid; frame k's substeps read from ``offsets[k]`` on.
    n_sub, offsets : ndarray of int (n,), (n + 1,)
        RK4 substeps of each frame interval, and where its grid starts.
    elapsed, dt_next, keep : ndarray (n + 1,)
        Time since the previous frame, to the next frame [s], and the command filter's
        ``exp(-dt_next/T_f)``, per frame.
    camera_on : bool
        Camera conditions apply (else the exact point every frame).
    delivered : ndarray of bool (n + 1,)
        False for a lost (dropped or occluded) frame.
    source : ndarray of int (n + 1,)
        The frame whose image frame k delivers (``k - latency``, at least 0).
    noise, outlier : ndarray (n + 1, 2)
        Pixel noise and outlier offsets of each frame [px].
    quantize : bool
        Whole pixels.
    latency : float
        Frames of latency (a fraction for ``CameraConditions.latency_s``: the delivered
        point interpolated between the source frame and the one before it, with the
        fraction as the weight of the older one; the ring buffer holds ``floor(latency) +
        2`` image points).
    prm : ndarray (PLANT_VECTOR_SIZE,)
        Plant vector (:func:`~ibvt_ctrl.model.plant.plant_vector`).
    pitch : float
        The camera's pixel pitch [m] (the true camera: the image it delivers).
    flags, cv : ndarray
        ``ControllerCore.kernel_vectors()``.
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
    outs : ndarray (n + 1, n_outputs)
        Out: the controller outputs.
    measured : ndarray (n + 1, 3)
        Out: the image point given to the controller [px] and 1.0 where it was a fresh,
        usable image (0.0: a lost or rejected frame, the last image held).
    fail : ndarray (9 + n_c + 6,)
        Out: where the run stopped (failed, or ended), the plant state, controller state,
        voltages and the image point and depth the controller was given and its
        fresh-image flag (:func:`_fail`).

    Returns
    -------
    status, k, j, rejected : int
        Status code (:data:`STATUS_NAMES`), the frame and the RK4 substep of a failure,
        and the number of delivered frames rejected (noise pushed y to the horizon).
    """
    n = n_sub.shape[0]
    nx = x0.shape[0]
    x = x0.copy()
    xc = xc0.copy()
    k1 = np.empty(nx)
    k2 = np.empty(nx)
    k3 = np.empty(nx)
    k4 = np.empty(nx)
    xs = np.empty(nx)
    u = np.zeros(2)
    whole = int(np.floor(latency + 1e-9))
    frac = latency - whole
    if frac < 1e-9:
        frac = 0.0
    n_ring = whole + 2
    ring = np.empty((n_ring, 2))
    vse_x, vse_P = step_work_arrays(flags)
    # The step writes its outputs into a row of this run's own, copied into outs[k] (a
    # view outs[k] per frame would take a reference to the chunk's array, which the
    # threads of a parallel batch share).
    n_out = outs.shape[1]
    row = np.empty(n_out)
    lam = prm[PLANT_LAM]
    h_cam = prm[PLANT_H]
    held = (held0[0], held0[1], depth_of_row(held0[1], lam, h_cam))
    fresh = True
    rejected = 0
    for k in range(n + 1):
        code = sample_status(x, fov, half_x, half_y, factor)
        if code != 0:
            _fail(fail, x, xc, u, held, fresh)
            return code, k, 0, rejected
        for i in range(nx):
            states[k, i] = x[i]
        # ---- what the camera delivers
        fresh = True
        if camera_on:
            slot = k % n_ring
            ring[slot, 0] = x[0]
            ring[slot, 1] = x[1]
            src = source[k] % n_ring
            px = ring[src, 0]
            py = ring[src, 1]
            if frac > 0.0:                       # a fraction of a frame more: interpolated
                old = max(source[k] - 1, 0) % n_ring
                px = (1.0 - frac) * px + frac * ring[old, 0]
                py = (1.0 - frac) * py + frac * ring[old, 1]
            mx, my = camera_point(px, py, pitch, noise[k], outlier[k], quantize)
            fresh = delivered[k]
            if fresh:
                if usable_point(mx, my):
                    held = (mx, my, depth_of_row(my, lam, h_cam))
                else:                      # noise pushed y to or above the horizon
                    fresh = False
                    rejected += 1
        else:
            held = (x[0], x[1], depth_of_row(x[1], lam, h_cam))
        measured[k, 0] = held[0] / pitch
        measured[k, 1] = held[1] / pitch
        measured[k, 2] = 1.0 if fresh else 0.0
        # ---- the controller
        last = k == n
        code = controller_step(xc, (held[0], held[1]), held[2], (x[2], x[3]), (x[4], x[5]),
                               sd, fresh, elapsed[k], dt_next[k], keep[k], last, flags, cv,
                               row, vse_x, vse_P)
        if code != 0:
            _fail(fail, x, xc, u, held, fresh)
            return code, k, 0, rejected
        for i in range(n_out):
            outs[k, i] = row[i]
        if last:
            break
        u[0] = row[0]
        u[1] = row[1]
        # ---- the plant: n_sub[k] RK4 steps with u held (world and nx as constants:
        # _plant_steps)
        if world:
            j = _plant_steps(x, u, exo_half, q_half, offsets[k], n_sub[k],
                             dt_next[k] / n_sub[k], prm, True, 9, k1, k2, k3, k4, xs)
        else:
            j = _plant_steps(x, u, exo_half, q_half, offsets[k], n_sub[k],
                             dt_next[k] / n_sub[k], prm, False, 6, k1, k2, k3, k4, xs)
        if j >= 0:
            _fail(fail, x, xc, u, held, fresh)
            return 5, k, j, rejected
    _fail(fail, x, xc, u, held, fresh)   # where the run ended (a run driven frame by frame
    return 0, n, 0, rejected             # resumes from it: ibvt_ctrl.sim.rendered)


@kernel
def batch_loop(x0, xc0, exo_all, exo_idx, q_all, q_idx, n_sub, offsets, elapsed, dt_next,
               keep, frame_idx, camera_on, delivered, source, noise, outlier, camera_idx,
               quantize, latency, prm, pitch, flags, cv, sd, fov, half_x, half_y, factor,
               world, states, outs, measured, fail, result):
    """:func:`sampled_loop` for each run ``r`` of a chunk (threads over runs when compiled
    with ``parallel=True``): per-run arrays along the first axis; inputs that runs share
    are indexed: ``exo_all[exo_idx[r]]``, ``q_all[q_idx[r]]`` (exogenous signals),
    ``n_sub[frame_idx[r]]`` … ``keep[frame_idx[r]]`` (frame times and substeps),
    ``delivered[camera_idx[r]]`` … ``outlier[camera_idx[r]]`` (the camera's draws);
    ``result[r]`` = (status, k, j, rejected)."""
    for r in prange(x0.shape[0]):
        f = frame_idx[r]
        c = camera_idx[r]
        st, kf, jf, rej = sampled_loop(
            x0[r], xc0[r], x0[r], exo_all[exo_idx[r]], q_all[q_idx[r]], n_sub[f], offsets[f],
            elapsed[f], dt_next[f], keep[f], camera_on[r], delivered[c], source[c], noise[c],
            outlier[c], quantize[r], latency[r], prm[r], pitch[r], flags[r], cv[r], sd[r],
            fov[r], half_x[r], half_y[r], factor, world, states[r], outs[r], measured[r],
            fail[r])
        result[r, 0] = st
        result[r, 1] = kf
        result[r, 2] = jf
        result[r, 3] = rej
