"""The batch engine: a batch of one is the sampled engine, a batch of different runs is
those runs one by one, failures stay in their run, memory modes, bad input — for both
backends: compiled (numba) and numpy (the same loop kernel run as Python), each against
the sampled engine on the same backend. tests/test_compiled.py checks the loop against
the reference engine.

Horizons are short (1–2 s of the paper scenario) to keep the suite fast.
"""
import numpy as np
import pytest

import ibvt_ctrl as ib
from ibvt_ctrl.analysis.metrics import steady_state_metrics
from ibvt_ctrl.signals import Harmonic, Signal, VectorSignal
from ibvt_ctrl.sim.batch import BATCH_METRICS, simulate_batch

CONTROLLERS = ("backstepping", "adaptive-eso")
BACKENDS = ("compiled", "numpy")
# The requirement: a batch equals the sampled engine to 1e-9 relative. (It is in
# fact bit-identical for a batch of one; stacked parameters may change the last bits of
# the small matrix products.)
RTOL = 1e-9


def assert_same_run(res, ref, rtol=RTOL):
    assert set(res.signals) == set(ref.signals)
    np.testing.assert_array_equal(res.t, ref.t)
    for name in ref.signals:
        a, b = ref[name], res[name]
        np.testing.assert_allclose(b, a, rtol=rtol, atol=rtol * max(np.max(np.abs(a)), 1e-300),
                                   err_msg=name)


def assert_metrics_match(batch, i, ref_result):
    """The batch's streaming metrics use the definitions of steady_state_metrics; only the
    summation order of the RMS and total variation differs (1e-12 relative)."""
    ref = steady_state_metrics(ref_result)
    got = batch.run_metrics(i)
    for key in ("max_abs_error_px", "rms_error_px"):
        for ax in ("x", "y"):
            assert got[key][ax] == pytest.approx(ref[key][ax], rel=1e-12)
    for key in ("max_abs_voltage_V", "max_abs_voltage_ss_V", "voltage_total_variation_V",
                "steady_state_from_s"):
        assert got[key] == pytest.approx(ref[key], rel=1e-12)


@pytest.fixture(scope="module")
def short():
    return ib.paper_scenario(t_final=2.0)


@pytest.fixture(scope="module")
def sampled(short):
    return {(c, be): ib.simulate(short, c, "sampled", backend=be)
            for c in CONTROLLERS for be in BACKENDS}


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_batch_of_one_equals_sampled(short, sampled, controller, backend):
    res = ib.simulate(short, controller, engine="batch", backend=backend)
    assert isinstance(res, ib.SimulationResult) and res.engine == "batch"
    assert res.info["backend"] == backend
    assert_same_run(res, sampled[controller, backend])
    b = simulate_batch(short, controller, backend=backend)
    assert b.status.tolist() == ["ok"] and b.failures == (None,)
    assert_metrics_match(b, 0, sampled[controller, backend])


def different_runs(rng):
    """Four runs that differ in the true plant, the controller's model and gains (and its
    sgn boundary layer, so two groups), the exogenous signals and the initial point."""
    base = ib.paper_scenario(t_final=1.5)
    p = base.params
    runs = [base]
    runs.append(base.replace(
        s0_px=tuple(rng.uniform([-150, 120], [-50, 220])), w0=tuple(rng.normal(0, 0.5, 2)),
        params=p.replace(motor=ib.MotorParams(R=rng.uniform(120, 150), K2=(80.0, 90.0)),
                         robot=ib.RobotParams(coriolis_coeff=2e-3, wheel_radius=0.06)),
        model_params=p.replace(gains=ib.GainParams(Gamma1=(3.0, 5.0), rho1=40.0, sigma=0.25,
                                                   W=2e-5))))
    runs.append(base.replace(
        eps=VectorSignal((Signal((Harmonic(0.3, 2.0, rng.uniform(0, 6)),)), Signal())),
        params=p.replace(camera=ib.CameraParams(height=0.12, pixel_pitch=7e-5)),
        model_params=p.replace(gains=ib.GainParams(sgn_boundary_layer=6e-6, rho2=50.0))))
    runs.append(base.replace(sd_px=(5.0, 20.0), tau0=(0.01, -0.02), d_reading="voltage",
                             steady_state_from=1.0,
                             params=p.replace(robot=ib.RobotParams(M_bar=((0.08, -0.03),
                                                                          (-0.03, 0.08))))))
    return runs


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_batch_of_different_runs_equals_runs_one_by_one(rng, controller, backend,
                                                        monkeypatch):
    runs = different_runs(rng)
    # Two runs per chunk (a run's traces, 151 samples of 6 + 17 + 3 + 9 values, and its
    # exogenous inputs, 3001 half steps of 8 values), so the runs are split across chunks
    # and threads (the floor of runs per thread lowered to one for this).
    monkeypatch.setattr(ib.sim.batch, "MIN_RUNS_PER_THREAD", 1)
    b = simulate_batch(runs, controller, keep="traces", backend=backend,
                       chunk_bytes=2 * (151 * 35 + 3001 * 8) * 8 + 1)
    assert b.ok.all(), [str(f) for f in b.failures if f]
    for i, sc in enumerate(runs):
        ref = ib.simulate(sc, controller, "sampled", backend=backend)
        assert_same_run(b.run(i), ref)
        assert_metrics_match(b, i, ref)


