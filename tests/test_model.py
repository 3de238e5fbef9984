"""Right-hand sides of the model equations, against hand-computed values and 3-D geometry."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ibvt_ctrl as ib
from ibvt_ctrl.model import (
    camera_rhs,
    coriolis_matrix,
    image_jacobian,
    interaction_matrices,
    motor_rhs,
    project,
    robot_rhs,
    target_velocity_in_camera,
    torque_rate_disturbance,
    wheel_to_body,
    world_to_camera,
)

P = ib.paper_parameters()
CAM, ROBOT, MOTOR = P.camera, P.robot, P.motor


def printed_interaction_matrices(s, camera):
    """Φ and T exactly as printed in the paper's eq. 3 (with its two misprints)."""
    lam = camera.focal_length
    x, y = s
    Z = lam * camera.height / y
    Phi = np.array([[-x / (y * Z), lam / Z], [-y / Z, 0.0]])
    T = np.array([[-x / Z, -(lam**2 + x**2) / lam], [y / Z, -x * y / lam]])
    return Phi, T


# ----------------------------------------------------------------- hand-computed values
def test_camera_rhs_hand_value():
    # s = [0.01, 0.02] m, λ = 0.035 m, h = 0.1 m  =>  Z = λh/y = 0.175 m.
    # η = [0.3, 0.2], θ = [0.4, -0.5]. By hand (exact fractions):
    # ẋ = -(x/Z)θ1 + (λ/Z)θ2 + (x/Z)ν - (λ²+x²)/λ ω = -0.113285714...
    # ẏ = -(y/Z)θ1 + (y/Z)ν - (xy/λ) ω = -0.012571428...
    s_dot = camera_rhs([0.01, 0.02], [0.3, 0.2], [0.4, -0.5], CAM)
    np.testing.assert_allclose(s_dot, [-0.11328571428571428, -0.012571428571428572], rtol=1e-13)


def test_interaction_matrices_hand_value():
    Phi, T = interaction_matrices([0.01, 0.02], CAM)
    np.testing.assert_allclose(Phi, [[-0.01 / 0.175, 0.035 / 0.175], [-0.02 / 0.175, 0.0]],
                               rtol=1e-14)
    np.testing.assert_allclose(T, [[0.01 / 0.175, -(0.035**2 + 0.01**2) / 0.035],
                                   [0.02 / 0.175, -0.01 * 0.02 / 0.035]], rtol=1e-14)


def test_robot_rhs_hand_value():
    # ϖ = [2, 1], τ = [0.1, 0.05], ε = [0.01, -0.02]; C̄ϖ = [c(ω1-ω2)ω2, -c(ω1-ω2)ω1];
    # M̄⁻¹ by the 2×2 cofactor formula, exact fractions: [1.91289507..., 1.43543825...].
    w_dot = robot_rhs([2.0, 1.0], [0.1, 0.05], [0.01, -0.02], ROBOT)
    np.testing.assert_allclose(w_dot, [1.9128950735764556, 1.4354382597568778], rtol=1e-13)


def test_coriolis_is_skew():
    C = coriolis_matrix([3.0, -1.0], ROBOT)
    np.testing.assert_allclose(C, [[0.0, 4 * 1.125e-3], [-4 * 1.125e-3, 0.0]], rtol=1e-15)
    # Skew-symmetric: the Coriolis term does no work, ϖᵀC̄ϖ = 0.
    w = np.array([3.0, -1.0])
    assert abs(w @ C @ w) < 1e-18


def test_motor_rhs_hand_value():
    # τ̇ = -Rτ - K1ϖ + K2u + d with R = 135.25, K1 = 30.942, K2 = 85.95:
    # left: -13.525 - 61.884 + 85.95 + 0.5 = 11.041; right: -27.05 - 92.826 - 85.95 + 0.6.
    tau_dot = motor_rhs([0.1, 0.2], [2.0, 3.0], [1.0, -1.0], [0.5, 0.6], MOTOR)
    np.testing.assert_allclose(tau_dot, [11.041, -205.226], rtol=1e-13)


def test_voltage_disturbance_reading():
    # eq. 11: d = -K2 d̄.
    np.testing.assert_allclose(torque_rate_disturbance([1.0, -2.0], MOTOR), [-85.95, 171.9])


