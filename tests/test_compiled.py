"""The sampled loop (ibvt_ctrl.sim.loop), compiled and run as Python, against the
per-sample numpy engine (ibvt_ctrl.sim.reference: its own loop, camera, state update,
filterpy VSE and numpy plant; the law's kernels are shared) and against itself.

The kernels are the numpy functions' own equations (ibvt_ctrl.kernels), so the loop and
the reference run the same operations in the same order; they differ where numpy's
vectorized tanh (SIMD) and the C library's tanh that numba calls round differently in the
last bit (the boundary layer of eq. 18), where the Kalman VSE's kernels and filterpy's
BLAS products round differently, and where the reference takes the target velocity of a
world-frame run at t0 + h/2 while the loop reads it from the half-step grid. Tolerance
1e-9 relative: over the whole 20 s paper run the two agree to ~1e-14 (measured
2026-12-16: 0 for the ideal camera, 5e-14 for the Kalman VSE, 2e-11 for the Kalman VSE
under quantized noise). Under a saturating voltage limit the loop amplifies those last
bits (1e-9 by 3.6 s, 1e-5 by 8 s, measured), so that case runs 1.5 s.
"""
import numpy as np
import pytest

import ibvt_ctrl as ib
from ibvt_ctrl.kernels import NUMBA_DISABLE_ENV, compiled, components, is_kernel, kernel, stack
from ibvt_ctrl.laws.controller import ControllerCore
from ibvt_ctrl.model.plant import plant_derivative, plant_rhs, plant_vector
from ibvt_ctrl.sensing import CameraConditions
from ibvt_ctrl.sim import loop as L
from ibvt_ctrl.sim.engines import loop_function, run_loop
from ibvt_ctrl.sim.sampling import (
    DIVERGENCE_IMAGE_FACTOR,
    failure_exception,
    measurement,
    prepare_run,
    sampled_options,
)

RTOL = 1e-9


def assert_same(res, ref, rtol=RTOL):
    np.testing.assert_array_equal(res.t, ref.t)
    assert set(res.signals) == set(ref.signals)
    for name in ref.signals:
        a, b = ref[name], res[name]
        np.testing.assert_allclose(b, a, rtol=rtol, atol=rtol * max(np.max(np.abs(a)), 1e-300),
                                   err_msg=name)


@pytest.mark.parametrize("controller", ["backstepping", "adaptive-eso", "kalman-vse"])
def test_compiled_equals_reference_over_the_paper_run(controller):
    # (kalman-vse's real-camera defaults on the raw path, which the reference restates:
    # command-filtered, R and Q from what it is told, the command limits)
    sc = ib.paper_scenario().replace(controller_options=RAW)
    fast = ib.simulate(sc, controller, "sampled", backend="compiled")
    ref = ib.simulate(sc, controller, "sampled", backend="reference")
    assert (fast.info["backend"], ref.info["backend"]) == ("compiled", "reference")
    assert_same(fast, ref)


@pytest.mark.parametrize("options", [
    ib.ControllerOptions(derivative="filter"),
    ib.ControllerOptions(eso_form="zoh"),
    ib.ControllerOptions(eso_form="euler"),
    ib.ControllerOptions(voltage_limit=12.0),
    ib.ControllerOptions(motor_zoh_compensation=False),
], ids=["filter", "zoh", "euler", "limit", "no-kappa"])
def test_compiled_equals_reference_for_every_option(options):
    sc = ib.paper_scenario(t_final=1.5 if options.voltage_limit else 2.0)
    fast = ib.simulate(sc, "adaptive-eso", "sampled", options=options, backend="compiled")
    ref = ib.simulate(sc, "adaptive-eso", "sampled", options=options, backend="reference")
    assert_same(fast, ref)
    if options.voltage_limit is not None:  # the limit was active, so the branch ran
        assert np.max(np.abs(ref["u1"])) == pytest.approx(12.0)
        assert np.max(np.abs(ref["u_cmd1"])) > 12.0


