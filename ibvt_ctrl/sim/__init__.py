"""Simulation engines and their common result type."""
from .checks import check_trajectory
from .openloop import simulate_open_loop
from .result import SimulationResult

__all__ = ["check_trajectory", "simulate_open_loop", "SimulationResult"]