def test_kinematics_sign_convention():
    # Equal wheel speeds: straight ahead at v = r ω_wheel; left wheel faster: ω > 0 (right turn).
    np.testing.assert_allclose(wheel_to_body([2.0, 2.0], ROBOT), [0.1, 0.0], atol=1e-16)
    v, om = wheel_to_body([2.0, 1.0], ROBOT)
    assert v == pytest.approx(0.075) and om == pytest.approx(0.05 / (2 * 0.5))


def test_plant_vector_layout_names_its_entries():
    from ibvt_ctrl.model import plant as pl
    vec = pl.plant_vector(P)
    assert vec.shape == (pl.PLANT_VECTOR_SIZE,) == (sum(n for _, n in pl.PLANT_VECTOR),)
    assert vec[pl.PLANT_LAM] == CAM.focal_length and vec[pl.PLANT_H] == CAM.height
    assert vec[pl.PLANT_C] == ROBOT.coriolis_coeff
    np.testing.assert_array_equal(vec[pl.PLANT_J_BAR:pl.PLANT_J_BAR + 4], np.ravel(ROBOT.J_bar_matrix))
    np.testing.assert_array_equal(vec[pl.PLANT_B:pl.PLANT_B + 4], np.ravel(ROBOT.B_matrix))
    for at, diagonal in zip((pl.PLANT_R, pl.PLANT_K1, pl.PLANT_K2), MOTOR.diagonals):
        np.testing.assert_array_equal(vec[at:at + 2], diagonal)


# ----------------------------------------------------------------- batch axis
def test_rhs_batch_axis_equals_loop(rng):
    n = 7
    s = np.column_stack([rng.uniform(-0.015, 0.015, n), rng.uniform(0.001, 0.015, n)])
    eta, theta = rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
    w, tau, eps = rng.normal(size=(n, 2)), rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
    u, d = rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
    batch = (camera_rhs(s, eta, theta, CAM), robot_rhs(w, tau, eps, ROBOT),
             motor_rhs(tau, w, u, d, MOTOR), wheel_to_body(w, ROBOT))
    for k in range(n):
        single = (camera_rhs(s[k], eta[k], theta[k], CAM), robot_rhs(w[k], tau[k], eps[k], ROBOT),
                  motor_rhs(tau[k], w[k], u[k], d[k], MOTOR), wheel_to_body(w[k], ROBOT))
        for b, one in zip(batch, single):
            np.testing.assert_allclose(b[k], one, rtol=1e-14, atol=1e-300)
    # A second batch axis works too.
    out = camera_rhs(s.reshape(1, n, 2), eta.reshape(1, n, 2), theta.reshape(1, n, 2), CAM)
    assert out.shape == (1, n, 2)


# ----------------------------------------------------------------- 3-D geometry
def _image_velocity_from_geometry(X, Z, psi, v, om, q_dot, dt=1e-6):
    """ṡ by central differences of the pinhole projection of a moving 3-D configuration."""
    p0 = np.zeros(2)
    q0 = ib.model.camera_to_world([X, Z], p0, psi)
    _, z_c = ib.model.camera_axes(psi)

    def s_at(t):
        p = p0 + v * z_c * t
        q = q0 + np.asarray(q_dot) * t
        return project(world_to_camera(p, psi + om * t, q), CAM)

    return (s_at(dt) - s_at(-dt)) / (2 * dt)


geometry = dict(
    X=st.floats(-1.0, 1.0), Z=st.floats(0.3, 8.0), psi=st.floats(-3.1, 3.1),
    v=st.floats(-1.0, 1.0), om=st.floats(-1.0, 1.0),
    qx=st.floats(-1.0, 1.0), qz=st.floats(-1.0, 1.0))


@settings(max_examples=200, deadline=None)
@given(**geometry)
def test_interaction_model_matches_3d_projection(X, Z, psi, v, om, qx, qz):
    """eq. 3 (corrected) equals the time derivative of the projection of eqs. 1-2."""
    s = project([X, Z], CAM)
    theta = target_velocity_in_camera([qx, qz], psi)
    expected = _image_velocity_from_geometry(X, Z, psi, v, om, [qx, qz])
    got = camera_rhs(s, [v, om], theta, CAM)
    # Central difference with dt = 1e-6 s: truncation O(dt²·|s⃛|), round-off ~1e-16·|s|/dt.
    np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(X=st.floats(0.05, 1.0), Z=st.floats(0.3, 8.0), v=st.floats(0.1, 1.0),
       qz=st.floats(0.1, 1.0))