@pytest.mark.parametrize("backend", BACKENDS)
def test_failures_stay_in_their_run_with_time_and_signal(backend):
    base = ib.paper_scenario(t_final=1.0)
    unstable = base.replace(params=base.params.replace(gains=ib.GainParams(Gamma3=300.0)))
    lost = base.replace(fov_check=True)  # the baseline's image point leaves the image
    other = base.replace(s0_px=(-100.0, 150.0))
    runs = [base, unstable, lost, other]
    b = simulate_batch(runs, "backstepping", keep="traces", backend=backend)
    assert b.status.tolist() == ["ok", "diverged", "target_lost", "ok"]
    for i in (1, 2):
        with pytest.raises(ib.SimulationError) as exc_info:
            ib.simulate(runs[i], "backstepping", "sampled", backend="numpy")
        ref, fail = exc_info.value, b.failures[i]
        assert fail.error_type == type(ref).__name__
        assert (fail.t, fail.signal, fail.condition) == (ref.t, ref.signal, ref.condition)
        assert str(fail) == str(ref)
        assert all(np.isnan(b.metrics[k][i]) for k in BATCH_METRICS if k != "steady_state_from_s")
        with pytest.raises(type(ref), match=r"at t = 0\.\d+ s"):
            b.run(i)
        part = b.run(i, upto_failure=True)
        assert part.t[-1] <= fail.t and np.all(np.isfinite(part["x"]))
    assert b.fail_signal[1] == "x, y, w1, w2, tau1, tau2, u1, u2"  # between samples
    assert 0.1 < b.fail_time_s[1] < 0.2 and 0.05 < b.fail_time_s[2] < 0.1
    assert np.isnan(b.fail_time_s[[0, 3]]).all()
    # The other runs are untouched by their neighbours' failures.
    for i in (0, 3):
        assert_same_run(b.run(i), ib.simulate(runs[i], "backstepping", "sampled",
                                              backend=backend))
    # simulate(engine="batch") and the sampled engine raise what the numpy loop raises.
    for engine in ("batch", "sampled"):
        with pytest.raises(ib.TargetLostError,
                           match=r"target left the 512×512 image .* at t = 0\.0[5-9]"):
            ib.simulate(lost, "backstepping", engine, backend=backend)


@pytest.mark.parametrize("backend", BACKENDS)
def test_metrics_only_by_default_and_decimated_traces(short, sampled, backend):
    b = simulate_batch([short, short], "adaptive-eso", backend=backend)
    assert b.states is None and b.outputs is None and b.t is None
    assert set(b.metrics) == set(BATCH_METRICS) and b.metrics["rms_error_px_x"].shape == (2,)
    with pytest.raises(ValueError, match=r"kept metrics only \(keep='metrics'\)"):
        b.run(0)
    d = simulate_batch([short], "adaptive-eso", keep="traces", decimate=10, backend=backend)
    ref = sampled["adaptive-eso", backend]
    np.testing.assert_allclose(d.t, ref.t[::10], rtol=1e-15)
    assert d.states.shape == (21, 1, 6) and d.outputs.shape == (21, 1, 17)
    np.testing.assert_array_equal(d.run(0)["x"], ref["x"][::10])
    np.testing.assert_array_equal(d.run(0)["u1"], ref["u1"][::10])
    # Metrics do not depend on the decimation of the traces (nor on the batch size).
    for k in BATCH_METRICS:
        assert d.metrics[k][0] == pytest.approx(b.metrics[k][0], rel=RTOL)


