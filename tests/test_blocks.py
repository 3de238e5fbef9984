"""python-control blocks: signal names, right-hand sides, the plant against solve_ivp."""
import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import ibvt_ctrl as ib
from ibvt_ctrl.model import camera_rhs, motor_rhs, robot_rhs, wheel_to_body

P = ib.paper_parameters()


def names(sys, kind):
    return [sys.input_labels, sys.output_labels, sys.state_labels][["in", "out", "state"].index(kind)]


def test_signal_names_match_design():
    # docs/design.md §5.1, exactly.
    cam, rob, mot, plant = (ib.make_camera(P.camera), ib.make_robot(P.robot),
                            ib.make_motor(P.motor), ib.make_plant(P))
    assert (names(cam, "state"), names(cam, "in"), names(cam, "out")) == (
        ["x", "y"], ["v", "omega", "theta1", "theta2"], ["x", "y", "Z"])
    assert (names(rob, "state"), names(rob, "in"), names(rob, "out")) == (
        ["w1", "w2"], ["tau1", "tau2", "eps1", "eps2"], ["w1", "w2", "v", "omega"])
    assert (names(mot, "state"), names(mot, "in"), names(mot, "out")) == (
        ["tau1", "tau2"], ["u1", "u2", "w1", "w2", "d1", "d2"], ["tau1", "tau2"])
    assert names(plant, "state") == ["x", "y", "w1", "w2", "tau1", "tau2"]
    assert names(plant, "in") == ["u1", "u2", "theta1", "theta2", "eps1", "eps2", "d1", "d2"]
    assert names(plant, "out") == ["x", "y", "Z", "w1", "w2", "tau1", "tau2", "v", "omega"]
    assert all(isinstance(b, ct.NonlinearIOSystem) for b in (cam, rob, mot, plant))


def test_blocks_call_the_model_functions(rng):
    s, eta, theta = np.array([0.004, 0.006]), rng.normal(size=2), rng.normal(size=2)
    w, tau, eps = rng.normal(size=2), rng.normal(size=2), rng.normal(size=2)
    u, d = rng.normal(size=2), rng.normal(size=2)
    cam, rob, mot = ib.make_camera(P.camera), ib.make_robot(P.robot), ib.make_motor(P.motor)
    np.testing.assert_array_equal(cam.dynamics(0.0, s, np.r_[eta, theta]),
                                  camera_rhs(s, eta, theta, P.camera))
    np.testing.assert_array_equal(cam.output(0.0, s, np.r_[eta, theta]),
                                  [s[0], s[1], P.camera.focal_length * P.camera.height / s[1]])
    np.testing.assert_array_equal(rob.dynamics(0.0, w, np.r_[tau, eps]), robot_rhs(w, tau, eps, P.robot))
    np.testing.assert_array_equal(rob.output(0.0, w, np.r_[tau, eps]),
                                  np.r_[w, wheel_to_body(w, P.robot)])
    np.testing.assert_array_equal(mot.dynamics(0.0, tau, np.r_[u, w, d]),
                                  motor_rhs(tau, w, u, d, P.motor))


def test_plant_dynamics_is_the_stacked_blocks(rng):
    plant = ib.make_plant(P)
    x = np.r_[0.004, 0.006, rng.normal(size=4)]
    inp = rng.normal(size=8)
    w = x[2:4]
    eta = wheel_to_body(w, P.robot)
    expected = np.r_[camera_rhs(x[:2], eta, inp[2:4], P.camera),
                     robot_rhs(w, x[4:6], inp[4:6], P.robot),
                     motor_rhs(x[4:6], w, inp[0:2], inp[6:8], P.motor)]
    np.testing.assert_allclose(plant.dynamics(0.0, x, inp), expected, rtol=1e-14)


def _independent_rhs(t, z, u_const):
    """The plant of eqs. 12-14 written out again in scalars, independent of the library,
    with the paper's §IV numbers and docs/design.md §4 choices."""
    x, y, w1, w2, t1, t2 = z
    lam, h, r, b, c = 0.035, 0.10, 0.05, 0.5, 1.125e-3
    Z = lam * h / y
    v, om = r / 2 * (w1 + w2), r / (2 * b) * (w1 - w2)
    xd = x / Z * v - (lam**2 + x**2) / lam * om
    yd = y / Z * v - x * y / lam * om
    m11, m12 = 0.0746, -0.0296
    det = m11 * m11 - m12 * m12
    f1 = t1 - c * (w1 - w2) * w2
    f2 = t2 + c * (w1 - w2) * w1
    w1d = (m11 * f1 - m12 * f2) / det
    w2d = (-m12 * f1 + m11 * f2) / det
    t1d = -135.25 * t1 - 30.942 * w1 + 85.95 * u_const[0]
    t2d = -135.25 * t2 - 30.942 * w2 + 85.95 * u_const[1]
    return [xd, yd, w1d, w2d, t1d, t2d]


