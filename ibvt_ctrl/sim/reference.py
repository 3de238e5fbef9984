"""The per-sample numpy engine: the reference the sampled loop is tested against.

``simulate(..., engine="sampled", backend="reference")``. It restates, on purpose, what
:func:`~ibvt_ctrl.sim.loop.sampled_loop` does, in numpy and one frame at a time: the
camera (the frame schedule and noise drawn as the camera delivers each frame), the
controller through its numpy evaluation
(:meth:`~ibvt_ctrl.laws.controller.ControllerCore.evaluate`, filterpy's Kalman filter for
the VSE) and the state update of :func:`reference_next_state`, and the plant by the
numpy right-hand side (:func:`~ibvt_ctrl.model.plant.plant_rhs`). It shares the law's
kernels with the loop (:func:`~ibvt_ctrl.laws.parts.law.law_terms` through ``evaluate``), so it
checks the loop's step order, camera, state update, Kalman VSE (filterpy's) and plant
integration, not the law's equations (those are tested on their own, against the paper's
formulas, in ``tests/test_laws.py``). It is slow (1.7–1.8 s for a 20 s run) and exists to
be compared with; the engines run the loop.
"""
from __future__ import annotations

import time

import numpy as np

from ..blocks.plant import PLANT_STATES
from ..blocks.world import WORLD_STATES
from ..errors import SimulationError
from ..laws.backstepping import bound_rate
from ..laws.controller import ControllerCore, ControllerOptions, LawTerms
from ..laws.kalman import vse_predict
from ..laws.parts import command_filter
from ..laws.step import bound_estimate_step, next_command_memory
from ..model.camera import depth_of_row
from ..model.plant import plant_rhs
from ..scenario import Scenario
from ..sensing import camera_streams, frame_schedule, measured_image_px
from .integrators import rk4_stage_point, rk4_update
from .result import SimulationResult
from .sampling import (
    between_samples,
    check_controller_state,
    check_sample,
    controller_failure,
    delta_bound,
    frame_grids,
    measurement,
    sampled_options,
    sampled_signals,
    world_rhs,
)

__all__ = ["reference_next_state", "simulate_reference"]


def reference_next_state(core: ControllerCore, state, meas, terms: LawTerms,
                         dt: float, image: bool = True) -> np.ndarray:
    """The sampled controller's state ``dt`` [s] later, in numpy (what
    :func:`~ibvt_ctrl.laws.step.controller_step` does after the outputs); ``terms`` from
    ``core.evaluate`` at this frame, ``image`` whether the frame had a usable image."""
    t = terms
    blocks = core.layout.split(state)
    if core.command_filtered:
        new = command_filter.next_state(core, blocks, t, dt)
    elif core.analytic:                     # (no memories: the law's model gives them)
        new = {}
    else:
        filtered = core.derivative_estimate == "filter"
        keep = core.memory_keep(dt)
        new = dict(w_mem=next_command_memory(t.w_d, blocks["w_mem"], keep, filtered),
                   tau_mem=next_command_memory(t.tau_d, blocks["tau_mem"], keep, filtered))
    rob = core.options.robust
    if core.has_bound_estimator:
        rate = bound_rate(t.Phi, t.e1, core.W_inv)
        if core.modifications["bounded_adaptation"]:
            # eq. 19 with the dead zone, the leakage and the projection, restated in numpy
            d, dmax = blocks["delta_hat"], np.asarray(rob.delta_max)
            n = float(np.linalg.norm(t.e1))
            e0 = core.params.camera.from_px(rob.dead_zone_px)
            rate = (max(n - e0, 0.0) / n if n > 0 else 0.0) * rate - rob.leakage * d
            rate = np.where(((d >= dmax) & (rate > 0)) | ((d <= 0) & (rate < 0)), 0.0, rate)
            new["delta_hat"] = np.clip(d + dt * rate, 0.0, dmax)
        else:
            new["delta_hat"] = bound_estimate_step(blocks["delta_hat"], rate, dt)
    if core.has_reference:
        new["s_ref"] = blocks["s_ref"] + dt * t.s_ref_dot
    if core.has_visual_observer:
        s = np.asarray(meas, dtype=float)
        known = t.J @ s[3:5]
        if core.visual_ramp:        # the ramp ESO: the current form, open loop or not
            pred = [e.predict(t.s_hat[i], t.eta_hat[i], t.eta_rate_hat[i], known[i], dt=dt,
                              image=image) for i, e in enumerate(core.visual_esos)]
            new["s_hat"], new["eta_hat"], new["eta_rate_hat"] = (
                np.array([pred[0][j], pred[1][j]]) for j in range(3))
        elif image or core.visual_esos[0].form == "current":
            pred = [e.predict(t.s_hat[i], t.eta_hat[i], s[i], known[i], dt=dt)
                    for i, e in enumerate(core.visual_esos)]     # each image axis
            new["s_hat"] = np.array([pred[0][0], pred[1][0]])
            new["eta_hat"] = np.array([pred[0][1], pred[1][1]])
        else:   # no image: the open-loop prediction, whatever the form
            new["s_hat"], new["eta_hat"] = t.s_hat + dt * (known + t.eta_hat), t.eta_hat
    if core.has_visual_kalman:
        w = np.asarray(meas, dtype=float)[3:5]
        new["vse_x"], new["vse_P"] = vse_predict(t.vse_x, t.vse_P, w, dt, core.params.camera,
                                                 core.params.robot, core.kalman)
    if not core.has_disturbance_observers:
        return core.layout.join(new)
    if core.cascade or core.observer_coordinates == "plant":
        raise ValueError(f"the reference restates the paper's torque-loop observers; "
                         f"observer_structure={core.observer_structure!r}, "
                         f"observer_coordinates={core.observer_coordinates!r} are the compiled "
                         f"step's (laws/parts/observers.py; ControllerCore.step)")
    o1, o2 = core.observer1, core.observer2
    if core.has_kalman_observers:
        new["x1_hat"], new["eps_hat"], cov1 = o1.predict(t.x1_hat, t.eps_hat, t.known1,
                                                         t.cov1, dt)
        new["z1_hat"], new["d_hat"], cov2 = o2.predict(t.z1_hat, t.d_hat, t.known2, t.cov2, dt)
        new["do_cov"] = np.concatenate(cov1 + cov2, axis=-1)
    else:
        new["x1_hat"], new["eps_hat"] = o1.predict(t.x1_hat, t.eps_hat, t.e2, t.known1, dt=dt)
        new["z1_hat"], new["d_hat"] = o2.predict(t.z1_hat, t.d_hat, t.e3, t.known2, dt=dt)
    return core.layout.join(new)


