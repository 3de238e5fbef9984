"""Parameter dataclasses: the paper's values, the physical-motor constructor, validation."""
import dataclasses
import math

import numpy as np
import pytest

import ibvt_ctrl as ib
from ibvt_ctrl.params import CameraParams, GainParams, MotorParams, Parameters, RobotParams


def test_paper_values(p):
    # Values printed in the paper's §IV.
    np.testing.assert_array_equal(p.robot.M_matrix, [[0.0746, -0.0296], [-0.0296, 0.0746]])
    assert p.robot.coriolis_coeff == 1.125e-3
    assert p.motor.R == (135.25, 135.25)
    assert p.motor.K1 == (30.942, 30.942)
    assert p.motor.K2 == (85.95, 85.95)
    assert p.camera.focal_length == 0.035
    assert p.camera.resolution == (512, 512)
    for name in ("Gamma1", "Gamma2", "Gamma3"):
        np.testing.assert_array_equal(p.gains.matrix(name), 4.0 * np.eye(2))
    assert (p.gains.rho1, p.gains.rho2, p.gains.sigma) == (45.0, 45.0, 0.3)


def test_design_choices(p):
    # docs/design.md §4.1–4.3: pixel pitch 36 mm / 512, h = 0.10 m, r = 0.05 m, b = 0.5 m.
    assert p.camera.pixel_pitch == pytest.approx(70.3125e-6, rel=1e-15)
    assert p.camera.focal_length_px == pytest.approx(497.777_777_8, rel=1e-9)
    assert p.camera.height == 0.10
    assert (p.robot.wheel_radius, p.robot.half_width) == (0.05, 0.5)
    # With m_c = 30 kg and d = 0.3 m these give the printed Coriolis coefficient
    # r³ m_c d / (4 b²) of ref. [10] (docs/design.md §4.3).
    r, b, m_c, d = 0.05, 0.5, 30.0, 0.3
    assert r**3 * m_c * d / (4 * b**2) == pytest.approx(p.robot.coriolis_coeff, rel=1e-12)


def test_pixel_conversion_round_trip(p):
    s_px = np.array([[-200.0, 200.0], [0.0, 10.0]])
    s_m = p.camera.from_px(s_px)
    np.testing.assert_allclose(s_m[0], [-0.0140625, 0.0140625], rtol=1e-15)  # 200 × 70.3125 µm
    np.testing.assert_allclose(p.camera.to_px(s_m), s_px, rtol=1e-15)
    # Z = λh/y: 10 px is 0.703 mm on the sensor, so Z = 0.035·0.1/0.000703125 = 4.977... m.
    assert p.camera.depth(s_m[1, 1]) == pytest.approx(4.977_777_8, rel=1e-7)


def test_motor_from_physical_reproduces_paper():
    # L_m = 4 mH, R_m = 0.541 Ω, N = 10, K_t = 0.03438 N·m/A, K_e = 0.036 V·s/rad give, by
    # eqs. 9–11, R = 0.541/0.004 = 135.25, K2 = 10·0.03438/0.004 = 85.95,
    # K1 = 100·0.03438·0.036/0.004 = 30.942: the paper's lumped values.
    m = MotorParams.from_physical(L_m=0.004, R_m=0.541, K_t=0.03438, K_e=0.036, N=10)
    np.testing.assert_allclose(m.R, (135.25, 135.25), rtol=1e-12)
    np.testing.assert_allclose(m.K2, (85.95, 85.95), rtol=1e-12)
    np.testing.assert_allclose(m.K1, (30.942, 30.942), rtol=1e-12)


def test_motor_from_physical_per_motor():
    m = MotorParams.from_physical(L_m=(0.004, 0.002), R_m=0.5, K_t=0.1, K_e=0.2, N=(1, 2))
    np.testing.assert_allclose(m.R, (125.0, 250.0))
    np.testing.assert_allclose(m.K2, (25.0, 100.0))
    np.testing.assert_allclose(m.K1, (5.0, 40.0))


def test_matrix_forms_accepted():
    g = GainParams(Gamma1=2.0, Gamma2=(1.0, 3.0), Gamma3=[[2.0, 0.5], [0.5, 2.0]])
    np.testing.assert_array_equal(g.matrix("Gamma1"), 2.0 * np.eye(2))
    np.testing.assert_array_equal(g.matrix("Gamma2"), np.diag([1.0, 3.0]))
    assert g.Gamma3 == ((2.0, 0.5), (0.5, 2.0))


