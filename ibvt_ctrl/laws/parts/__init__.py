"""The parts of the sampled controller, one module each, in the order of one frame.

========================  =======================================================
part                      module
========================  =======================================================
measurement path          :mod:`.measurement` (known latency, innovation gate)
visual estimate           :mod:`.base` dispatch over the registered estimators:
                          none, :mod:`.visual_eso`, :mod:`.kalman_vse`
the point tracked         :mod:`.reference` (s_d, or robust-eso's s_r)
law                       :mod:`.law` (``law_terms``, eqs. 15–41)
torque-loop observers     :mod:`.observers` (ESOs 25, 34; Kalman observers)
adaptation                :mod:`.adaptation` (δ̂, eq. 19)
command memories          :mod:`.memories` (ϖ̇_d, τ̇_d)
command filters           :mod:`.command_filter` (command-filtered backstepping)
analytic derivatives      :mod:`.analytic` (ϖ̇_d, τ̇_d along the model)
========================  =======================================================

Each module registers its rows of the three tables (state blocks, integer flags, float
vector; :mod:`.base`) when it is imported. They are imported here in the order of the
controller's state layout, which the tables follow (so the order of these imports is
the order of the state blocks: not to be sorted).
"""
# isort: off
from . import base  # noqa: F401, I001  (the registry, and the "none" visual estimator)
from . import law  # noqa: F401  (no state block: first, every other part may read its rows)
from . import adaptation  # noqa: F401
from . import reference  # noqa: F401
from . import visual_eso  # noqa: F401
from . import kalman_vse  # noqa: F401
from . import observers  # noqa: F401
from . import memories  # noqa: F401
from . import measurement  # noqa: F401
from . import command_filter  # noqa: F401
from . import analytic  # noqa: F401  (no state block)
# isort: on
from .base import (
    Part,
    PartOffsets,
    VisualEstimator,
    VisualTerms,
    register_part,
    register_visual_estimator,
    unregister_visual_estimator,
    visual_estimator,
    visual_estimator_names,
)

__all__ = ["Part", "PartOffsets", "VisualEstimator", "VisualTerms", "register_part",
           "register_visual_estimator", "unregister_visual_estimator", "visual_estimator",
           "visual_estimator_names"]
