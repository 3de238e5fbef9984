"""Analytic derivatives of the commands: ``ControllerOptions(derivative="analytic")``.

ϖ̇_d and τ̇_d from the model and the estimates, the classic backstepping way
(:mod:`~ibvt_ctrl.laws.analytic`, ``docs/real-camera.md``): the law evaluates them at each
frame along the controller's model of the loop, so the part has no state block. It owns
the flag ``analytic_derivative`` and the step h of the central differences, and hands the
law the adaptation's and the reference's entries the model's flow needs
(:func:`analytic_priors`).
"""
from __future__ import annotations

from ...kernels import kernel, matrix_components
from ..analytic import ANALYTIC_STEP_S, NO_ANALYTIC
from .adaptation import F_BOUND, F_BOUNDED, V_DEAD_ZONE, V_DELTA_MAX, V_LEAKAGE
from .base import Part, register_part
from .law import V_W_INV, pair, quad
from .reference import F_REFERENCE, V_REF_GAIN, V_REF_SPEED

__all__ = ["PART", "analytic_priors", "law_argument"]


def _configure(core, flag, put):
    flag["analytic_derivative"] = core.derivative_estimate == "analytic"
    put("analytic_step", ANALYTIC_STEP_S)


PART = Part("analytic", flags=("analytic_derivative",), vector=(("analytic_step", 1),),
            configure=_configure)
_AT = register_part(PART)
F_ANALYTIC = _AT.flags["analytic_derivative"]
V_ANALYTIC_STEP = _AT.vector["analytic_step"]


@kernel(inline=True)
def analytic_priors(xc, flags, cv, sd):
    """The ``analytic`` argument of :func:`~ibvt_ctrl.laws.parts.law.law_terms` (a kernel):
    ``(on, h, adapts, bounded, W⁻¹, dead zone, leakage, δ_max, reference, k_r, v_r, s_d)``,
    :data:`~ibvt_ctrl.laws.analytic.NO_ANALYTIC` without analytic derivatives."""
    if flags[F_ANALYTIC] != 1:
        return NO_ANALYTIC
    return (True, cv[V_ANALYTIC_STEP], flags[F_BOUND] == 1, flags[F_BOUNDED] == 1,
            quad(cv, V_W_INV), cv[V_DEAD_ZONE], cv[V_LEAKAGE], pair(cv, V_DELTA_MAX),
            flags[F_REFERENCE] == 1, cv[V_REF_GAIN], cv[V_REF_SPEED], (sd[0], sd[1]))


def law_argument(core, sd):
    """The ``analytic`` argument of :func:`~ibvt_ctrl.laws.parts.law.law_terms` in numpy
    (``sd``: s_d's two components)."""
    if core.derivative_estimate != "analytic":
        return NO_ANALYTIC
    rob = core.options.robust
    cam = core.params.camera
    return (True, ANALYTIC_STEP_S, core.has_bound_estimator,
            core.has_bound_estimator and core.modifications["bounded_adaptation"],
            matrix_components(core.W_inv), cam.from_px(rob.dead_zone_px), rob.leakage,
            rob.delta_max,
            core.has_reference, rob.reference_gain, cam.from_px(rob.reference_speed_px),
            (sd[0], sd[1]))
