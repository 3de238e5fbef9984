"""Figures (matplotlib ``Figure`` objects; nothing here writes files), and the notebook's
design explorer (:mod:`.interactive`; ipywidgets only when the explorer is built)."""
from .interactive import EXPLORER_RANGES, ExplorerFigure, explore, make_explorer
from .paper import (
                    image_plane_figure,
                    period_sweep_figure,
                    summary_figure,
                    tracking_error_figure,
                    voltage_figure,
)

__all__ = ["image_plane_figure", "tracking_error_figure", "voltage_figure",
           "period_sweep_figure", "summary_figure",
           "EXPLORER_RANGES", "ExplorerFigure", "explore", "make_explorer"]
