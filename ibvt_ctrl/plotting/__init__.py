"""Figures (matplotlib ``Figure`` objects; nothing here writes files)."""
from .paper import (
                    image_plane_figure,
                    period_sweep_figure,
                    summary_figure,
                    tracking_error_figure,
                    voltage_figure,
)

__all__ = ["image_plane_figure", "tracking_error_figure", "voltage_figure",
           "period_sweep_figure", "summary_figure"]
