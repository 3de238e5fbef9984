"""Analyses built on the simulation engines."""
from . import eso_poles, linear, lyapunov, margins, metrics, robustness
from .metrics import steady_state_metrics, total_variation

__all__ = ["eso_poles", "linear", "lyapunov", "margins", "metrics", "robustness",
           "steady_state_metrics", "total_variation"]
