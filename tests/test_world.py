"""World-frame simulator: the image-space camera block reproduces the 3-D projection."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import ibvt_ctrl as ib

P = ib.paper_parameters()


@pytest.fixture(scope="module")
def world_run():
    # A target walking across 5 m ahead; the robot drives forward and turns left
    # (u2 > u1), so θ rotates in camera axes as the heading changes.
    sc = ib.world_line_scenario(t_final=3.0)
    return ib.simulate_open_loop(sc, (0.5, 0.6))


def test_camera_block_reproduces_projection(world_run):
    r = world_run
    # Two integrations of the same motion (image space vs pose + pinhole) at rtol 1e-8.
    np.testing.assert_allclose(r["x"], r["x_world"], rtol=1e-6, atol=1e-10)
    np.testing.assert_allclose(r["y"], r["y_world"], rtol=1e-6, atol=1e-10)
    np.testing.assert_allclose(r["Z"], r["Z_world"], rtol=1e-6)
    # The robot really turned and the target really moved in the image.
    assert abs(r["psi"][-1]) > 0.02
    assert np.ptp(r.s_px[:, 0]) > 20


def _printed_camera_rhs(t, s, r):
    """ṡ with the matrices as printed in eq. 3, driven by the run's η(t), θ(t)."""
    eta = [np.interp(t, r.t, r["v"]), np.interp(t, r.t, r["omega"])]
    theta = [np.interp(t, r.t, r["theta1"]), np.interp(t, r.t, r["theta2"])]
    lam, h = P.camera.focal_length, P.camera.height
    x, y = s
    Z = lam * h / y
    Phi = np.array([[-x / (y * Z), lam / Z], [-y / Z, 0.0]])
    T = np.array([[-x / Z, -(lam**2 + x**2) / lam], [y / Z, -x * y / lam]])
    return Phi @ theta + T @ eta


def test_printed_matrices_do_not_reproduce_projection(world_run):
    r = world_run
    sol = solve_ivp(_printed_camera_rhs, (0, r.t[-1]), r.s[0], args=(r,), t_eval=r.t,
                    rtol=1e-8, atol=1e-12, max_step=0.01)
    err_px = P.camera.to_px(np.abs(sol.y[0] - r["x_world"])).max()
    assert err_px > 5.0  # pixels: the misprints are not a rounding matter


def test_world_theta_is_target_velocity_in_camera_axes(world_run):
    r = world_run
    sc = r.scenario
    q_dot = sc.target.velocity(r.t)
    speed = np.hypot(r["theta1"], r["theta2"])
    np.testing.assert_allclose(speed, np.hypot(q_dot[:, 0], q_dot[:, 1]), rtol=1e-12)
    # At ψ = 0 the camera axes are the world axes: θ = [q̇_z, q̇_x] = [0.2, 0.3] m/s.
    np.testing.assert_allclose([r["theta1"][0], r["theta2"][0]], [0.2, 0.3], rtol=1e-12)


def test_world_target_behind_camera_is_reported():
    sc = ib.Scenario(name="behind", target=ib.WorldTarget.straight((0.0, 0.5), (0.0, -1.0)),
                     theta=None, s0_px=None, t_final=2.0)
    with pytest.raises(ib.TargetLostError, match=r"(outside the 512×512 image|Z <= 0).*at t = "):
        ib.simulate_open_loop(sc, (0.0, 0.0))
