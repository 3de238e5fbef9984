"""Reports: the study registry and the writer (the only layer, with the CLI, that writes files).

Studies report in import order.
"""
from . import (
    eso_kalman,  # noqa: F401,I001  (registers "eso-vs-kalman")
    eso_poles,  # noqa: F401  (registers "eso-poles")
    long_run,  # noqa: F401  (registers "long-run", "robust-eso")
    margins,  # noqa: F401  (registers "margins")
    mujoco,  # noqa: F401  (registers "mujoco")
    paper,  # noqa: F401  (registers "paper")
    real_camera,  # noqa: F401  (registers "real-camera")
    rendered_camera,  # noqa: F401  (registers "rendered-camera")
    robustness,  # noqa: F401  (registers "mismatch", "actuator-limits", "lyapunov")
    tune,  # noqa: F401  (registers "tune")
    world,  # noqa: F401,I001  (registers "world-tracking")
)
from .framework import STUDIES, Study, StudyOutput, register_study, write_reports

__all__ = ["STUDIES", "Study", "StudyOutput", "register_study", "write_reports"]
