"""Simulation engines and their common result type."""
from .batch import BatchResult, RunFailure, simulate_batch
from .checks import check_trajectory
from .mujoco_engine import simulate_mujoco  # (registers the "mujoco" engine)
from .openloop import simulate_open_loop
from .result import SimulationResult
from .sweep import run_sweep, warm_up

__all__ = ["check_trajectory", "simulate_open_loop", "SimulationResult", "BatchResult",
           "RunFailure", "simulate_batch", "run_sweep", "warm_up", "simulate_mujoco"]
