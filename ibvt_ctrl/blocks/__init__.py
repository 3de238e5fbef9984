"""python-control blocks (``ct.nlsys``) built on the model equations."""
from .controllers import CLOSED_LOOP_INPUTS, make_closed_loop, make_controller
from .estimators import make_bound_estimator, make_motor_eso, make_robot_eso, make_visual_kalman
from .plant import (
                    CAMERA_INPUTS,
                    CAMERA_OUTPUTS,
                    MOTOR_INPUTS,
                    MOTOR_OUTPUTS,
                    PLANT_INPUTS,
                    PLANT_OUTPUTS,
                    PLANT_STATES,
                    ROBOT_INPUTS,
                    ROBOT_OUTPUTS,
                    make_camera,
                    make_motor,
                    make_plant,
                    make_robot,
)
from .world import WORLD_OUTPUTS, WORLD_STATES, make_world, make_world_plant

__all__ = [
    "CAMERA_INPUTS", "CAMERA_OUTPUTS", "MOTOR_INPUTS", "MOTOR_OUTPUTS", "PLANT_INPUTS",
    "PLANT_OUTPUTS", "PLANT_STATES", "ROBOT_INPUTS", "ROBOT_OUTPUTS", "make_camera",
    "make_motor", "make_plant", "make_robot", "WORLD_OUTPUTS", "WORLD_STATES",
    "make_world", "make_world_plant", "CLOSED_LOOP_INPUTS",
    "make_closed_loop", "make_controller", "make_motor_eso", "make_robot_eso",
    "make_bound_estimator", "make_visual_kalman",
]
