"""Model equations: pure numpy functions of the paper's eqs. 1–14, batch-ready."""
from .camera import (
                     camera_rhs,
                     check_image_point,
                     depth,
                     image_jacobian,
                     in_field_of_view,
                     interaction_matrices,
)
from .motor import motor_rhs, torque_rate_disturbance
from .plant import plant_rhs
from .robot import coriolis_matrix, robot_rhs, wheel_to_body
from .world import (
                     camera_axes,
                     camera_to_world,
                     pose_rhs,
                     project,
                     target_velocity_in_camera,
                     world_to_camera,
)

__all__ = [
    "camera_rhs", "check_image_point", "depth", "image_jacobian", "in_field_of_view",
    "interaction_matrices", "motor_rhs", "plant_rhs", "torque_rate_disturbance", "coriolis_matrix",
    "robot_rhs", "wheel_to_body", "camera_axes", "camera_to_world", "pose_rhs", "project",
    "target_velocity_in_camera", "world_to_camera",
]