def simulate_reference(scenario: Scenario, controller: str, options: ControllerOptions, *,
                       substeps: int | None = None,
                       max_substep: float = 1e-3) -> SimulationResult:
    """The sampled closed loop of ``scenario``, frame by frame in numpy (the reference;
    arguments as :func:`~ibvt_ctrl.sim.engines.simulate` with ``engine="sampled"``)."""
    Ts = scenario.dt
    opts, n_sub1 = sampled_options(scenario, options, substeps, max_substep)
    core = ControllerCore(controller, scenario.controller_params, opts,
                          delta_bound=delta_bound(scenario))
    if core.cascade or core.observer_coordinates == "plant":
        raise ValueError(f"backend='reference' runs the paper's torque-loop observers; "
                         f"observer_structure={core.observer_structure!r}, "
                         f"observer_coordinates={core.observer_coordinates!r} are the compiled "
                         f"step's (laws/parts/observers.py; backend='compiled' or 'numpy')")
    if core.gated or core.latency_frames:
        raise ValueError(f"backend='reference' runs the raw measurement path; "
                         f"measurement={core.measurement!r}, known_latency_frames="
                         f"{opts.known_latency_frames} are the compiled step's "
                         f"(laws/measurement.py; backend='compiled' or 'numpy')")
    world = scenario.target is not None
    p = scenario.params
    if world:
        target = scenario.target

        def rhs(t, x, u, exo):
            return world_rhs(x, u, exo, target.velocity(t), p)
    else:
        def rhs(t, x, u, exo):
            return plant_rhs(x, u, exo, p)
    names = PLANT_STATES + (WORLD_STATES if world else ())
    n = int(round(scenario.t_final / Ts))
    cam = scenario.params.camera
    cond = scenario.camera_conditions
    ideal = cond.ideal
    if ideal:                      # the paper's camera: uniform frames, exact points
        t_frames = np.arange(n + 1) * Ts
        n_sub = np.full(n, n_sub1)
        offsets = 2 * n_sub1 * np.arange(n + 1)
        exo_half = scenario.exogenous(np.arange(2 * n * n_sub1 + 1) * (Ts / n_sub1 / 2))
        delivered = np.ones(n + 1, dtype=bool)
        source = np.arange(n + 1)
    else:
        rng_jitter, rng_drop, rng = camera_streams(cond.seed)
        # latency_s: the weight of the older of the two frames a point lies between
        frac = cond.delay_frames(Ts) % 1.0 if cond.latency_s > 0.0 else 0.0
        sched = frame_schedule(cond, Ts, scenario.t_final, rng_jitter, rng_drop)
        t_frames, delivered, source = sched.t, sched.delivered, sched.source
        n_sub, offsets, grid = frame_grids(t_frames, max_substep, substeps)
        exo_half = scenario.exogenous(grid)
    x = np.concatenate([scenario.initial_plant_state(), scenario.pose0 if world else []])
    meas0 = measurement(x[:6], scenario)
    states = np.empty((n + 1, x.size))
    image_px = np.empty((n + 1, 2))          # the image point the controller was given
    image_ok = np.zeros(n + 1, dtype=bool)   # ... and whether it was a fresh, usable one
    outs = np.empty((n + 1, len(core.output_names)))
    held = meas0[0:3].copy()                 # last usable image point and depth
    n_rejected = 0
    xc = None
    start = time.perf_counter()
    for k in range(n + 1):
        tk = t_frames[k]
        check_sample(tk, x, names, cam, scenario.fov_check)
        states[k] = x
        meas = measurement(x[:6], scenario)
        fresh = True
        if not ideal:
            fresh = bool(delivered[k])
            # Noise is drawn for every frame, lost or not: frame k's noise depends on the
            # seed and k only.
            point = states[source[k], 0:2]
            if frac > 1e-9:                          # latency_s: between two frames
                point = (1.0 - frac) * point + frac * states[max(source[k] - 1, 0), 0:2]
            s_px = measured_image_px(cam.to_px(point), cond, rng)
            if tk < cond.onset_s - 1e-12 * Ts:      # before onset_s: the exact point
                exact = cam.to_px(states[source[k], 0:2])
                s_px = np.round(exact) if cond.quantize else exact
            if fresh:
                s_m = cam.from_px(s_px)
                if s_m[1] > 0.0 and np.all(np.isfinite(s_m)):
                    held = np.array([s_m[0], s_m[1],
                                     depth_of_row(s_m[1], cam.focal_length, cam.height)])
                else:                        # noise pushed y to or above the horizon
                    fresh = False
                    n_rejected += 1
            meas[0:3] = held                 # a lost frame: the last usable image
        image_px[k] = cam.to_px(meas[0:2])
        image_ok[k] = fresh
        if xc is None:
            xc = core.initial_state(meas)
        elapsed = None if (ideal or k == 0) else tk - t_frames[k - 1]
        try:
            terms = core.evaluate(xc, meas, elapsed=elapsed, image=fresh)
        except SimulationError as exc:   # at this frame, in this plant state
            raise controller_failure(exc, tk, x) from None
        outs[k] = core.outputs(xc, terms)
        if k == n:
            break
        check_controller_state(tk, xc, core.state_names)
        dt_k = Ts if ideal else t_frames[k + 1] - tk   # uniform frames: exactly Ts
        xc = reference_next_state(core, xc, meas, terms, dt_k, fresh)
        u = terms.u
        m = int(n_sub[k])
        h = dt_k / m
        base = offsets[k]
        try:
            with np.errstate(over="ignore", invalid="ignore"):  # non-finite is caught below
                for j in range(m):
                    i = base + 2 * j
                    t0 = tk + j * h
                    k1 = rhs(t0, x, u, exo_half[i])
                    k2 = rhs(t0 + h / 2, rk4_stage_point(x, k1, h / 2), u, exo_half[i + 1])
                    k3 = rhs(t0 + h / 2, rk4_stage_point(x, k2, h / 2), u, exo_half[i + 1])
                    k4 = rhs(t0 + h, rk4_stage_point(x, k3, h), u, exo_half[i + 2])
                    x = rk4_update(x, k1, k2, k3, k4, h)
        except SimulationError as exc:  # a stage left the model's domain between samples
            raise between_samples(exc, t0, x) from None
    wall = time.perf_counter() - start
    measured = np.column_stack([image_px, image_ok.astype(float)])
    signals = sampled_signals(t_frames, states, outs, scenario, core.output_names, measured)
    info = dict(period=Ts, substeps=int(n_sub.max()) if n else 0,
                derivative=core.derivative_estimate, eso_form=opts.eso_form,
                camera_ideal=ideal, frames=n + 1,
                frames_lost=int(np.count_nonzero(~delivered)), frames_rejected=n_rejected,
                backend="reference")
    return SimulationResult(t=t_frames, signals=signals, scenario=scenario,
                            controller=controller, engine="sampled", wall_time_s=wall,
                            info=info)
