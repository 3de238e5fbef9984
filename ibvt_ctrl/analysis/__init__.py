"""Analyses built on the simulation engines."""
from . import metrics
from .metrics import steady_state_metrics, total_variation

__all__ = ["metrics", "steady_state_metrics", "total_variation"]
