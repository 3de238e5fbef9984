"""Reports: the study registry and the writer (the only layer, with the CLI, that writes files)."""
from . import paper  # noqa: F401  (registers "paper"; studies report in import order)
from . import eso_kalman  # noqa: F401,I001  (registers "eso-vs-kalman")
from .framework import STUDIES, Study, StudyOutput, register_study, write_reports

__all__ = ["STUDIES", "Study", "StudyOutput", "register_study", "write_reports"]
