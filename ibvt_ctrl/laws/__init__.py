"""Control laws and estimators as pure functions (eqs. 15–42)."""
from .backstepping import (
                           bound_rate,
                           lyapunov,
                           smooth_sign,
                           virtual_torque,
                           virtual_wheel_speed,
                           voltage_law,
)
from .controller import (
                           CONTROLLER_INPUTS,
                           CONTROLLER_OUTPUTS,
                           CONTROLLERS,
                           DERIVATIVES,
                           ControllerCore,
                           ControllerOptions,
                           LawTerms,
)
from .eso import ESO_FORMS, DiscreteESO, eso_rhs, motor_eso_rhs, robot_eso_rhs

__all__ = [
    "bound_rate", "lyapunov", "smooth_sign", "virtual_torque", "virtual_wheel_speed",
    "voltage_law", "CONTROLLER_INPUTS", "CONTROLLER_OUTPUTS", "CONTROLLERS", "DERIVATIVES",
    "ControllerCore", "ControllerOptions", "LawTerms", "ESO_FORMS", "DiscreteESO", "eso_rhs",
    "motor_eso_rhs", "robot_eso_rhs",
]