def test_frozen_and_readonly(p):
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.camera.height = 1.0
    with pytest.raises(ValueError, match="read-only"):
        p.robot.B_matrix[0, 0] = 1.0
    np.testing.assert_allclose(p.robot.B_matrix @ p.robot.M_matrix, np.eye(2), atol=1e-14)


def test_parameters_hashable_and_comparable():
    assert ib.paper_parameters() == ib.paper_parameters()
    assert hash(ib.paper_parameters()) == hash(ib.paper_parameters())
    q = ib.paper_parameters().replace(camera=CameraParams(height=0.2))
    assert q != ib.paper_parameters() and q.camera.height == 0.2


@pytest.mark.parametrize("cls, kwargs, match", [
    (CameraParams, dict(focal_length=0.0), r"CameraParams\.focal_length = 0\.0 must be > 0"),
    (CameraParams, dict(height=-0.1), r"CameraParams\.height = -0\.1 must be > 0"),
    (CameraParams, dict(pixel_pitch=math.nan), r"CameraParams\.pixel_pitch = nan must be finite"),
    (CameraParams, dict(resolution=(512, 0)), r"CameraParams\.resolution = \(512, 0\)"),
    (CameraParams, dict(resolution=(512.5, 512)), r"two positive integers"),
    (CameraParams, dict(focal_length="abc"), r"focal_length = 'abc' is not a real number"),
    (RobotParams, dict(M_bar=[[1.0, 0.2], [0.1, 1.0]]), r"RobotParams\.M_bar .* must be symmetric"),
    (RobotParams, dict(M_bar=[[1.0, 2.0], [2.0, 1.0]]),
     r"RobotParams\.M_bar .* must be positive definite \(smallest eigenvalue -1"),
    (RobotParams, dict(M_bar=np.eye(3)), r"RobotParams\.M_bar has shape \(3, 3\)"),
    (RobotParams, dict(M_bar=[[math.inf, 0], [0, 1]]), r"RobotParams\.M_bar .* must be finite"),
    (RobotParams, dict(wheel_radius=0.0), r"RobotParams\.wheel_radius = 0\.0 must be > 0"),
    (RobotParams, dict(coriolis_coeff=-1e-3), r"coriolis_coeff = -0\.001 must be >= 0"),
    (MotorParams, dict(R=(1.0, 2.0, 3.0)), r"MotorParams\.R = \(1\.0, 2\.0, 3\.0\) must be a scalar"),
    (MotorParams, dict(K2=(85.95, -1.0)), r"MotorParams\.K2\[1\] = -1\.0 must be > 0"),
    (MotorParams, dict(K1=math.nan), r"MotorParams\.K1\[0\] = nan must be finite"),
    (GainParams, dict(rho1=0.0), r"GainParams\.rho1 = 0\.0 must be > 0"),
    (GainParams, dict(sigma=-0.3), r"GainParams\.sigma = -0\.3 must be > 0"),
    (GainParams, dict(Gamma2=-4.0), r"GainParams\.Gamma2 .* must be positive definite"),
    (GainParams, dict(W=[1e-5, 0.0]), r"GainParams\.W .* must be positive definite"),
    (GainParams, dict(sgn_boundary_layer=-1e-7), r"sgn_boundary_layer = -1e-07 must be >= 0"),
    (GainParams, dict(derivative_filter_tc=math.inf), r"derivative_filter_tc = inf must be finite"),
])
def test_validation_errors(cls, kwargs, match):
    with pytest.raises(ValueError, match=match):
        cls(**kwargs)


def test_physical_validation():
    with pytest.raises(ValueError, match=r"MotorParams\.from_physical\.L_m\[0\] = 0\.0 must be > 0"):
        MotorParams.from_physical(L_m=0.0, R_m=1, K_t=1, K_e=1, N=1)


def test_parameters_type_check():
    with pytest.raises(ValueError, match=r"Parameters\.camera = .* must be a CameraParams"):
        Parameters(camera=RobotParams())


def test_gain_matrix_name_check(p):
    with pytest.raises(ValueError, match=r"name = 'Gamma4' is not one of"):
        p.gains.matrix("Gamma4")
