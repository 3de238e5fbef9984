"""The control law and the estimators, tested on their right-hand sides.

The strongest check of the algebra of §III: with the derivative estimates replaced by the
true derivatives of ϖ_d and τ_d along the flow (central differences), the closed-loop
errors obey exactly the error dynamics the paper derives, eqs. 21, 30 and 38.
"""
import numpy as np
import pytest

import ibvt_ctrl as ib
from ibvt_ctrl.laws import (
    ControllerCore,
    ControllerOptions,
    DiscreteESO,
    bound_rate,
    eso_rhs,
    lyapunov,
    smooth_sign,
    virtual_torque,
    virtual_wheel_speed,
    voltage_law,
)
from ibvt_ctrl.model import camera_rhs, motor_rhs, robot_rhs, wheel_to_body

P = ib.paper_parameters().replace(gains=ib.GainParams(W=3e-5, sgn_boundary_layer=2e-6))
G = P.gains
B = P.robot.B_matrix


def _error_dynamics_check(adaptive: bool, rng):
    """Return (lhs, rhs) pairs of eqs. 21, 30, 38 at a random state."""
    s = np.array([rng.uniform(-0.01, 0.01), rng.uniform(0.002, 0.012)])
    sd = P.camera.from_px([0.0, 10.0])
    w, tau = rng.normal(size=2), 0.1 * rng.normal(size=2)
    delta = np.abs(rng.normal(size=2))
    eps_hat, d_hat = rng.normal(size=2), rng.normal(size=2)      # frozen estimates
    theta, eps, d = rng.normal(size=2), rng.normal(size=2), rng.normal(size=2)  # constant
    W_inv = np.linalg.inv(G.matrix("W"))

    def flow(s, w, tau, delta):
        s_dot = camera_rhs(s, wheel_to_body(w, P.robot), theta, P.camera)
        w_dot = robot_rhs(w, tau, eps, P.robot)
        e1, Phi, _, _ = virtual_wheel_speed(s, sd, delta, P.camera, P.robot, G, adaptive=adaptive)
        return s_dot, w_dot, (bound_rate(Phi, e1, W_inv) if adaptive else 0 * delta)

    def along(f, h, s, w, tau, delta):
        """Central difference of f along the flow (τ does not enter f)."""
        ds, dw, dd = flow(s, w, tau, delta)
        return (f(s + h * ds, w + h * dw, delta + h * dd)
                - f(s - h * ds, w - h * dw, delta - h * dd)) / (2 * h)

    def w_d_of(s, w, delta):
        return virtual_wheel_speed(s, sd, delta, P.camera, P.robot, G, adaptive=adaptive)[3]

    def w_d_dot_of(s, w, delta):
        return along(w_d_of, 1e-5, s, w, tau, delta)

    def tau_d_of(s, w, delta):
        e1, _, J, w_d = virtual_wheel_speed(s, sd, delta, P.camera, P.robot, G, adaptive=adaptive)
        return virtual_torque(w, e1, J, w - w_d, w_d_dot_of(s, w, delta), eps_hat, P.robot, G,
                              adaptive=adaptive)

    e1, Phi, J, w_d = virtual_wheel_speed(s, sd, delta, P.camera, P.robot, G, adaptive=adaptive)
    e2 = w - w_d
    w_d_dot = w_d_dot_of(s, w, delta)
    tau_d = tau_d_of(s, w, delta)
    e3 = tau - tau_d
    tau_d_dot = along(tau_d_of, 1e-4, s, w, tau, delta)
    u = voltage_law(tau, w, e2, e3, tau_d_dot, d_hat, P.robot, P.motor, G, adaptive=adaptive)
    s_dot, w_dot, _ = flow(s, w, tau, delta)
    tau_dot = motor_rhs(tau, w, u, d, P.motor)
    G1, G2, G3 = (G.matrix(n) for n in ("Gamma1", "Gamma2", "Gamma3"))
    sig = G.sigma
    if adaptive:
        sgn = smooth_sign(Phi.T @ e1, G.sgn_boundary_layer)
        rhs21 = -G1 @ e1 + J @ e2 + Phi @ theta - Phi @ (sgn * delta)
        rhs30 = -G2 @ e2 - J.T @ e1 + B @ e3 + (eps - eps_hat) - e2 / (4 * sig)
        rhs38 = -G3 @ e3 - B.T @ e2 + (d - d_hat) - e3 / (4 * sig)
    else:  # standard backstepping: the same with g1 = g2 = g3 = 0
        rhs21 = -G1 @ e1 + J @ e2 + Phi @ theta
        rhs30 = -G2 @ e2 - J.T @ e1 + B @ e3 + eps
        rhs38 = -G3 @ e3 - B.T @ e2 + d
    return [(s_dot, rhs21), (w_dot - w_d_dot, rhs30), (tau_dot - tau_d_dot, rhs38)]


