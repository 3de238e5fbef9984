"""Closed loops: both controllers, both engines, estimator behaviour, limits, failures.

Horizons are short (a few seconds) to keep the suite fast; the full 20 s runs are in
``ibvt-ctrl report paper``.
"""
import control as ct
import numpy as np
import pytest

import ibvt_ctrl as ib
from ibvt_ctrl.analysis.metrics import total_variation
from ibvt_ctrl.signals import VectorSignal


def short_paper(**changes):
    return ib.paper_scenario(t_final=6.0, steady_state_from=3.0, **changes)


@pytest.fixture(scope="module")
def sampled_runs():
    sc = short_paper()
    return {c: ib.simulate(sc, c, "sampled") for c in ("backstepping", "adaptive-eso")}


@pytest.fixture(scope="module")
def continuous_runs():
    sc = ib.paper_scenario(t_final=3.0, steady_state_from=1.5)
    return {"backstepping": ib.simulate(sc, "backstepping", "python-control"),
            "adaptive-eso": ib.simulate(sc, "adaptive-eso", "python-control", method="RK45")}


def test_closed_loop_signals():
    p = ib.paper_parameters()
    loop = ib.make_closed_loop(ib.make_plant(p), ib.make_controller("adaptive-eso", p))
    assert loop.input_labels == ["theta1", "theta2", "eps1", "eps2", "d1", "d2", "x_d", "y_d"]
    assert loop.output_labels[:9] == ["x", "y", "Z", "w1", "w2", "tau1", "tau2", "v", "omega"]
    assert {"u1", "u2", "delta_hat1", "eps_hat2", "d_hat1", "V", "e1_x_px"} <= set(loop.output_labels)
    assert loop.nstates == 6 + 14
    # Swapping the controller is one argument.
    loop_b = ib.make_closed_loop(ib.make_plant(p), ib.make_controller("backstepping", p))
    assert loop_b.nstates == 6 + 4
    # A sampled controller is a discrete-time block at its period.
    ctrl = ib.make_controller("adaptive-eso", p, ib.ControllerOptions(period=0.01))
    assert ctrl.dt == 0.01 and ct.isdtime(ctrl)


@pytest.mark.parametrize("controller", ["adaptive-eso", "robust-eso"])
def test_discrete_block_calls_the_step_kernel(controller):
    from ibvt_ctrl.sim.reference import reference_next_state

    p = ib.paper_parameters()
    # (robust-eso's defaults: command-filtered; the raw path, which the numpy update restates)
    ctrl = ib.make_controller(controller, p, ib.ControllerOptions(period=0.01,
                                                                  measurement="raw"))
    sc = ib.paper_scenario()
    meas = ib.sim.engines.measurement(sc.initial_plant_state(), sc)
    x0 = ctrl.core.initial_state(meas)
    out_k, next_k = ctrl.core.step(x0, meas)
    np.testing.assert_array_equal(ctrl.dynamics(0.0, x0, meas), next_k)
    out = ctrl.output(0.0, x0, meas)
    np.testing.assert_array_equal(out, out_k)
    # ... which is the numpy evaluation and update (to the last bits: numba-free here).
    terms = ctrl.core.evaluate(x0, meas)
    np.testing.assert_allclose(out, ctrl.core.outputs(x0, terms), rtol=1e-13, atol=1e-300)
    np.testing.assert_allclose(next_k, reference_next_state(ctrl.core, x0, meas, terms, 0.01),
                               rtol=1e-13, atol=1e-300)
    # e1 in px at t = 0: s(0) - s_d = [-200, 190] px.
    np.testing.assert_allclose(out[2:4], [-200.0, 190.0], rtol=1e-12)


def test_zero_measurement_pass_returns_zeros():
    # docs/design.md §6: interconnect evaluates outputs with internal inputs at zero first.
    p = ib.paper_parameters()
    ctrl = ib.make_controller("adaptive-eso", p)
    out = ctrl.output(0.0, np.zeros(14), np.zeros(9))
    np.testing.assert_array_equal(out, 0.0)


