"""ibvt-ctrl: image-based visual tracking adaptive control of mobile robots.

A python-control block-diagram toolkit for the controller of "Image-based Visual
Tracking Adaptive Control for Mobile Robots". See docs/design.md §1 for units and conventions.
"""
from . import analysis, errors, model, signals
from .analysis.metrics import steady_state_metrics
from .analysis.tuning import CameraSpec, TuneProtocol, tune
from .blocks import make_camera, make_motor, make_plant, make_robot, make_world, make_world_plant
from .blocks.controllers import make_closed_loop, make_controller
from .errors import (
                     DivergenceError,
                     IbvtError,
                     SimulationError,
                     SingularInteractionError,
                     TargetLostError,
)
from .laws.controller import CONTROLLERS, ControllerOptions
from .laws.robust import RobustTuning
from .params import CameraParams, GainParams, MotorParams, Parameters, RobotParams, paper_parameters
from .runtime import RuntimeController
from .scenario import (
                     SCENARIOS,
                     Scenario,
                     WorldTarget,
                     get_scenario,
                     maneuver_scenario,
                     paper_scenario,
                     robot_scenario,
                     still_scenario,
                     world_line_scenario,
)
from .sim import (
                     BatchResult,
                     RunFailure,
                     SimulationResult,
                     run_sweep,
                     simulate_batch,
                     simulate_open_loop,
)
from .sim.engines import ENGINES, simulate

__version__ = "0.1.0"

__all__ = [
    "analysis", "errors", "model", "signals",
    "make_camera", "make_motor", "make_plant", "make_robot", "make_world",
    "make_world_plant",
    "DivergenceError", "IbvtError", "SimulationError", "SingularInteractionError",
    "TargetLostError",
    "CameraParams", "GainParams", "MotorParams", "Parameters", "RobotParams",
    "paper_parameters",
    "SCENARIOS", "Scenario", "WorldTarget", "get_scenario", "paper_scenario",
    "still_scenario", "world_line_scenario", "maneuver_scenario", "robot_scenario",
    "RobustTuning",
    "SimulationResult", "simulate_open_loop", "ENGINES", "simulate",
    "BatchResult", "RunFailure", "simulate_batch", "run_sweep",
    "steady_state_metrics", "make_closed_loop", "make_controller", "CONTROLLERS",
    "ControllerOptions", "tune", "CameraSpec", "TuneProtocol", "RuntimeController",
]