@pytest.mark.parametrize("adaptive", [True, False])
@pytest.mark.parametrize("seed", range(5))
def test_error_dynamics_eqs_21_30_38(adaptive, seed):
    rng = np.random.default_rng(seed)
    for (lhs, rhs), eq in zip(_error_dynamics_check(adaptive, rng), (21, 30, 38)):
        # eq. 21 is exact algebra; 30 and 38 go through nested central differences
        # (steps 1e-5 and 1e-4 s) whose truncation and round-off stay below 1e-5 relative.
        np.testing.assert_allclose(lhs, rhs, rtol=1e-5, atol=1e-6 * (1 + np.abs(rhs).max()),
                                   err_msg=f"eq. {eq}")


def test_virtual_wheel_speed_solves_eq_39():
    s = np.array([0.004, 0.006])
    sd = np.array([0.0, 0.0007])
    delta = np.array([0.5, 3.6])
    e1, Phi, J, w_d = virtual_wheel_speed(s, sd, delta, P.camera, P.robot, P.gains)
    # J ϖ_d = -(Γ1 e1 + Φ sgn(Φᵀe1) ⊙ δ̂)  (eq. 39), with tanh(·/ϵ) for the boundary layer.
    sgn = np.tanh(Phi.T @ e1 / P.gains.sgn_boundary_layer)
    np.testing.assert_allclose(J @ w_d, -(4.0 * e1 + Phi @ (sgn * delta)), rtol=1e-12)
    exact = ib.paper_parameters().gains
    e1, Phi, J, w_d = virtual_wheel_speed(s, sd, delta, P.camera, P.robot, exact)
    np.testing.assert_allclose(J @ w_d, -(4.0 * e1 + Phi @ (np.sign(Phi.T @ e1) * delta)), rtol=1e-12)


def test_bound_rate_is_eq_19_and_nonnegative(rng):
    Phi = rng.normal(size=(10, 2, 2))
    e1 = rng.normal(size=(10, 2))
    W_inv = np.linalg.inv(np.diag([2e-5, 5e-5]))
    rate = bound_rate(Phi, e1, W_inv)
    np.testing.assert_allclose(rate, np.abs(np.einsum("kji,kj->ki", Phi, e1)) / [2e-5, 5e-5], rtol=1e-14)
    assert np.all(rate >= 0)


def test_lyapunov_eq_42():
    V = lyapunov([1.0, 2.0], [3.0, 0.0], [0.0, 1.0], delta_tilde=[1.0, -1.0], W=np.diag([2.0, 4.0]))
    assert V == pytest.approx(0.5 * (5 + 9 + 1 + 2 + 4))
    assert lyapunov([1.0, 2.0], [3.0, 0.0], [0.0, 1.0]) == pytest.approx(7.5)


def test_eso_rhs_hand_value():
    x1d, x2d = eso_rhs(np.array([1.0]), np.array([2.0]), np.array([0.5]), np.array([3.0]), 10.0)
    # x̂1̇ = F + x̂2 - 2ρ(x̂1 - y) = 3 + 2 - 20·0.5;  x̂2̇ = -ρ²(x̂1 - y) = -100·0.5
    assert x1d[0] == pytest.approx(-5.0) and x2d[0] == pytest.approx(-50.0)


@pytest.mark.parametrize("Ts", [0.001, 0.01, 0.02, 0.1])
def test_discrete_eso_poles(Ts):
    rho = 45.0
    # "current" and "zoh" map the double pole -ρ to exp(-ρTs); Euler to 1 - ρTs.
    np.testing.assert_allclose(DiscreteESO(rho, Ts, "current").poles, np.exp(-rho * Ts), atol=1e-6)
    np.testing.assert_allclose(DiscreteESO(rho, Ts, "zoh").poles, np.exp(-rho * Ts), atol=1e-6)
    np.testing.assert_allclose(DiscreteESO(rho, Ts, "euler").poles, 1 - rho * Ts, atol=1e-6)


def test_discrete_eso_continuous_limit():
    eso = DiscreteESO(45.0, 1e-5, "current")
    # l1 ≈ 2ρTs and l2/Ts ≈ ρ²Ts for small ρTs: the gains of eq. 25.
    assert eso.l1 / 1e-5 == pytest.approx(90.0, rel=1e-3)
    assert eso.l2 / 1e-5 ** 2 == pytest.approx(45.0**2, rel=1e-3)


@pytest.mark.parametrize("form, rel", [("current", 1e-9), ("euler", 1e-9), ("zoh", 0.03)])
def test_discrete_eso_tracks_constant_disturbance(form, rel):
    """ẋ1 = F + x2 with x2 = 1.7 constant, sampled at 10 ms. The current and Euler forms
    recover x2 exactly (their fixed point has x̂1 = y); the ZOH-exact discretization of
    eq. 25 holds y constant over a sample while x1 ramps, which biases x̂2 by O(ρTs)
    (here -2 %): a reason the current form is the default."""
    Ts, rho, x2_true = 0.01, 45.0, 1.7
    eso = DiscreteESO(rho, Ts, form)
    x1, F = 0.0, 0.3
    x1h, x2h = np.zeros(1), np.zeros(1)
    for _ in range(300):
        x1h, x2h = eso.correct(x1h, x2h, x1)
        x1h, x2h = eso.predict(x1h, x2h, x1, F)
        x1 = x1 + Ts * (F + x2_true)  # exact: F, x2 constant over the sample
    assert x2h[0] == pytest.approx(x2_true, rel=rel)
    if form == "zoh":
        assert abs(x2h[0] - x2_true) > 1e-3  # the bias is real, not a loose tolerance