#: The raw measurement path (the reference engine restates it, not the gated one).
RAW = ib.ControllerOptions(measurement="raw")

CAMERAS = {
    "noise": CameraConditions(noise_px=0.5, seed=1),
    "student-t+quantize": CameraConditions(noise_px=1.0, noise="student-t", quantize=True,
                                           seed=2),
    "outliers": CameraConditions(outlier_prob=0.05, outlier_px=10.0, seed=3),
    "latency-2": CameraConditions(latency_frames=2, seed=4),
    "jitter": CameraConditions(jitter=0.05, seed=5),
    "drops+occlusion": CameraConditions(drop_prob=0.2, occlusions=((0.5, 0.7),), seed=6),
}


@pytest.mark.parametrize("camera", list(CAMERAS), ids=list(CAMERAS))
@pytest.mark.parametrize("controller", ["adaptive-eso", "kalman-vse"])
def test_camera_conditions_in_the_loop_equal_the_reference(camera, controller):
    sc = ib.paper_scenario(t_final=1.0).replace(camera_conditions=CAMERAS[camera],
                                                controller_options=RAW)
    try:
        ref = ib.simulate(sc, controller, "sampled", backend="reference")
    except ib.SimulationError as exc:   # both fail alike (the Kalman VSE under latency)
        with pytest.raises(type(exc)) as info:
            ib.simulate(sc, controller, "sampled", backend="compiled")
        assert info.value.t == pytest.approx(exc.t, abs=2e-3) and info.value.signal == exc.signal
        return
    fast = ib.simulate(sc, controller, "sampled", backend="compiled")
    assert_same(fast, ref, rtol=1e-8)   # filterpy's products against the kernels' loops
    for key in ("frames_lost", "frames_rejected", "frames"):
        assert fast.info[key] == ref.info[key], key
    if camera == "drops+occlusion":      # the loop held the last image on the lost frames
        assert fast.info["frames_lost"] >= 20 and np.any(fast["image_ok"] == 0.0)


def test_kalman_observers_and_constant_velocity_vse_equal_the_reference():
    from ibvt_ctrl.laws.kalman import KalmanVSEParams

    sc = ib.paper_scenario(t_final=1.0).replace(camera_conditions=CAMERAS["noise"])
    for kalman in (KalmanVSEParams(disturbance_observer="kalman"),
                   KalmanVSEParams(model="constant-velocity")):
        o = ib.ControllerOptions(kalman=kalman, measurement="raw")
        assert_same(ib.simulate(sc, "kalman-vse", "sampled", options=o, backend="compiled"),
                    ib.simulate(sc, "kalman-vse", "sampled", options=o, backend="reference"),
                    rtol=1e-8)


def test_compiled_equals_reference_with_exact_sgn_mismatch_and_world_frame():
    base = ib.paper_scenario(t_final=0.5)
    exact = base.replace(params=base.params.replace(gains=ib.GainParams(sgn_boundary_layer=0.0)))
    # The controller's model differs from the plant in every parameter it uses (the
    # loop must take λ, pitch, J̄, M̄, B, c, R, K1, K2, κ and the gains from the
    # model, the measured depth Z from the plant), per channel where it can.
    model = base.params.replace(
        camera=ib.CameraParams(focal_length=0.03, pixel_pitch=6e-5, height=0.11),
        robot=ib.RobotParams(M_bar=((0.08, -0.02), (-0.02, 0.07)), coriolis_coeff=2e-3,
                             wheel_radius=0.055, half_width=0.45),
        motor=ib.MotorParams(R=(120.0, 140.0), K1=(0.9, 1.1), K2=(80.0, 90.0)),
        gains=ib.GainParams(Gamma1=((4.0, 0.5), (0.5, 3.0)), Gamma2=(5.0, 3.0),
                            Gamma3=((4.0, -0.3), (-0.3, 6.0)), rho1=40.0, rho2=50.0,
                            sigma=0.25, W=((3e-5, 0.0), (0.0, 5e-5))))
    mismatch = base.replace(model_params=model)
    world = ib.world_line_scenario(t_final=2.0)
    # A circling target: θ varies along the run, so the target velocity on the RK4
    # half-step grid is checked (the line's θ is constant).
    circling = ib.world_line_scenario(t_final=2.0, target=ib.WorldTarget.circle(
        (0.0, 5.0), 0.5, 1.5))
    for sc in (exact, mismatch, world, circling):
        for controller in ("adaptive-eso", "backstepping"):
            assert_same(ib.simulate(sc, controller, "sampled", backend="compiled"),
                        ib.simulate(sc, controller, "sampled", backend="reference"))