@pytest.mark.parametrize("backend", BACKENDS)
def test_world_frame_batch_equals_sampled(backend):
    sc = ib.world_line_scenario(t_final=1.0)
    other = ib.world_line_scenario(t_final=1.0,
                                   target=ib.WorldTarget.straight((0.3, 4.0), (0.2, 0.1)))
    b = simulate_batch([sc, other], "adaptive-eso", keep="traces", backend=backend)
    for i, s in enumerate((sc, other)):
        assert_same_run(b.run(i), ib.simulate(s, "adaptive-eso", "sampled", backend=backend))


def test_batch_input_errors(short):
    with pytest.raises(ValueError, match=r"scenarios is empty"):
        simulate_batch([], "backstepping")
    with pytest.raises(ValueError, match=r"scenarios\[1\] = 3 must be a Scenario"):
        simulate_batch([short, 3], "backstepping")
    with pytest.raises(ValueError, match=r"scenarios\[1\]\.t_final = 3\.0 differs from "
                                         r"scenarios\[0\]\.t_final = 2\.0"):
        simulate_batch([short, short.replace(t_final=3.0)], "backstepping")
    with pytest.raises(ValueError, match=r"scenarios\[1\]\.dt = 0\.005 differs from "
                                         r"scenarios\[0\]\.dt = 0\.01; the runs of one batch "
                                         r"must share t_final, dt and the controller period"):
        simulate_batch([short, short.replace(dt=0.005)], "backstepping")
    with pytest.raises(ValueError, match=r"scenarios\[1\]\.target: a world-frame target"):
        simulate_batch([short, ib.world_line_scenario(t_final=2.0)], "backstepping")
    with pytest.raises(ValueError, match=r"keep = 'all' must be one of \('metrics', 'traces'\)"):
        simulate_batch(short, "backstepping", keep="all")
    with pytest.raises(ValueError, match=r"decimate = 0 must be an integer >= 1"):
        simulate_batch(short, "backstepping", keep="traces", decimate=0)
    with pytest.raises(ValueError, match=r"options\.period = 0\.005 differs from the scenario's"):
        simulate_batch(short, "backstepping", options=ib.ControllerOptions(period=0.005))
    with pytest.raises(ValueError, match=r"controller = 'pid' is not one of"):
        simulate_batch(short, "pid")
    b = simulate_batch(short, "backstepping")
    with pytest.raises(IndexError, match=r"run index 1 is out of range for a batch of 1 runs"):
        b.run_metrics(1)


@pytest.mark.parametrize("backend", BACKENDS)
def test_controller_failure_at_start_is_a_run_failure(backend):
    # y = 1e-300 px: inside the image, but J = T J̄ is numerically singular (T's first
    # column underflows to 0); the sampled engine stops with numpy's LinAlgError, the
    # batch marks that run and simulates the others.
    base = ib.paper_scenario(t_final=0.3)
    degenerate = base.replace(s0_px=(0.0, 1e-300))
    b = simulate_batch([base, degenerate], "adaptive-eso", keep="traces", backend=backend)
    assert b.status.tolist() == ["ok", "target_lost"]
    fail = b.failures[1]
    assert (fail.error_type, fail.t, fail.signal) == ("SingularInteractionError", 0.0, "x, y")
    assert "J = T J̄ singular" in fail.condition
    assert_same_run(b.run(0), ib.simulate(base, "adaptive-eso", "sampled", backend=backend))
    alone = simulate_batch(degenerate, "backstepping", backend=backend)  # all runs failed
    assert alone.status.tolist() == ["target_lost"] and np.isnan(alone.metrics["rms_error_px_x"][0])


def test_batch_refuses_jittered_frames():
    from ibvt_ctrl.sensing import CameraConditions

    sc = ib.paper_scenario(t_final=0.1)
    jittered = sc.replace(camera_conditions=CameraConditions(jitter=0.1))
    with pytest.raises(ValueError, match=r"scenarios\[1\]\.camera_conditions\.jitter = 0\.1: "
                                         r"the runs of a batch share one time grid"):
        simulate_batch([sc, jittered], "adaptive-eso")


