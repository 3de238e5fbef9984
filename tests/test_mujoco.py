"""The second physics (``docs/mujoco.md``): the bodies behind M̄ and c, the MuJoCo robot
against the project's plant with no slip, the closed loop on MuJoCo for each controller, a
slippery floor, a rendered MuJoCo frame through the detector, and the engine's refusals."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import ibvt_ctrl as ib
from ibvt_ctrl.model.chassis import RigidBodies, chassis_from_wheel_dynamics, wheel_dynamics_of
from ibvt_ctrl.model.plant import plant_vector, world_plant_derivative
from ibvt_ctrl.params import RobotParams
from ibvt_ctrl.sim.mujoco_engine import MujocoRobot, open_loop_mujoco  # noqa: E402
from ibvt_ctrl.sim.mujoco_robot import TARGET_RADIUS, FloorSpec, import_mujoco  # noqa: E402

try:            # (through the package: MUJOCO_GL=egl is set before the import, headless)
    import_mujoco()
except ImportError:   # pragma: no cover
    pytest.skip("mujoco is not installed", allow_module_level=True)


def test_bodies_reproduce_the_printed_inertia_and_coriolis_coefficient():
    robot = ib.paper_parameters().robot
    bodies = chassis_from_wheel_dynamics(robot)
    M, c = wheel_dynamics_of(bodies)
    np.testing.assert_allclose(M, robot.M_matrix, rtol=1e-13)
    assert c == pytest.approx(robot.coriolis_coeff, rel=1e-13)
    # the paper's M̄ and c with r = 0.05 m, b = 0.5 m and 1 kg wheels (docs/mujoco.md)
    assert bodies.total_mass == pytest.approx(35.0, rel=1e-12)
    assert bodies.yaw_inertia == pytest.approx(20.59, rel=1e-12)
    assert bodies.chassis_mass * bodies.com_offset == pytest.approx(9.0, rel=1e-12)


def test_wheel_dynamics_of_known_bodies():
    # by hand: m = 12, I = 1.8 + 10·0.01 + 2(1·0.09 + 0.01/4·... ) about A
    b = RigidBodies(wheel_mass=1.0, chassis_mass=10.0, com_offset=0.1,
                    chassis_yaw_inertia=1.8, wheel_radius=0.1, half_width=0.3)
    m, inertia, iw = 12.0, 1.8 + 10 * 0.01 + 2 * (0.09 + 0.0025), 0.005
    k = 0.01 / (4 * 0.09)
    M, c = wheel_dynamics_of(b)
    np.testing.assert_allclose(M, [[k * (m * 0.09 + inertia) + iw, k * (m * 0.09 - inertia)],
                                   [k * (m * 0.09 - inertia), k * (m * 0.09 + inertia) + iw]],
                               rtol=1e-14)
    assert c == pytest.approx(0.001 * 10 * 0.1 / (4 * 0.09), rel=1e-14)
    back = chassis_from_wheel_dynamics(RobotParams(M_bar=M.tolist(), coriolis_coeff=c,
                                                   wheel_radius=0.1, half_width=0.3))
    for f in dataclasses.fields(b):
        assert getattr(back, f.name) == pytest.approx(getattr(b, f.name), rel=1e-12)


def test_bodies_refuse_impossible_wheels():
    robot = ib.paper_parameters().robot
    with pytest.raises(ValueError, match=r"wheels of 40.0 kg leave no chassis mass"):
        chassis_from_wheel_dynamics(robot, wheel_mass=40.0)
    with pytest.raises(ValueError, match=r"wheel_mass = -1.0 must be > 0"):
        chassis_from_wheel_dynamics(robot, wheel_mass=-1.0)


def test_no_slip_mujoco_agrees_with_the_plant_open_loop():
    # The acceptance: wheel speeds within 2 %, pose within 1 cm over 5 s (measured:
    # 0.2 % and 0.3 mm; the contact's compliance lets the wheels creep by 1e-4 m/s).
    sc = ib.robot_scenario(2.0, 0.0, t_final=5.0)
    u = np.array([2.0, 1.0])
    ol = open_loop_mujoco(sc, u, 5.0)
    prm = plant_vector(sc.params)
    x0 = np.array([0.0, 1.7e-3, 0, 0, 0, 0, *sc.pose0])
    sol = solve_ivp(lambda t, x: np.array(world_plant_derivative(x, u, np.zeros(6), (0.0, 0.0),
                                                                 prm), float),
                    (0, 5), x0, t_eval=ol["t"], rtol=1e-10, atol=1e-12)
    w_model = sol.y[2:4].T
    steady = ol["t"] >= 0.5                # (the rise: both at most 1e-2 rad/s apart)
    rel = np.abs(ol["w"][steady] - w_model[steady]) / np.abs(w_model[steady])
    assert rel.max() < 0.02
    assert np.abs(ol["w"] - w_model).max() < 0.02
    assert np.hypot(*(ol["pose"][:, :2] - sol.y[6:8].T).T).max() < 0.01
    assert np.abs(ol["pose"][:, 2] - sol.y[8]).max() < 0.01
    assert np.abs(ol["slip"]).max() < 1e-2


@pytest.mark.parametrize("controller, saturated", [("robust-eso", False), ("kalman-vse", False),
                                                   ("adaptive-eso", True),
                                                   ("backstepping", True)])
def test_closed_loop_on_mujoco_follows_the_sampled_engine(controller, saturated):
    sc = ib.robot_scenario(2.0, 60.0, t_final=4.0)
    opts = dataclasses.replace(sc.controller_options, camera_noise_px=0.0)
    mj = ib.simulate(sc, controller, "mujoco", options=opts)
    ref = ib.simulate(sc, controller, "sampled", options=opts)
    assert mj.engine == "mujoco" and mj.t.shape == ref.t.shape
    # high friction: the same loop, to a few per cent of the start's transient and a
    # fraction of a pixel after it (the contact's compliance; the camera settles 0.5 mm)
    # The paper's designs chatter at ±12 V on this scenario (round-off chaotic: their
    # traces part, their size does not): their late errors within 2× + 0.5 px of each other.
    late = mj.t >= 2.0
    for axis in ("x", "y"):
        a, b = mj[f"e1_{axis}_px"], ref[f"e1_{axis}_px"]
        err = np.abs(a - b)
        scale = np.abs(b).max()
        assert err.max() < 0.05 * scale + 0.5 or saturated, (axis, err.max(), scale)
        if saturated:
            big, small = sorted((np.abs(a[late]).max(), np.abs(b[late]).max()))[::-1]
            assert big <= 2.0 * small + 0.5, (axis, big, small)
        else:
            assert err[late].max() < 0.5, (axis, err[late].max())
    # (the saturated start flips the voltage between ±12 V from frame to frame: a jolt can
    # unload a wheel for a frame, so a rare spike of slip; measured: 2 frames of 400)
    assert np.percentile(np.abs(mj["slip1"]), 99) < 0.01
    m = ib.steady_state_metrics(mj)
    assert np.isfinite(m["max_abs_error_px"]["x"])


def test_a_slippery_floor_slips():
    # At ±12 V a wheel asks K2·12/R / r ≈ 150 N of the floor; with μ = 0.8 it carries about
    # 0.8 × 94 N: the saturated start spins the wheels (measured 2.7 m/s of slip).
    sc = ib.robot_scenario(2.0, 0.0, t_final=2.0)
    opts = dataclasses.replace(sc.controller_options, camera_noise_px=0.0)
    grip = ib.simulate(sc, "robust-eso", "mujoco", options=opts)
    wet = ib.simulate(sc, "robust-eso", "mujoco", options=opts, floor=FloorSpec(friction=0.8))
    assert np.abs(grip["slip1"]).max() < 0.01
    assert np.abs(wet["slip1"]).max() > 0.5


def test_a_rendered_mujoco_frame_is_detected_where_the_projection_puts_the_target():
    from ibvt_ctrl.vision import Detector

    for x0 in (0.0, 120.0):
        sc = ib.robot_scenario(2.0, x0, t_final=1.0)
        robot = MujocoRobot(sc)
        x, y, _ = robot.image_point()
        pitch = sc.params.camera.pixel_pitch
        r = robot.renderer()
        try:
            img = robot.render(r)
        finally:
            r.close()
        det = Detector(sc.params.camera, target_radius_m=TARGET_RADIUS).detect(
            np.ascontiguousarray(img.max(axis=2)))
        assert det.found
        # measured: 0.04 px (the renderer's anti-aliasing against the sphere correction)
        np.testing.assert_allclose(det.point_px, (x / pitch, y / pitch), atol=0.2)


def test_rendered_closed_loop_runs_a_few_frames():
    sc = ib.robot_scenario(2.0, 40.0, t_final=0.05)
    opts = dataclasses.replace(sc.controller_options, camera_noise_px=0.0)
    res = ib.simulate(sc, "robust-eso", "mujoco", options=opts, rendered=True)
    assert res.info["rendered"] and res.info["frames_undetected"] == 0
    np.testing.assert_allclose(res["x_meas_px"], res["x"] / sc.params.camera.pixel_pitch,
                               atol=0.2)


def test_engine_refusals():
    opts = ib.ControllerOptions(voltage_limit=12.0)
    with pytest.raises(ValueError, match=r"needs a world-frame scenario"):
        ib.simulate(ib.paper_scenario(t_final=0.1), "robust-eso", "mujoco", options=opts)
    sc = ib.robot_scenario(t_final=0.1)
    late = sc.replace(camera_conditions=dataclasses.replace(sc.camera_conditions,
                                                            latency_frames=2))
    with pytest.raises(ValueError, match=r"takes Gaussian pixel noise only.*latency_frames"):
        ib.simulate(late, "robust-eso", "mujoco")
    with pytest.raises(ValueError, match=r"FloorSpec.friction = 0.0 must be > 0"):
        FloorSpec(friction=0.0)
    with pytest.raises(ValueError, match=r"must divide the camera period"):
        ib.simulate(sc, "robust-eso", "mujoco", floor=FloorSpec(timestep=0.003))