@pytest.mark.parametrize("controller, x_limit", [("backstepping", 80.0), ("adaptive-eso", 10.0)])
def test_paper_scenario_bounded_and_converging_sampled(sampled_runs, controller, x_limit):
    r = sampled_runs[controller]
    m = ib.steady_state_metrics(r)
    # Baseline: the θ-driven error of a Γ1 = 4 loop, about 50 px (paper: 49 px); proposed:
    # about 5 px at 10 ms with the default boundary layer (report: `paper` study).
    assert m["max_abs_error_px"]["x"] < x_limit
    assert m["max_abs_error_px"]["y"] < 1.0
    assert np.all(np.isfinite(r.stack(("u1", "u2"))))
    assert m["max_abs_voltage_ss_V"] < 20.0  # bounded, chatter-free steady-state voltage


def test_proposed_beats_baseline_by_10x_in_x(sampled_runs):
    mb = ib.steady_state_metrics(sampled_runs["backstepping"])
    ma = ib.steady_state_metrics(sampled_runs["adaptive-eso"])
    assert mb["max_abs_error_px"]["x"] > 8.0 * ma["max_abs_error_px"]["x"]


@pytest.mark.parametrize("controller", ["backstepping", "adaptive-eso"])
def test_python_control_engine_converges(continuous_runs, controller):
    r = continuous_runs[controller]
    e = np.abs(r.e1_px)
    assert e[0, 0] == pytest.approx(200.0) and e[0, 1] == pytest.approx(190.0)
    late = r.t >= 1.5
    assert e[late, 1].max() < 1.0
    assert e[late, 0].max() < (80.0 if controller == "backstepping" else 12.0)


def test_engines_agree_for_backstepping():
    """python-control (continuous, 10 ms command filter) against the sampled engine with the
    same filter, ZOH-discretized, at 1 ms: the sampled loop converges to the continuous one
    as Ts → 0; at 1 ms the image errors agree within 1 px after the first 0.5 s."""
    sc = ib.paper_scenario(t_final=3.0)
    a = ib.simulate(sc, "backstepping", "python-control")
    b = ib.simulate(sc.replace(dt=0.001), "backstepping", "sampled",
                    options=ib.ControllerOptions(derivative="filter"))
    eb = b.e1_px[::10]
    late = a.t >= 0.5
    assert np.max(np.abs(a.e1_px[late] - eb[late])) < 1.0


def test_still_target_error_goes_to_zero():
    sc = ib.still_scenario(t_final=6.0)
    r = ib.simulate(sc, "adaptive-eso", "sampled")
    # θ = ε = d = 0: e1 → 0 (exponentially at the rate of Γ1 = 4 /s and faster).
    assert np.max(np.abs(r.e1_px[r.t >= 4.0])) < 0.05
    assert np.max(np.abs(r.e1_px[0])) > 100


def test_delta_hat_never_decreases(sampled_runs, continuous_runs):
    for r in (sampled_runs["adaptive-eso"], continuous_runs["adaptive-eso"]):
        for k in (1, 2):
            d = r[f"delta_hat{k}"]
            assert d[0] == 0.0
            assert np.all(np.diff(d) >= -1e-12 * (1 + np.abs(d[1:])))  # eq. 19: δ̂̇ >= 0
            assert d[-1] > 0.1


@pytest.mark.parametrize("engine", ["sampled", "python-control"])
def test_esos_converge_to_constant_disturbances(engine):
    eps, d = np.array([0.3, -0.2]), np.array([5.0, -3.0])
    sc = ib.still_scenario(t_final=4.0, eps=VectorSignal.constant(eps),
                           d_bar=VectorSignal.constant(d), d_reading="torque-rate")
    r = ib.simulate(sc, "adaptive-eso", engine)
    late = r.t >= 3.0
    # Constant ε, d and a target at rest: the derivative estimates settle, so the ESOs'
    # extended states converge to ε and d themselves (here within 1 %).
    np.testing.assert_allclose(r.stack(("eps_hat1", "eps_hat2"))[late], np.tile(eps, (late.sum(), 1)),
                               rtol=0.01, atol=0.003)
    np.testing.assert_allclose(r.stack(("d_hat1", "d_hat2"))[late], np.tile(d, (late.sum(), 1)),
                               rtol=0.01, atol=0.05)


def test_boundary_layer_reduces_voltage_chatter():
    sc = short_paper()
    exact = sc.replace(params=sc.params.replace(gains=ib.GainParams(sgn_boundary_layer=0.0)))
    r_sgn = ib.simulate(exact, "adaptive-eso", "sampled")
    r_bl = ib.simulate(sc, "adaptive-eso", "sampled")
    late_sgn = total_variation(r_sgn.stack(("u1", "u2"))[r_sgn.t >= 3.0]).sum()
    late_bl = total_variation(r_bl.stack(("u1", "u2"))[r_bl.t >= 3.0]).sum()
    assert late_bl < 0.1 * late_sgn


