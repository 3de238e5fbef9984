"""Reports: the study registry and the writer (the only layer, with the CLI, that writes files).

Studies report in import order.
"""
from . import paper  # noqa: F401  (registers "paper")
from . import eso_kalman  # noqa: F401,I001  (registers "eso-vs-kalman")
from . import world  # noqa: F401,I001  (registers "world-tracking")
from . import eso_poles  # noqa: F401  (registers "eso-poles")
from . import margins  # noqa: F401  (registers "margins")
from . import robustness  # noqa: F401  (registers "mismatch", "actuator-limits", "lyapunov")
from .framework import STUDIES, Study, StudyOutput, register_study, write_reports

__all__ = ["STUDIES", "Study", "StudyOutput", "register_study", "write_reports"]