@pytest.mark.parametrize("controller", ["adaptive-eso", "kalman-vse"])
def test_the_loop_run_as_python_equals_its_compiled_version(controller):
    # kalman-vse on the robot scenario: told nothing (0.1 px, a walking target), its
    # constant-velocity filter loses the paper's near, fast target behind 2 frames of
    # latency within 0.23 s (docs/real-camera.md), and a diverging run compares nothing.
    base = (ib.paper_scenario(t_final=0.3) if controller == "adaptive-eso"
            else ib.robot_scenario(2.0, 150.0, t_final=0.3))
    sc = base.replace(camera_conditions=CAMERAS["latency-2"])
    fast = ib.simulate(sc, controller, "sampled", backend="compiled")
    py = ib.simulate(sc, controller, "sampled", backend="numpy")
    assert py.info["backend"] == "numpy"
    assert_same(py, fast, rtol=1e-13)   # one code; numba's and numpy's tanh/exp round apart


def test_plant_kernel_compiled_equals_numpy_rhs(rng, p):
    f = compiled(plant_derivative)
    prm = np.array(plant_vector(p))
    for _ in range(20):
        xp = np.concatenate([rng.uniform([-0.015, 1e-4], [0.015, 0.015]), rng.normal(0, 5, 2),
                             rng.normal(0, 0.2, 2)])
        u, exo = rng.normal(0, 10, 2), rng.normal(0, 1, 6)
        np.testing.assert_allclose(np.array(f(xp, u, exo, prm)), plant_rhs(xp, u, exo, p),
                                   rtol=1e-14, atol=1e-300)
    # The numpy side broadcasts: a batch of states with one parameter vector.
    X = np.stack([xp, xp * 1.1])
    np.testing.assert_allclose(stack(*plant_derivative(components(X), components(u[None]),
                                                        components(exo[None]), prm)),
                               plant_rhs(X, u, exo, p), rtol=0)


def test_backends_are_checked():
    sc = ib.paper_scenario(t_final=0.1)
    with pytest.raises(ValueError, match=r"backend = 'gpu' must be one of "
                                         r"\('auto', 'compiled', 'numpy', 'reference'\)"):
        ib.simulate(sc, "adaptive-eso", "sampled", backend="gpu")
    with pytest.raises(ValueError, match=r"backend = 'reference' must be one of "
                                         r"\('auto', 'compiled', 'numpy'\)"):
        ib.simulate_batch(sc, "adaptive-eso", backend="reference")
    with pytest.raises(ValueError, match=r"threads = 0 must be None or an integer >= 1"):
        ib.simulate_batch(sc, "adaptive-eso", threads=0)
    with pytest.raises(ValueError, match=r"is not a kernel"):
        compiled(np.sin)


def test_without_numba_the_engines_fall_back_to_python(monkeypatch):
    monkeypatch.setenv(NUMBA_DISABLE_ENV, "1")
    sc = ib.paper_scenario(t_final=0.1)
    assert ib.simulate(sc, "adaptive-eso", "sampled").info["backend"] == "numpy"
    assert ib.simulate_batch(sc, "adaptive-eso").info["backend"] == "numpy"
    with pytest.raises(ValueError, match=r"numba is not installed \(or IBVT_CTRL_NO_NUMBA=1\)"):
        ib.simulate(sc, "adaptive-eso", "sampled", backend="compiled")