@pytest.mark.parametrize("backend", ["compiled", "numpy"])
def test_batch_runs_camera_conditions_and_the_kalman_vse_as_the_sampled_engine(backend):
    # The batch is the sampled engine's loop: noisy, lossy, delayed cameras and the Kalman
    # VSE give, run by run, the sampled engine's traces (the same kernels, the same draws).
    from ibvt_ctrl.sensing import CameraConditions

    # (told the camera's 0.5 px: told nothing, kalman-vse assumes 0.1 px and takes the
    # analytic derivatives, and with the unknown frame of latency the paper's fast, near
    # target ran away within 0.22 s from seed 1, in both engines)
    base = ib.paper_scenario(t_final=0.5).replace(
        controller_options=ib.ControllerOptions(camera_noise_px=0.5))
    runs = [base.replace(camera_conditions=CameraConditions(noise_px=0.5, seed=s,
                                                            drop_prob=0.1,
                                                            latency_frames=s % 2))
            for s in range(3)] + [base]
    for controller in ("kalman-vse", "adaptive-eso"):
        b = simulate_batch(runs, controller, keep="traces", backend=backend)
        assert b.ok.all()
        for i, sc in enumerate(runs):
            one = ib.simulate(sc, controller, "sampled", backend=backend)
            r = b.run(i)
            for name in ("x", "y", "u1", "x_meas_px", "image_ok") + (
                    ("theta_hat1",) if controller == "kalman-vse" else ()):
                np.testing.assert_array_equal(r[name], one[name], err_msg=name)
            assert b.info["frames_lost"][i] == one.info["frames_lost"]


def test_long_runs_are_chunked_by_threads_not_by_memory(monkeypatch):
    """A memory budget smaller than one run still gives each thread MIN_RUNS_PER_THREAD
    runs per chunk (long horizons ran one run at a time, on one thread, before); the
    results do not depend on how the runs are chunked."""
    from ibvt_ctrl.sim import batch as B

    chunks = []
    real = B._simulate_chunk

    def spy(runs, chunk, *args, **kwargs):
        chunks.append(len(chunk))
        return real(runs, chunk, *args, **kwargs)

    monkeypatch.setattr(B, "_simulate_chunk", spy)
    runs = [ib.paper_scenario(t_final=0.5, s0_px=(50.0 + 10 * k, 100.0)) for k in range(6)]
    tiny = B.simulate_batch(runs, "adaptive-eso", chunk_bytes=1)
    threads = B.numba_module().get_num_threads() if B.numba_available() else 1
    expected = min(6, B.MIN_RUNS_PER_THREAD * threads) if threads > 1 else 1
    assert chunks[0] == expected
    chunks.clear()
    one_chunk = B.simulate_batch(runs, "adaptive-eso")
    assert chunks == [6]
    np.testing.assert_array_equal(tiny.metrics["max_abs_error_px_x"],
                                  one_chunk.metrics["max_abs_error_px_x"])


def test_reused_chunk_arrays_hold_nan_after_a_failure(monkeypatch):
    """The chunks of a batch reuse one set of trace arrays (``_chunk_buffer``): a run that
    fails in a later chunk, in the rows a completed run of an earlier chunk wrote, still
    records NaN after its failure, as in a batch of one chunk."""
    from ibvt_ctrl.sim import batch as B

    base = ib.paper_scenario(t_final=1.0)
    unstable = base.replace(params=base.params.replace(gains=ib.GainParams(Gamma3=300.0)))
    runs = [base, unstable, base.replace(s0_px=(-100.0, 150.0)), unstable]
    monkeypatch.setattr(B, "MIN_RUNS_PER_THREAD", 1)
    one_each = simulate_batch(runs, "backstepping", keep="traces", threads=1, chunk_bytes=1)
    whole = simulate_batch(runs, "backstepping", keep="traces", threads=1)
    assert one_each.status.tolist() == ["ok", "diverged", "ok", "diverged"]
    k_fail = np.flatnonzero(np.isnan(whole.states[:, 1, 0]))[0]
    assert 0 < k_fail < whole.t.size - 1      # a failure inside the run, NaN after it
    for name in ("states", "outputs", "measured"):
        np.testing.assert_array_equal(getattr(one_each, name), getattr(whole, name))