def test_open_loop_step_matches_solve_ivp():
    """Voltage step (u = [-1.0, -0.6] V) on the still scenario: python-control's
    interconnected plant against scipy's solve_ivp of independently written equations."""
    sc = ib.still_scenario(t_final=1.5)
    res = ib.simulate_open_loop(sc, (-1.0, -0.6))
    ref = solve_ivp(_independent_rhs, (0.0, 1.5), sc.initial_plant_state(), args=((-1.0, -0.6),),
                    t_eval=res.t, rtol=1e-10, atol=1e-12, method="DOP853")
    # Both integrate to tight tolerances (rtol 1e-8 / 1e-10); the difference is integrator error.
    for k, name in enumerate(ib.blocks.PLANT_STATES):
        np.testing.assert_allclose(res[name], ref.y[k], rtol=1e-6,
                                   atol=1e-6 * np.max(np.abs(ref.y[k])), err_msg=name)
    # Something happened: the robot backs off and turns, the image point moves.
    assert res["v"][-1] < -0.05 and res["omega"][-1] < 0.0
    assert np.linalg.norm(res.s_px[-1] - res.s_px[0]) > 50


def test_block_errors_carry_time_and_state():
    cam = ib.make_camera(P.camera)
    with pytest.raises(ib.SingularInteractionError, match=r"y <= 0 .* at t = 1\.5 s; state = \[ ?0\.001, -0\.001\]"):
        cam.dynamics(1.5, np.array([0.001, -0.001]), np.zeros(4))
    with pytest.raises(ib.TargetLostError, match=r"outside the 512×512 image .* at t = 2 s"):
        cam.output(2.0, P.camera.from_px(np.array([300.0, 10.0])), np.zeros(4))
    # fov_check=False keeps only the mathematical conditions.
    ib.make_camera(P.camera, fov_check=False).output(
        2.0, P.camera.from_px(np.array([300.0, 10.0])), np.zeros(4))
    rob = ib.make_robot(P.robot)
    with pytest.raises(ib.DivergenceError, match=r"not finite; signal .* at t = 0\.25 s"):
        rob.dynamics(0.25, np.array([np.nan, 0.0]), np.zeros(4))


def test_target_lost_in_open_loop_paper_scenario():
    # The paper's target moves fast sideways (θ2 up to 3.6 m/s at Z = 0.25 m): with no
    # control it leaves the image within a tenth of a second.
    with pytest.raises(ib.TargetLostError, match=r"outside the 512×512 image.*at t = 0\.0[5-9]\d* s"):
        ib.simulate_open_loop(ib.paper_scenario(fov_check=True), (0.0, 0.0), t_final=1.0)


def test_interconnect_zero_pass_does_not_raise():
    # python-control evaluates outputs with internal inputs at zero; that must be harmless.
    plant = ib.make_plant(P)
    x0 = ib.paper_scenario().initial_plant_state()
    out = plant.output(0.0, x0, np.zeros(8))
    np.testing.assert_allclose(out[:2], x0[:2])


@pytest.mark.parametrize("world", [False, True])
@pytest.mark.parametrize("controller", ["backstepping", "adaptive-eso", "robust-eso"])
def test_flat_closed_loop_is_the_nested_loop(world, controller):
    """The engine's one-level loop has the nested loop's signals, states and right-hand
    side: the same block functions are called with the same signals, so the two agree to
    the last bit at any state and input."""
    from ibvt_ctrl.blocks.controllers import flat_closed_loop, make_closed_loop

    p = ib.paper_parameters()
    if world:
        sc = ib.get_scenario("world-line")
        plant = ib.blocks.make_world_plant(p, sc.target, fov_check=False)
    else:
        plant = ib.make_plant(p, fov_check=False)
    ctrl = ib.make_controller(controller, p)
    nested, flat = make_closed_loop(plant, ctrl), flat_closed_loop(plant, ctrl)
    assert len(flat.syslist) == len(plant.syslist) + 1
    assert (flat.state_labels, flat.input_labels, flat.output_labels) == \
        (nested.state_labels, nested.input_labels, nested.output_labels)
    rng = np.random.default_rng(7)
    for _ in range(3):
        x = 1e-2 * rng.standard_normal(nested.nstates)
        x[:4] += [0.1, 0.05, 1.0, 2.0]           # x, y [m/m]; wheel speeds [rad/s]
        if world:
            x[6:9] = sc.pose0
        u = 1e-2 * rng.standard_normal(nested.ninputs)
        np.testing.assert_array_equal(flat._rhs(0.3, x, u), nested._rhs(0.3, x, u))
        np.testing.assert_array_equal(flat._out(0.3, x, u), nested._out(0.3, x, u))


def test_last_output_caches_one_state_and_returns_copies():
    from ibvt_ctrl.blocks._util import last_output

    calls = []

    @last_output
    def out(t, x, u, params):
        calls.append(1)
        return np.asarray(x) + np.asarray(u)

    a = out(0.0, np.array([1.0, 2.0]), np.array([3.0, 4.0]), {})
    a[0] = 99.0                                   # the caller's copy
    b = out(1.0, np.array([1.0, 2.0]), np.array([3.0, 4.0]), {})
    np.testing.assert_array_equal(b, [4.0, 6.0])
    assert len(calls) == 1
    out(1.0, np.array([1.0, 2.0]), np.array([3.0, 5.0]), {})    # another input
    assert len(calls) == 2

    @last_output(inputs=False)
    def state_only(t, x, u, params):
        calls.append(1)
        return np.asarray(x) * 2.0

    state_only(0.0, np.array([1.0]), np.array([0.0]), {})
    state_only(0.0, np.array([1.0]), np.array([7.0]), {})
    assert len(calls) == 3