def test_discrete_eso_validation():
    with pytest.raises(ValueError, match=r"DiscreteESO\.form = 'tustin' must be one of"):
        DiscreteESO(45.0, 0.01, "tustin")
    with pytest.raises(ValueError, match=r"DiscreteESO\.period = 0\.0 must be finite and > 0"):
        DiscreteESO(45.0, 0.0)


def test_plant_coordinate_eso_equals_error_coordinate_eso():
    """docs/design.md §5.3: the ESO of eq. 25 equals a plant-coordinate ESO on ϖ̇ = -Cϖ + Bτ + ε
    under x̂1 = ŵ - ϖ_d when ϖ̇_d is exact. Both are integrated along the same signals:
    ϖ(t), τ(t) arbitrary smooth, ϖ_d(t) with its exact derivative."""
    from scipy.integrate import solve_ivp

    from ibvt_ctrl.laws import robot_eso_rhs
    rho = 45.0
    w = lambda t: np.array([np.sin(2 * t), 0.5 * np.cos(3 * t)])
    tau = lambda t: np.array([0.1 * np.cos(t), 0.05 * np.sin(4 * t)])
    w_d = lambda t: np.array([0.3 * np.sin(t), -0.2 * t])
    w_d_dot = lambda t: np.array([0.3 * np.cos(t), -0.2])

    def plant_form(t, z):
        a, b = robot_eso_rhs(z[:2], z[2:], w(t), tau(t), P.robot, rho)
        return np.r_[a, b]

    def error_form(t, z):
        # known part of eq. 24: f1 + g2 = Bτ - Cϖ - ϖ̇_d (see the identity in docs/design.md §5.3)
        known = robot_rhs(w(t), tau(t), np.zeros(2), P.robot) - w_d_dot(t)
        a, b = eso_rhs(z[:2], z[2:], w(t) - w_d(t), known, rho)
        return np.r_[a, b]

    z0 = np.array([0.2, -0.1, 0.0, 0.0])
    t_eval = np.linspace(0, 2, 201)
    kw = dict(t_eval=t_eval, rtol=1e-10, atol=1e-12, method="DOP853")
    pf = solve_ivp(plant_form, (0, 2), z0, **kw)
    ef = solve_ivp(error_form, (0, 2), np.r_[z0[:2] - w_d(0), z0[2:]], **kw)
    np.testing.assert_allclose(ef.y[:2] + np.array([w_d(t) for t in t_eval]).T, pf.y[:2], atol=1e-8)
    np.testing.assert_allclose(ef.y[2:], pf.y[2:], atol=1e-7)


def test_controller_core_states_and_validation():
    core = ControllerCore("adaptive-eso", P)
    assert core.state_names[:2] == ("delta_hat1", "delta_hat2") and len(core.state_names) == 14
    assert ControllerCore("backstepping", P).state_names == ("w_mem1", "w_mem2", "tau_mem1", "tau_mem2")
    with pytest.raises(ValueError, match=r"controller = 'pid' is not one of \['adaptive-eso', 'backstepping', 'kalman-vse', 'robust-eso'\]"):
        ControllerCore("pid", P)
    with pytest.raises(ValueError, match=r"derivative = 'backward' needs a sampled controller"):
        ControllerCore("adaptive-eso", P, ControllerOptions(derivative="backward"))
    with pytest.raises(ValueError, match=r"ControllerOptions\.voltage_limit = -1 must be None or finite and > 0"):
        ControllerOptions(voltage_limit=-1)
    with pytest.raises(ValueError, match=r"ControllerOptions\.eso_form = 'exact' must be one of"):
        ControllerOptions(eso_form="exact")
    with pytest.raises(ValueError, match=r"controller state has 3 entries"):
        core.evaluate(np.zeros(3), np.ones(9))


def test_controller_core_batch_equals_loop(rng):
    core = ControllerCore("adaptive-eso", P, ControllerOptions(period=0.01))
    meas = np.column_stack([rng.uniform(-0.01, 0.01, 4), rng.uniform(0.002, 0.01, 4),
                            rng.uniform(0.3, 5, 4), rng.normal(size=(4, 4)),
                            np.tile(P.camera.from_px([0, 10]), (4, 1))])
    x0 = core.initial_state(meas)
    state = x0 + 0.01 * rng.normal(size=x0.shape)
    out = core.outputs(state, core.evaluate(state, meas))
    for k in range(4):
        # the step kernel (one run) gives the batched numpy evaluation's outputs
        np.testing.assert_allclose(core.step(state[k], meas[k])[0], out[k], rtol=1e-12,
                                   atol=1e-300)
        np.testing.assert_allclose(core.outputs(state[k], core.evaluate(state[k], meas[k])), out[k],
                                   rtol=1e-13)