def test_a_kernel_compiles_with_the_compiled_versions_of_the_kernels_it_calls():
    from ibvt_ctrl.laws import step

    assert compiled(L.sampled_loop) is compiled(L.sampled_loop)  # one compilation
    namespace = compiled(L.sampled_loop).py_func.__globals__
    assert namespace["controller_step"] is compiled(step.controller_step)
    # ... while the module's own name still refers to the Python kernel.
    assert L.controller_step is step.controller_step
    square = kernel(lambda v: v * v)
    assert is_kernel(square) and not is_kernel(np.sin)
    assert compiled(square)(3.0) == 9.0


def test_the_cache_name_changes_when_a_called_kernel_changes_and_per_variant(tmp_path,
                                                                            monkeypatch):
    # numba invalidates a cached function when its own file changes, not when a kernel it
    # calls from another module does, and its index does not tell parallel=True from
    # False: the cached name carries a digest of the loaded code and the variant.
    import importlib
    import sys

    from ibvt_ctrl.kernels import code_digest

    def load(factor):
        (tmp_path / "leafmod.py").write_text(
            f"from ibvt_ctrl.kernels import kernel\n@kernel\ndef leaf(v):\n"
            f"    return {factor} * v\n")
        (tmp_path / "topmod.py").write_text(
            "from ibvt_ctrl.kernels import kernel, prange\nfrom leafmod import leaf\n"
            "@kernel\ndef top(v):\n    s = 0.0\n    for i in prange(2):\n"
            "        s += leaf(v)\n    return s\n")
        for name in ("topmod", "leafmod"):
            sys.modules.pop(name, None)
        return importlib.import_module("topmod").top

    monkeypatch.syspath_prepend(str(tmp_path))
    top = load(2.0)
    before = code_digest(top)
    assert code_digest(top) == before                             # deterministic
    (tmp_path / "leafmod.py").write_text("# edited on disk after the import\n")
    assert code_digest(top) == before                             # the loaded code counts
    assert compiled(top)(3.0) == 12.0
    serial, parallel = compiled(top), compiled(top, parallel=True)
    assert serial is not parallel
    assert serial.py_func.__qualname__ != parallel.py_func.__qualname__
    assert parallel(3.0) == 12.0
    edited = load(3.0)
    assert code_digest(edited) != before and compiled(edited)(3.0) == 18.0
    for name in ("topmod", "leafmod"):
        sys.modules.pop(name, None)


def test_sample_status_is_the_check_both_loops_make():
    half = 0.018
    ok = np.array([0.001, 0.002, 0.0, 0.0, 0.0, 0.0])
    cases = [(ok, False, 0), (ok, True, 0),
             (np.r_[ok[:3], np.nan, ok[4:]], False, 1),
             (np.r_[101 * half, ok[1:]], False, 2),     # beyond 100 half-widths, check off
             (np.r_[101 * half, ok[1:]], True, 3),      # ... outside the image, check on
             (np.r_[0.0, -1e-6, ok[2:]], False, 3),     # at the horizon: target lost
             (np.r_[1.5 * half, ok[1:]], True, 3), (np.r_[1.5 * half, ok[1:]], False, 0)]
    for x, fov, code in cases:
        assert L.sample_status(x, fov, half, half, DIVERGENCE_IMAGE_FACTOR) == code
        assert compiled(L.sample_status)(x, fov, half, half, DIVERGENCE_IMAGE_FACTOR) == code


def _paper_run(t_final=0.1, controller="adaptive-eso"):
    sc = ib.paper_scenario(t_final=t_final)
    opts, n_sub = sampled_options(sc, RAW, None, 1e-3)    # (the path the reference restates)
    core = ControllerCore(controller, sc.controller_params, opts)
    return sc, core, prepare_run(sc, core, n_sub, None, 1e-3)


def _fail_vector(core, x, xc, u=(0.0, 0.0), held=(0.0, 0.0, 0.0), fresh=True):
    """What the loop records at a failure (sim.loop._fail)."""
    f = np.zeros(9 + core.layout.size + 6)
    f[:len(x)] = x
    f[9:9 + xc.size] = xc
    f[9 + xc.size:11 + xc.size] = u
    f[11 + xc.size:14 + xc.size] = held
    f[14 + xc.size] = 1.0 if fresh else 0.0
    return f