def test_exogenous_inputs_are_computed_once_across_batches_and_runs(monkeypatch):
    """The exogenous inputs of a scenario's half-step grid are memoized across batches and
    single runs (they took a sixth of the robust-eso study before: measured 2026-12-16)."""
    from ibvt_ctrl.sim import sampling

    monkeypatch.setattr(sampling, "_RECENT_INPUTS", type(sampling._RECENT_INPUTS)())
    calls = []
    real = ib.Scenario.exogenous

    def counted(self, t):
        calls.append(len(t))
        return real(self, t)

    monkeypatch.setattr(ib.Scenario, "exogenous", counted)
    base = ib.paper_scenario(t_final=0.5)
    plants = [base.replace(s0_px=(50.0 + 10 * k, 100.0)) for k in range(3)]
    a = simulate_batch(plants, "adaptive-eso")
    b = simulate_batch(plants, "robust-eso")
    ib.simulate(plants[0], "adaptive-eso", "sampled")
    grid = 2 * 50 * 10 + 1              # the half-step grid: 50 frames of 10 substeps
    assert calls.count(grid) == 1       # (the single run's signals at its 51 samples aside)
    assert a.ok.all() and b.ok.all()


def test_recent_inputs_stay_within_their_byte_budget(monkeypatch):
    from ibvt_ctrl.sim import sampling

    monkeypatch.setattr(sampling, "_RECENT_INPUTS", type(sampling._RECENT_INPUTS)())
    monkeypatch.setattr(sampling, "_RECENT_INPUTS_MAX_BYTES", 3 * 800)
    entry = lambda: (np.zeros(50), np.zeros(50))            # 800 bytes each
    for key in "abcd":
        sampling._remember_inputs(key, entry())
    assert list(sampling._RECENT_INPUTS) == ["b", "c", "d"]  # the oldest dropped
    assert sampling._recent_inputs("b") is not None          # now the most recent
    sampling._remember_inputs("e", entry())
    assert list(sampling._RECENT_INPUTS) == ["d", "b", "e"]
    sampling._remember_inputs("big", (np.zeros(400),))        # over the whole budget
    assert "big" not in sampling._RECENT_INPUTS


def test_single_runs_call_the_loop_with_the_batch_loops_argument_types():
    """The sampled engine passes writable arrays, as the batch loop does: a read-only array
    is another numba type, and the loop was compiled a second time for it (8.6 s on a cold
    cache, measured 2026-12-16)."""
    from ibvt_ctrl.laws.controller import ControllerCore
    from ibvt_ctrl.sim import engines, sampling

    sc = ib.paper_scenario(t_final=0.05)
    opts, n_sub = sampling.sampled_options(sc, ib.ControllerOptions(), None, 1e-3)
    core = ControllerCore("robust-eso", sc.controller_params, opts)
    run = sampling.prepare_run(sc, core, n_sub, None, 1e-3)
    seen = []

    def loop(*args):
        seen.append(args)
        return 0, run.n_sub.size, 0, 0

    loop.signatures = True
    engines.run_loop(loop, run, sc, core)
    arrays = [a for a in seen[0] if isinstance(a, np.ndarray)]
    assert len(arrays) >= 20
    assert all(a.flags.writeable and a.flags.c_contiguous for a in arrays), \
        [i for i, a in enumerate(seen[0]) if isinstance(a, np.ndarray)
         and not (a.flags.writeable and a.flags.c_contiguous)]


def test_a_single_compiled_run_is_a_batch_of_one_unless_the_pool_is_held(monkeypatch):
    """The sampled engine runs a compiled run through the parallel batch loop (a batch of
    one: 15-30 % less time in the loop, sim.engines._batch_of_one); where numba's pool is
    held (a batch running in another thread) it calls the sampled loop itself. The same run
    either way, and the pool's lock is released after a run that fails."""
    pytest.importorskip("numba")
    from ibvt_ctrl.sim import engines

    sc = ib.robot_scenario(1.0, 150.0, t_final=3.0)
    calls = []
    real = engines._batch_of_one
    monkeypatch.setattr(engines, "_batch_of_one",
                        lambda *a: (calls.append(len(a)), real(*a))[1])
    free = ib.simulate(sc, "robust-eso", "sampled", backend="compiled")
    assert calls == [6] and not engines.PARALLEL_LOCK.locked()
    with engines.PARALLEL_LOCK:
        held = ib.simulate(sc, "robust-eso", "sampled", backend="compiled")
    assert calls == [6]
    for name in free.signals:
        np.testing.assert_array_equal(free[name], held[name], err_msg=name)
    lost = ib.ControllerOptions(voltage_limit=6.0, scaled_layer=False, camera_noise_px=0.0,
                                reference_trajectory=True, stiff_torque_loop=False)
    with pytest.raises(ib.TargetLostError, match="target left"):
        ib.simulate(sc.replace(t_final=30.0), "robust-eso", "sampled", options=lost,
                    backend="compiled")
    assert calls == [6, 6] and not engines.PARALLEL_LOCK.locked()
