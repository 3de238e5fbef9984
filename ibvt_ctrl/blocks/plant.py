"""The plant as python-control nonlinear I/O blocks (docs/design.md §5.1).

Each block is two pure functions (state update and output) that call the model equations
of :mod:`ibvt_ctrl.model`, plus a factory with the signal names of docs/design.md §5.1. The plant
is their interconnection by signal name with ``check_unused=True``.
"""
from __future__ import annotations

import control as ct
import numpy as np

from ..model.camera import camera_rhs, check_image_point, depth
from ..model.motor import motor_rhs
from ..model.robot import robot_rhs, wheel_to_body
from ..params import CameraParams, MotorParams, Parameters, RobotParams
from ._util import last_output, with_time

__all__ = [
    "CAMERA_INPUTS", "CAMERA_OUTPUTS", "ROBOT_INPUTS", "ROBOT_OUTPUTS",
    "MOTOR_INPUTS", "MOTOR_OUTPUTS", "PLANT_STATES", "PLANT_INPUTS", "PLANT_OUTPUTS",
    "make_camera", "make_robot", "make_motor", "make_plant",
]

CAMERA_INPUTS = ("v", "omega", "theta1", "theta2")
CAMERA_OUTPUTS = ("x", "y", "Z")
ROBOT_INPUTS = ("tau1", "tau2", "eps1", "eps2")
ROBOT_OUTPUTS = ("w1", "w2", "v", "omega")
MOTOR_INPUTS = ("u1", "u2", "w1", "w2", "d1", "d2")
MOTOR_OUTPUTS = ("tau1", "tau2")
PLANT_STATES = ("x", "y", "w1", "w2", "tau1", "tau2")
PLANT_INPUTS = ("u1", "u2", "theta1", "theta2", "eps1", "eps2", "d1", "d2")
PLANT_OUTPUTS = ("x", "y", "Z", "w1", "w2", "tau1", "tau2", "v", "omega")


def make_camera(camera: CameraParams, *, fov_check: bool = True,
                name: str = "camera") -> ct.NonlinearIOSystem:
    """Camera block, ``ṡ = Φθ + Tη`` (eq. 3).

    States ``x, y`` [m]; inputs ``v, omega, theta1, theta2``; outputs ``x, y, Z``
    (``Z = λh/y`` [m]).

    Parameters
    ----------
    camera : CameraParams
    fov_check : bool
        Raise :class:`~ibvt_ctrl.errors.TargetLostError` when the target leaves the image
        (the output function checks every evaluated state). ``y <= 0`` and non-finite
        states raise whatever this is.
    name : str
    """

    @with_time
    def updfcn(t, xs, u, params):
        v, omega, theta1, theta2 = u
        return camera_rhs(xs, (v, omega), (theta1, theta2), camera)

    @last_output(inputs=False)
    @with_time
    def outfcn(t, xs, u, params):
        check_image_point(xs, camera, fov=fov_check)
        return np.array([xs[0], xs[1], depth(xs, camera)])

    return ct.nlsys(updfcn, outfcn, name=name, states=["x", "y"],
                    inputs=list(CAMERA_INPUTS), outputs=list(CAMERA_OUTPUTS))


def make_robot(robot: RobotParams, *, name: str = "robot") -> ct.NonlinearIOSystem:
    """Robot block: dynamics (eq. 13) and kinematics (eq. 4).

    States ``w1, w2`` (ϖ [rad/s]); inputs ``tau1, tau2`` [N·m], ``eps1, eps2``
    [rad/s²]; outputs ``w1, w2, v, omega`` [rad/s, m/s, rad/s].
    """

    @with_time
    def updfcn(t, w, u, params):
        tau1, tau2, eps1, eps2 = u
        return robot_rhs(w, (tau1, tau2), (eps1, eps2), robot)

    @last_output(inputs=False)
    def outfcn(t, w, u, params):
        return np.concatenate([w, wheel_to_body(w, robot)])

    return ct.nlsys(updfcn, outfcn, name=name, states=["w1", "w2"],
                    inputs=list(ROBOT_INPUTS), outputs=list(ROBOT_OUTPUTS))


def make_motor(motor: MotorParams, *, name: str = "motor") -> ct.NonlinearIOSystem:
    """Motor block, ``τ̇ = -Rτ - K1ϖ + K2u + d`` (eq. 14).

    States ``tau1, tau2`` [N·m]; inputs ``u1, u2`` [V], ``w1, w2`` [rad/s], ``d1, d2``
    [N·m/s]; outputs ``tau1, tau2``.
    """

    @with_time
    def updfcn(t, tau, u, params):
        u1, u2, w1, w2, d1, d2 = u
        return motor_rhs(tau, (w1, w2), (u1, u2), (d1, d2), motor)

    def outfcn(t, tau, u, params):
        return np.array(tau, dtype=float)

    return ct.nlsys(updfcn, outfcn, name=name, states=["tau1", "tau2"],
                    inputs=list(MOTOR_INPUTS), outputs=list(MOTOR_OUTPUTS))


def make_plant(p: Parameters, *, fov_check: bool = True,
               name: str = "plant") -> ct.InterconnectedSystem:
    """The plant of eqs. 12–14: camera, robot and motor connected by signal name.

    States ``x, y, w1, w2, tau1, tau2``; inputs ``u1, u2, theta1, theta2, eps1, eps2,
    d1, d2``; outputs ``x, y, Z, w1, w2, tau1, tau2, v, omega`` (docs/design.md §5.1).
    """
    blocks = [make_camera(p.camera, fov_check=fov_check), make_robot(p.robot),
              make_motor(p.motor)]
    return ct.interconnect(blocks, name=name, inplist=list(PLANT_INPUTS),
                           inputs=list(PLANT_INPUTS), outlist=list(PLANT_OUTPUTS),
                           outputs=list(PLANT_OUTPUTS), states=list(PLANT_STATES),
                           check_unused=True)