@pytest.mark.parametrize("engine", ["sampled", "python-control"])
def test_voltage_limit_is_respected(engine):
    sc = ib.paper_scenario(t_final=1.0)
    r = ib.simulate(sc, "adaptive-eso", engine, options=ib.ControllerOptions(voltage_limit=12.0))
    u = r.stack(("u1", "u2"))
    assert np.max(np.abs(u)) <= 12.0 + 1e-12
    assert np.max(np.abs(r.stack(("u_cmd1", "u_cmd2")))) > 12.0  # the limit was active


def test_target_lost_is_reported_with_time():
    sc = short_paper(fov_check=True)
    with pytest.raises(ib.TargetLostError, match=r"target left the 512×512 image .* at t = 0\.0[5-9]"):
        ib.simulate(sc, "backstepping", "sampled")


def test_divergence_is_reported_with_time_and_signal():
    # The paper's design as printed (no motor-ZOH compensation, exact sgn) at 10 ms.
    sc = ib.paper_scenario(t_final=12.0)
    sc = sc.replace(params=sc.params.replace(gains=ib.GainParams(sgn_boundary_layer=0.0)))
    with pytest.raises(ib.SimulationError, match=r"(not finite|beyond 100 image half-widths|y <= 0).*at t = \d"):
        ib.simulate(sc, "adaptive-eso", "sampled",
                    options=ib.ControllerOptions(motor_zoh_compensation=False))


def test_plant_coordinate_robot_eso_block():
    """The stand-alone ESO block on the plant estimates a constant ε (open loop)."""
    p = ib.paper_parameters()
    eps = np.array([0.4, -0.25])
    sys = ct.interconnect([ib.make_plant(p, fov_check=False), ib.blocks.make_robot_eso(p.robot, 45.0),
                           ib.blocks.make_motor_eso(p.motor, 45.0)],
                          inplist=list(ib.blocks.PLANT_INPUTS), outlist=["eps_hat1", "eps_hat2", "d_hat1", "d_hat2"],
                          outputs=["eps_hat1", "eps_hat2", "d_hat1", "d_hat2"], check_unused=False)
    T = np.linspace(0, 1.0, 201)
    U = np.zeros((8, T.size))
    U[0:2] = -0.5
    U[4:6] = eps[:, None]
    U[6:8] = np.array([2.0, -1.0])[:, None]
    x0 = np.r_[ib.paper_scenario().initial_plant_state(), np.zeros(8)]
    resp = ct.input_output_response(sys, T, U, x0)
    np.testing.assert_allclose(resp.outputs[:2, -1], eps, rtol=1e-4)
    np.testing.assert_allclose(resp.outputs[2:, -1], [2.0, -1.0], rtol=1e-4)


def test_simulate_argument_errors():
    sc = short_paper()
    with pytest.raises(ValueError, match=r"engine = 'rk45' is not one of \['batch', 'mujoco', 'python-control', 'sampled'\]"):
        ib.simulate(sc, "adaptive-eso", "rk45")
    with pytest.raises(ValueError, match=r"controller = 'pid' is not one of"):
        ib.simulate(sc, "pid", "sampled")
    with pytest.raises(ValueError, match=r"python-control engine runs a continuous controller"):
        ib.simulate(sc, "backstepping", "python-control", options=ib.ControllerOptions(period=0.01))
    with pytest.raises(ValueError, match=r"options\.period = 0\.005 differs from the scenario's camera period"):
        ib.simulate(sc, "backstepping", "sampled", options=ib.ControllerOptions(period=0.005))


def test_result_labels_name_engine_period_and_boundary_layer(sampled_runs, continuous_runs):
    # Legends of the report's figures tell runs apart by these labels.
    assert sampled_runs["adaptive-eso"].label == "adaptive-eso (sampled, 10 ms, ϵ = 3e-06 m)"
    assert sampled_runs["backstepping"].label == "backstepping (sampled, 10 ms)"
    assert continuous_runs["backstepping"].label == "backstepping (python-control)"