def test_loop_failures_become_the_reference_engines_exceptions():
    sc, core, run = _paper_run()
    x = sc.initial_plant_state()
    xc = run.xc0
    held = measurement(x, sc)[0:3]
    far = np.r_[200 * 0.018, x[1:]]
    e = failure_exception(2, 3, 0, _fail_vector(core, far, xc, held=held), run, sc, core)
    assert isinstance(e, ib.DivergenceError) and e.t == pytest.approx(0.03)
    assert "image point beyond 100 image half-widths" in str(e) and e.signal == "x, y"
    bad_xc = xc.copy()
    bad_xc[core.state_names.index("d_hat1")] = np.inf
    e = failure_exception(4, 5, 0, _fail_vector(core, x, bad_xc, held=held), run, sc, core)
    assert isinstance(e, ib.DivergenceError) and e.signal == "d_hat1"
    assert "controller state is not finite" in str(e)
    # A diverged voltage makes the first RK4 stage of substep 4 of frame 2 fail.
    e = failure_exception(5, 2, 4, _fail_vector(core, x, xc, (np.inf, 0.0), held), run, sc,
                          core)
    assert isinstance(e, ib.DivergenceError) and e.signal == "x, y, w1, w2, tau1, tau2, u1, u2"
    assert "plant state or input is not finite (between samples)" in str(e)
    assert e.t == pytest.approx(0.02 + 4 * 0.001)
    # J singular: what numpy's controller raises (LinAlgError), in the batch a run failure.
    degenerate = np.r_[0.0, 1e-300, x[2:]]
    held = measurement(degenerate, sc)[0:3]
    e = failure_exception(6, 0, 0, _fail_vector(core, degenerate, xc, held=held), run, sc,
                          core)
    assert isinstance(e, np.linalg.LinAlgError) and str(e) == "Singular matrix"


def test_the_loop_reports_a_singular_J_and_a_lost_target():
    sc, core, run = _paper_run()
    loop = loop_function(L.sampled_loop, "compiled")
    with pytest.raises(np.linalg.LinAlgError, match="Singular matrix"):
        degenerate = run.x0.copy()
        degenerate[0:2] = (0.0, 1e-300)
        import dataclasses
        run_loop(loop, dataclasses.replace(run, x0=degenerate), sc, core)
    lost = ib.paper_scenario(t_final=2.0).replace(fov_check=True)
    with pytest.raises(ib.TargetLostError, match="target left the 512×512 image"):
        ib.simulate(lost, "backstepping", "sampled", options=ib.ControllerOptions(
            voltage_limit=1.0))


