"""World-frame blocks: robot pose and a moving target, for world-driven scenarios.

The world block integrates the robot pose from ``v, omega`` and outputs the target's
velocity in camera axes, ``theta1, theta2`` (eq. 2), which the camera block takes as its
θ input; it also outputs the target's image point computed from the 3-D geometry
(``x_world, y_world``), the ground truth the camera block must reproduce.
"""
from __future__ import annotations

import control as ct
import numpy as np

from ..model.world import pose_rhs, project, target_velocity_in_camera, world_to_camera
from ..params import CameraParams, Parameters
from ..scenario import WorldTarget
from ._util import with_time
from .plant import PLANT_OUTPUTS, PLANT_STATES, make_camera, make_motor, make_robot

__all__ = ["WORLD_STATES", "WORLD_OUTPUTS", "make_world", "make_world_plant"]

WORLD_STATES = ("px", "pz", "psi")
WORLD_OUTPUTS = ("theta1", "theta2", "px", "pz", "psi", "X_world", "Z_world",
                 "x_world", "y_world")


def make_world(target: WorldTarget, camera: CameraParams, *,
               name: str = "world") -> ct.NonlinearIOSystem:
    """Robot pose and target geometry block.

    States ``px, pz`` [m] and ``psi`` [rad] (robot pose); inputs ``v, omega``; outputs
    ``theta1, theta2`` [m/s] (target velocity in camera axes), the pose, the target's
    camera coordinates ``X_world, Z_world`` [m] and its projection ``x_world, y_world`` [m].
    """

    def updfcn(t, pose, u, params):
        v, omega = u
        return pose_rhs(pose[2], (v, omega))

    @with_time
    def outfcn(t, pose, u, params):
        theta = target_velocity_in_camera(target.velocity(t), pose[2])
        XZ = world_to_camera(pose[:2], pose[2], target.position(t))
        s = project(XZ, camera)
        return np.concatenate([theta, pose, XZ, s])

    return ct.nlsys(updfcn, outfcn, name=name, states=list(WORLD_STATES),
                    inputs=["v", "omega"], outputs=list(WORLD_OUTPUTS))


def make_world_plant(p: Parameters, target: WorldTarget, *, fov_check: bool = True,
                     name: str = "world_plant") -> ct.InterconnectedSystem:
    """The plant with θ supplied by a world-frame target instead of an exogenous input.

    States: the plant's then ``px, pz, psi``; inputs ``u1, u2, eps1, eps2, d1, d2``;
    outputs: the plant's then the world block's (except the duplicated θ and pose names
    come once).
    """
    blocks = [make_camera(p.camera, fov_check=fov_check), make_robot(p.robot),
              make_motor(p.motor), make_world(target, p.camera)]
    inputs = ["u1", "u2", "eps1", "eps2", "d1", "d2"]
    outputs = list(PLANT_OUTPUTS) + list(WORLD_OUTPUTS)
    return ct.interconnect(blocks, name=name, inplist=inputs, inputs=inputs,
                           outlist=outputs, outputs=outputs,
                           states=list(PLANT_STATES) + list(WORLD_STATES),
                           check_unused=True)
