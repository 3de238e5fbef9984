"""``ib.RuntimeController``: a replay of sampled-engine runs through it gives the engine's
voltages and controller states (to 1e-12: the same kernel, the same arithmetic), with
noise, dropped frames, a known latency and jittered frame times; and its refusals."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import ibvt_ctrl as ib
from ibvt_ctrl.laws.controller import ControllerCore
from ibvt_ctrl.sensing import CameraConditions


def _measured(res):
    """What the engine gave the controller each frame: the point [px], whether fresh."""
    sig = res.signals
    return np.column_stack([sig["x_meas_px"], sig["y_meas_px"]]), sig["image_ok"] > 0.5


CASES = [
    ("robust-eso", dict(noise_px=0.5, drop_prob=0.1, seed=3), dict(camera_noise_px=0.5)),
    ("kalman-vse", dict(noise_px=0.5, latency_frames=2, seed=4),
     dict(camera_noise_px=0.5, known_latency_frames=2)),
    ("adaptive-eso", dict(noise_px=0.02, jitter=0.3, seed=5), {}),
    ("backstepping", {}, {}),
    # the ramp model of robust-eso's visual observer, its gains placed for the told latency
    ("robust-eso", dict(noise_px=0.5, latency_frames=2, seed=6),
     dict(camera_noise_px=0.5, known_latency_frames=2,
          robust=ib.RobustTuning(visual_motion_model="ramp"))),
]


@pytest.mark.parametrize("controller, camera, told", CASES)
def test_replay_of_a_sampled_run_gives_its_voltages_and_states(controller, camera, told):
    base = ib.robot_scenario(2.0, 100.0, t_final=8.0)
    sc = base.replace(camera_conditions=CameraConditions(**camera))
    opts = dataclasses.replace(sc.controller_options, **told)
    res = ib.simulate(sc, controller, engine="sampled", options=opts)
    point, fresh = _measured(res)
    w = np.column_stack([res["w1"], res["w2"]])
    tau = np.column_stack([res["tau1"], res["tau2"]])
    rt = ib.RuntimeController.from_scenario(sc, controller, opts)
    u = np.array([rt.step(t, point[k] if fresh[k] else None, w[k], tau[k])
                  for k, t in enumerate(res.t)])
    want = np.column_stack([res["u1"], res["u2"]])
    # the same kernel in the same order: equal to round-off of px <-> m conversions
    np.testing.assert_allclose(u, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    for name in ("delta_hat1", "eps_hat2", "d_hat1", "e1_x_px"):
        if name in rt.output_names:
            assert rt.output(name) == pytest.approx(res[name][-1], rel=1e-12, abs=1e-12)
    assert rt.frames == res.t.size


def _engine_final_state(sc, controller, opts):
    """The sampled engine's loop run by hand, for what its result does not carry: the
    controller state where the run ended (its failure record, written at the end of every
    run; the last frame does not update the state)."""
    from ibvt_ctrl.sim.engines import loop_function, resolve_backend, start_perturbation
    from ibvt_ctrl.sim.loop import sampled_loop
    from ibvt_ctrl.sim.sampling import delta_bound, loop_constants, prepare_run, sampled_options

    rel = start_perturbation()      # (the test hook moves the engine's start: the same here)
    if rel:
        sc = sc.perturbed_start(rel)
    o, n_sub = sampled_options(sc, opts, None, 1e-3)
    core = ControllerCore(controller, sc.controller_params, o, delta_bound=delta_bound(sc))
    run = prepare_run(sc, core, n_sub, None, 1e-3)
    n = run.n_sub.size
    fail = np.zeros(9 + core.layout.size + 6)
    outs = np.empty((n + 1, len(core.output_names)))
    loop = loop_function(sampled_loop, resolve_backend("auto"))
    loop(run.x0, run.xc0, run.x0, run.exo_half, run.q_half, run.n_sub, run.offsets,
         run.elapsed, run.dt_next, run.keep, run.camera_on, run.delivered, run.source,
         run.noise, run.outlier, run.quantize, run.latency, *loop_constants(sc, core),
         np.empty((n + 1, run.x0.size)), outs, np.empty((n + 1, 3)), fail)
    return fail[9:9 + core.layout.size], outs


@pytest.mark.parametrize("controller, camera, told", CASES[:2])
def test_replay_state_matches_the_engines_last_frame(controller, camera, told):
    sc = ib.robot_scenario(1.5, -80.0, t_final=3.0).replace(
        camera_conditions=CameraConditions(**camera))
    opts = dataclasses.replace(sc.controller_options, **told)
    res = ib.simulate(sc, controller, engine="sampled", options=opts)
    point, fresh = _measured(res)
    rt = ib.RuntimeController.from_scenario(sc, controller, opts)
    for k, t in enumerate(res.t):
        rt.step(t, point[k] if fresh[k] else None, (res["w1"][k], res["w2"][k]),
                (res["tau1"][k], res["tau2"][k]))
    final, outs = _engine_final_state(sc, controller, opts)
    np.testing.assert_allclose(outs[:, :2], np.column_stack([res["u1"], res["u2"]]),
                               rtol=0, atol=0)        # (the loop run by hand is the engine's)
    scale = np.maximum(np.abs(final), 1e-300)
    assert np.max(np.abs(rt.state - final) / np.maximum(scale, 1e-9 * np.abs(final).max())) \
        < 1e-12
    assert set(rt.state_dict()) == set(rt.state_names)


def test_reset_starts_again_and_a_first_frame_needs_an_image():
    sc = ib.robot_scenario(t_final=1.0)
    rt = ib.RuntimeController.from_scenario(sc, "robust-eso")
    with pytest.raises(ValueError, match=r"the first frame needs an image point"):
        rt.step(0.0, None, (0.0, 0.0), (0.0, 0.0))
    u0 = rt.step(0.0, (10.0, 30.0), (0.0, 0.0), (0.0, 0.0))
    rt.step(0.01, (10.5, 30.0), (0.1, 0.1), (0.0, 0.0))
    rt.reset()
    assert rt.frames == 0 and rt.state is None
    assert np.array_equal(rt.step(0.0, (10.0, 30.0), (0.0, 0.0), (0.0, 0.0)), u0)


@pytest.mark.parametrize("args, match", [
    ((0.0, (1.0, 2.0, 3.0), (0, 0), (0, 0)), r"point_px = .* must be two numbers \[px\]"),
    ((0.0, (np.nan, 2.0), (0, 0), (0, 0)), r"point_px = .* must be finite \[px\]"),
    ((0.0, (1.0, 20.0), (0,), (0, 0)), r"wheel_speeds = .* must be two numbers \[rad/s\]"),
    ((0.0, (1.0, 20.0), (0, 0), (np.inf, 0)), r"torques = .* must be finite \[N·m\]"),
    ((np.nan, (1.0, 20.0), (0, 0), (0, 0)), r"t = nan must be finite"),
])
def test_step_refuses_bad_arguments(args, match):
    rt = ib.RuntimeController.from_scenario(ib.robot_scenario(t_final=1.0), "backstepping")
    with pytest.raises(ValueError, match=match):
        rt.step(*args)


def test_step_refuses_a_time_that_does_not_advance():
    rt = ib.RuntimeController.from_scenario(ib.robot_scenario(t_final=1.0), "backstepping")
    rt.step(1.0, (0.0, 25.0), (0, 0), (0, 0))
    with pytest.raises(ValueError, match=r"t = 1.0 s is not after the previous frame's 1.0 s"):
        rt.step(1.0, (0.0, 25.0), (0, 0), (0, 0))


def test_constructor_refuses_a_continuous_core_and_bad_names():
    p = ib.paper_parameters()
    with pytest.raises(ValueError, match=r"needs a sampled ControllerCore"):
        ib.RuntimeController(ControllerCore("adaptive-eso", p), (0.0, 10.0))
    with pytest.raises(ValueError, match=r"controller = 'pid' is not one of"):
        ib.RuntimeController.from_scenario(ib.robot_scenario(t_final=1.0), "pid")
    rt = ib.RuntimeController.from_scenario(ib.robot_scenario(t_final=1.0), "backstepping")
    with pytest.raises(ValueError, match=r"output 'nope' is not one of"):
        rt.output("nope")