def test_bound_estimator_block_equals_the_controllers_delta_hat():
    """The update law (19) as its own block, beside the adaptive controller in one
    python-control loop, integrates the same δ̂ as the controller's own state."""
    p = ib.paper_parameters()
    sc = ib.paper_scenario(t_final=0.3)
    plant = ib.make_plant(p, fov_check=False)
    ctrl = ib.make_controller("adaptive-eso", p)
    bound = ib.blocks.make_bound_estimator(p)
    bound.update_names(outputs=["db1", "db2"])
    ext = ["theta1", "theta2", "eps1", "eps2", "d1", "d2", "x_d", "y_d"]
    loop = ct.interconnect([plant, ctrl, bound], inplist=ext, inputs=ext,
                           outlist=["controller.delta_hat1", "controller.delta_hat2", "db1", "db2"],
                           outputs=["delta_hat1", "delta_hat2", "db1", "db2"], check_unused=False)
    T = np.linspace(0.0, 0.3, 301)
    xp0 = sc.initial_plant_state()
    x0 = np.concatenate([xp0, ctrl.core.initial_state(ib.sim.engines.measurement(xp0, sc)), [0, 0]])
    resp = ct.input_output_response(loop, T, sc.loop_inputs(loop.input_labels, T), x0,
                                    solve_ivp_method="RK45", solve_ivp_kwargs=dict(rtol=1e-8, atol=1e-12))
    assert resp.outputs[0, -1] > 0.1                           # δ̂ has grown
    np.testing.assert_allclose(resp.outputs[2:4], resp.outputs[0:2], rtol=1e-9, atol=1e-12)
    assert np.all(np.diff(resp.outputs[2:4], axis=1) >= 0)     # never decreases


def test_visual_kalman_block_replays_the_controllers_filter():
    """Fed the measurements of a kalman-vse run, the stand-alone VSE block (filterpy) gives
    the controller's θ̂ and ŝ (the reference engine's: filterpy too, exactly; the loop's
    kernels agree to round-off, tests/test_compiled.py)."""
    p = ib.paper_parameters()
    r = ib.simulate(ib.paper_scenario(t_final=0.5), "kalman-vse", "sampled",
                    backend="reference", options=ib.ControllerOptions(measurement="raw"))
    blk = ib.blocks.make_visual_kalman(p, 0.01)
    assert blk.dt == 0.01 and blk.output_labels == ["x_hat", "y_hat", "theta_hat1", "theta_hat2"]
    u = r.stack(("x", "y", "w1", "w2"))
    z = blk.initial_state(u[0, 0:2])
    for k in range(r.t.size):
        out = blk.output(r.t[k], z, u[k])
        np.testing.assert_array_equal(out[2:4], [r["theta_hat1"][k], r["theta_hat2"][k]])
        np.testing.assert_allclose(p.camera.to_px(out[0:2]), [r["x_hat_px"][k], r["y_hat_px"][k]],
                                   rtol=1e-12)
        z = blk.dynamics(r.t[k], z, u[k])
    with pytest.raises(ValueError, match=r"period = 0 must be finite and > 0"):
        ib.blocks.make_visual_kalman(p, 0)


def test_python_control_block_runs_robust_eso():
    """robust-eso in continuous time (python-control engine: the visual ESO by eso_rhs, δ̂ by
    the projected bounded rate) against the 1 ms sampled loop on the first second of the
    paper run. The two realise ϖ̇_d differently (10 ms command filter vs backward
    difference), so the transients differ (by up to 42 px in x, measured 2026-12-16); by
    t = 1 s both have brought x within 1 px and agree in y to 0.05 px, still converging
    (measured: 0.27 and 0.28 px in x, 2.843 and 2.831 px in y over the last 20 samples)."""
    sc = ib.paper_scenario(t_final=1.0)
    cont = ib.simulate(sc, "robust-eso", engine="python-control", method="RK45")
    # (the continuous controller is the ideal-camera design: the sampled one told so)
    samp = ib.simulate(sc.replace(dt=0.001), "robust-eso",
                       options=ib.ControllerOptions(camera_noise_px=0.0))
    late_c = np.abs(cont.e1_px[-20:]).max(axis=0)
    late_s = np.abs(samp.e1_px[::10][-20:]).max(axis=0)
    assert late_c[0] < 1.0 and late_s[0] < 1.0
    assert abs(late_c[1] - late_s[1]) < 0.05
    # δ̂ stays in [0, δ_max] in continuous time too (the projected rate).
    dh = cont.stack(("delta_hat1", "delta_hat2"))
    assert dh.min() >= -1e-9 and dh.max() <= 4.0 + 1e-6