def test_the_step_kernel_equals_the_numpy_evaluation_and_update():
    # ControllerCore.step (the kernel, as the python-control sampled block runs it)
    # against ControllerCore.evaluate/outputs and the reference's numpy update.
    from ibvt_ctrl.sim.reference import reference_next_state

    for controller in ("adaptive-eso", "backstepping", "kalman-vse"):
        sc, core, run = _paper_run(controller=controller)
        x = sc.initial_plant_state()
        meas = measurement(x, sc)
        xc = run.xc0
        for k in range(5):
            out, nxt = core.step(xc, meas)
            terms = core.evaluate(xc, meas)
            np.testing.assert_allclose(out, core.outputs(xc, terms), rtol=1e-12, atol=1e-300)
            ref = reference_next_state(core, xc, meas, terms, sc.dt)
            # (filterpy's products against the kernels' loops: round-off of the largest
            # entries, 1e-13 of them, on the Kalman VSE's small covariance entries)
            np.testing.assert_allclose(nxt, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
            xc = nxt
            meas = meas + 1e-5 * k


def test_a_kalman_vse_failure_on_a_rejected_frame_is_the_reference_engines():
    # Noise of 20 px pushes a delivered point past the horizon (the frame is rejected,
    # the last image held) and the VSE's estimate follows at t = 0.35 s: the loop
    # reconstructs the exception with the image flag the step ran with.
    sc = ib.paper_scenario(t_final=3.0, sd_px=(0.0, 3.0)).replace(
        camera_conditions=CameraConditions(noise_px=20.0, seed=13),
        controller_options=ib.ControllerOptions(camera_noise_px=0.0))   # (its ideal design)
    with pytest.raises(ib.SingularInteractionError) as ref:
        ib.simulate(sc, "kalman-vse", "sampled", backend="reference")
    for backend in ("compiled", "numpy"):
        with pytest.raises(ib.SingularInteractionError, match=r"y <= 0") as got:
            ib.simulate(sc, "kalman-vse", "sampled", backend=backend)
        assert got.value.t == pytest.approx(ref.value.t, abs=1e-12) == pytest.approx(0.35)
        assert got.value.signal == ref.value.signal == "y"
    b = ib.simulate_batch([sc, ib.paper_scenario(t_final=3.0)], "kalman-vse",
                          options=ib.ControllerOptions(camera_noise_px=0.0))
    assert list(b.status) == ["target_lost", "ok"]
    assert b.failures[0].error_type == "SingularInteractionError"
    assert b.failures[0].t == pytest.approx(0.35)


def test_sample_failures_codes_1_and_3():
    sc, core, run = _paper_run()
    x = sc.initial_plant_state()
    held = measurement(x, sc)[0:3]
    bad = np.r_[x[:3], np.nan, x[4:]]
    e = failure_exception(1, 4, 0, _fail_vector(core, bad, run.xc0, held=held), run, sc, core)
    assert isinstance(e, ib.DivergenceError) and e.signal == "w2" and e.t == pytest.approx(0.04)
    above = np.r_[x[0], -1e-4, x[2:]]
    e = failure_exception(3, 7, 0, _fail_vector(core, above, run.xc0, held=held), run, sc, core)
    assert isinstance(e, ib.TargetLostError) and e.signal == "x, y" and e.t == pytest.approx(0.07)


def test_the_step_checks_its_measurement_and_holds_the_vse_on_a_lost_frame():
    from ibvt_ctrl.sim.reference import reference_next_state

    sc, core, run = _paper_run()
    meas = measurement(sc.initial_plant_state(), sc)
    below = meas.copy()
    below[1] = -1e-4
    with pytest.raises(ib.SingularInteractionError, match=r"y <= 0"):
        core.step(run.xc0, below)
    sc, core, run = _paper_run(controller="kalman-vse")
    out, nxt = core.step(run.xc0, meas, image=False)
    terms = core.evaluate(run.xc0, meas, image=False)
    np.testing.assert_allclose(out, core.outputs(run.xc0, terms), rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(nxt, reference_next_state(core, run.xc0, meas, terms, sc.dt),
                               rtol=1e-12, atol=1e-300)
    # without the image, the VSE's posterior is its prior (no correction)
    prior = core.layout.split(run.xc0)["vse_x"]
    np.testing.assert_array_equal(terms.vse_x, prior)


def test_each_part_of_the_state_is_updated_by_its_own_flag(monkeypatch):
    # A controller with the bound estimator and no observers (not one of the shipped
    # ones): the step still integrates δ̂ (eq. 19), as the continuous derivative does.
    from ibvt_ctrl.laws import controller as C
    from ibvt_ctrl.sim.reference import reference_next_state

    monkeypatch.setitem(C.CONTROLLERS, "bound-only", C.ControllerKind(True, False, False))
    sc = ib.paper_scenario(t_final=0.1)
    core = ControllerCore("bound-only", sc.controller_params, ib.ControllerOptions(period=0.01))
    assert core.layout.offset("delta_hat") == 0 and not core.layout.has("x1_hat")
    meas = measurement(sc.initial_plant_state(), sc)
    xc0 = core.initial_state(meas)
    _, nxt = core.step(xc0, meas)
    rate = C.ControllerCore("bound-only", sc.controller_params).derivative(
        core.layout.join({"w_mem": xc0[2:4], "tau_mem": xc0[4:6]}), meas)[0:2]
    np.testing.assert_allclose(nxt[0:2], 0.01 * rate, rtol=1e-12)
    assert np.all(nxt[0:2] > 0)
    np.testing.assert_allclose(nxt, reference_next_state(core, xc0, meas,
                                                         core.evaluate(xc0, meas), 0.01),
                               rtol=1e-12)


def test_each_loop_is_compiled_once_whoever_calls_it():
    """The callers pass the loops and the step the same argument types: a second
    specialization is a second compile of the whole step (15-25 s on the 2-core machine; a
    fresh clone's report compiled the step three times and each loop twice before
    2026-12-24: a latency of int 0, columns of a (R, 2) array, literal bools and read-only
    vectors)."""
    import types as pytypes

    from numba import types

    from ibvt_ctrl.runtime import RuntimeController, runtime_frame
    from ibvt_ctrl.sim import rendered, sampling

    sc = ib.paper_scenario(t_final=0.05)
    ib.simulate(sc, "adaptive-eso", "sampled", backend="compiled")
    # the rendered camera's frame-by-frame calls (a synthetic detector: no image needed)
    opts, n_sub = sampling.sampled_options(sc, sc.options_for_run(None), None, 1e-3)
    core = ControllerCore("adaptive-eso", sc.controller_params, opts,
                          delta_bound=sampling.delta_bound(sc))
    run = sampling.prepare_run(sc, core, n_sub, None, 1e-3, init=False)
    seen = pytypes.SimpleNamespace(render=lambda *a: None, detect=lambda image, prior: (
        pytypes.SimpleNamespace(found=True, point_px=tuple(sc.s0_px), visible_fraction=1.0,
                                reason="")))
    rendered.run_rendered(loop_function(L.sampled_loop, "compiled"), run, sc, core, seen, seen)
    assert len(compiled(L.sampled_loop).signatures) == 1
    ib.simulate_batch([sc, sc], "adaptive-eso", backend="compiled",
                      threads=2)
    (sig,) = compiled(L.batch_loop, parallel=True).signatures
    assert all(a.layout == "C" for a in sig if isinstance(a, types.Array))
    rc = RuntimeController.from_scenario(sc, "adaptive-eso", backend="compiled")
    assert rc._flags.flags.writeable and rc._cv.flags.writeable
    rc.step(0.0, sc.s0_px, (0.0, 0.0), (0.0, 0.0))
    (sig,) = compiled(runtime_frame).signatures
    assert not any(getattr(a, "readonly", False) for a in sig)
    from ibvt_ctrl.laws.step import controller_step

    # (the step's dispatcher: none when every loop came from the cache, one when compiled)
    assert len(compiled(controller_step).signatures) <= 1


@kernel
def _cache_probe(x):
    """A kernel only test_disk_cached_tells_a_compiled_kernel_from_a_new_one compiles."""
    return 2.0 * x + 1.0


def test_disk_cached_tells_a_compiled_kernel_from_a_new_one(monkeypatch, tmp_path):
    # the report's scheduler asks it whether the loops must be compiled
    # (report.framework.loops_cached); it reads numba's index, compiling nothing
    pytest.importorskip("numba")
    import numba

    from ibvt_ctrl.kernels import disk_cached

    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path))   # an empty cache
    assert not disk_cached(_cache_probe)
    assert not compiled(_cache_probe).signatures          # (nothing compiled by asking)
    assert compiled(_cache_probe)(1.5) == 4.0             # compiled, and written to the cache
    assert disk_cached(_cache_probe)
    assert list(tmp_path.rglob("*_cache_probe*.nbi"))
    monkeypatch.undo()
    # the loop every single run takes: on disk (numba's own cache) once a run was simulated
    ib.simulate(ib.paper_scenario(t_final=0.05), "adaptive-eso", "sampled", backend="compiled")
    assert disk_cached(L.sampled_loop)