def test_printed_eq3_does_not_match_projection(X, Z, v, qz):
    """The matrices as printed (Φ11 = -x/(yZ), T11 = -x/Z) give a wrong ẋ whenever x ≠ 0."""
    s = project([X, Z], CAM)
    theta = target_velocity_in_camera([0.0, qz], 0.0)
    expected = _image_velocity_from_geometry(X, Z, 0.0, v, 0.0, [0.0, qz])
    Phi, T = printed_interaction_matrices(s, CAM)
    printed = Phi @ theta + T @ np.array([v, 0.0])
    assert abs(printed[0] - expected[0]) > 1e-3 * abs(expected[0]) + 1e-6
    # Row 2 as printed is right (docs/model.md, "Misprints corrected").
    np.testing.assert_allclose(printed[1], expected[1], rtol=1e-6, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-0.018, 0.018), y=st.floats(1e-5, 0.018))
def test_det_J_closed_form(x, y):
    """det J = det T · det J̄ = (λy/Z)(-r²/2b) = -y² r² / (2 b h) ≠ 0 for y > 0."""
    _, J = image_jacobian([x, y], CAM, ROBOT)
    r, b, h = ROBOT.wheel_radius, ROBOT.half_width, CAM.height
    expected = -(y**2) * r**2 / (2 * b * h)
    assert np.linalg.det(J) == pytest.approx(expected, rel=1e-9)
    assert expected != 0.0


@settings(max_examples=100, deadline=None)
@given(x=st.floats(-0.018, 0.018),
       y=st.one_of(st.just(0.0), st.floats(1e-9, 0.018), st.floats(-0.018, -1e-9)),
       Z=st.floats(0.1, 10.0))
def test_det_T_vanishes_exactly_when_y_is_zero(x, y, Z):
    """For any depth Z, det T(x, y, Z) = λy/Z: zero exactly when y = 0 (|y| >= 1 nm keeps
    the product out of floating-point underflow)."""
    lam = CAM.focal_length
    T = np.array([[x / Z, -(lam**2 + x**2) / lam], [y / Z, -x * y / lam]])
    det = T[0, 0] * T[1, 1] - T[0, 1] * T[1, 0]
    assert det == pytest.approx(lam * y / Z, rel=1e-9, abs=1e-15)
    assert (det == 0.0) == (y == 0.0)


@pytest.mark.parametrize("y", [0.0, -1e-4])
def test_horizon_raises(y):
    with pytest.raises(ib.SingularInteractionError, match=r"y <= 0 \(target at or above the horizon"):
        interaction_matrices([0.001, y], CAM)
    with pytest.raises(ib.SingularInteractionError, match="J singular"):
        camera_rhs([0.001, y], [0, 0], [0, 0], CAM)


def test_non_finite_raises():
    with pytest.raises(ib.DivergenceError, match="image point s is not finite"):
        camera_rhs([np.nan, 0.01], [0, 0], [0, 0], CAM)
    with pytest.raises(ib.DivergenceError, match="camera input η or θ is not finite"):
        camera_rhs([0.0, 0.01], [np.inf, 0], [0, 0], CAM)
    with pytest.raises(ib.DivergenceError, match="robot state ϖ or input τ, ε is not finite"):
        robot_rhs([0, np.nan], [0, 0], [0, 0], ROBOT)
    with pytest.raises(ib.DivergenceError, match="motor state τ or input"):
        motor_rhs([0, 0], [0, 0], [np.inf, 0], [0, 0], MOTOR)


def test_behind_camera_raises():
    with pytest.raises(ib.TargetLostError, match=r"Z <= 0 \(target behind the camera\)"):
        project([0.1, -0.5], CAM)


def test_field_of_view_check():
    half = CAM.half_extent
    ib.model.check_image_point(half * 0.999, CAM, fov=True)  # inside: no error
    with pytest.raises(ib.TargetLostError, match=r"outside the 512×512 image .* s = \[257"):
        ib.model.check_image_point(CAM.from_px([257.0, 10.0]), CAM, fov=True)
