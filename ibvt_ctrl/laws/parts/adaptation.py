"""The adaptation: δ̂, the estimate of the target-motion bound (eq. 19).

The paper's update law by forward Euler over the frame interval, or robust-eso's bounded
adaptation (dead zone, leakage, projection; :mod:`~ibvt_ctrl.laws.robust`). The part owns
the state block ``delta_hat``, the flags ``bound_estimator`` and ``bounded_adaptation``
and the bounded adaptation's entries of the float vector.
"""
from __future__ import annotations

from ...kernels import components, kernel, stack
from ..backstepping import bound_rate, bound_rate_components
from ..robust import bounded_bound_step, bounded_rate
from .base import Part, register_part
from .law import V_W_INV, pair, quad

__all__ = ["PART", "bound_estimate_step", "bound_prior", "bound_update"]

def _configure(core, flag, put):
    rob = core.options.robust
    flag.update(bound_estimator=core.has_bound_estimator,
                bounded_adaptation=core.modifications["bounded_adaptation"])
    put("delta_max", rob.delta_max)
    put("leakage", rob.leakage)
    put("dead_zone", core.params.camera.from_px(rob.dead_zone_px))


def _rates(core, t, blocks, meas):
    if not core.has_bound_estimator:
        return {}
    rate = bound_rate(t.Phi, t.e1, core.W_inv)
    if core.modifications["bounded_adaptation"]:
        rob = core.options.robust
        rate = stack(*bounded_rate(
            components(blocks["delta_hat"]), components(rate), components(t.e1),
            core.params.camera.from_px(rob.dead_zone_px), rob.leakage, rob.delta_max))
    return {"delta_hat": rate}


PART = Part(
    "adaptation",
    blocks=(("delta_hat", "bound_estimator", ("delta_hat1", "delta_hat2")),),
    flags=("bound_estimator", "bounded_adaptation"),
    vector=(("delta_max", 2), ("leakage", 1), ("dead_zone", 1)),
    configure=_configure, rates=_rates)
_AT = register_part(PART)
F_BOUND = _AT.flags["bound_estimator"]
F_BOUNDED = _AT.flags["bounded_adaptation"]
AT_DELTA_HAT = _AT.flags["at_delta_hat"]
V_DELTA_MAX = _AT.vector["delta_max"]
V_LEAKAGE = _AT.vector["leakage"]
V_DEAD_ZONE = _AT.vector["dead_zone"]


@kernel
def bound_estimate_step(delta_hat, rate, dt):
    """δ̂ at the next frame, ``δ̂ + Δt·δ̂̇`` (eq. 19 by forward Euler; a kernel)."""
    return delta_hat + dt * rate


@kernel(inline=True)
def bound_prior(xc, flags):
    """``(on, δ̂)``: whether the controller adapts a bound, and δ̂ at this frame [m/s]
    (zero without it; a kernel)."""
    if flags[F_BOUND] == 1:
        return True, pair(xc, flags[AT_DELTA_HAT])
    return False, (0.0, 0.0)


@kernel(inline=True)
def bound_update(xc, flags, cv, delta_hat, Phi, e1, dt):
    """δ̂ at the next frame into ``xc`` (a kernel): eq. 19, or with the bounded
    adaptation's dead zone, leakage and projection."""
    if flags[F_BOUND] != 1:
        return
    r1, r2 = bound_rate_components(Phi, e1, quad(cv, V_W_INV))
    ad = flags[AT_DELTA_HAT]
    if flags[F_BOUNDED] == 1:
        dmax = pair(cv, V_DELTA_MAX)
        r1, r2 = bounded_rate(delta_hat, (r1, r2), e1, cv[V_DEAD_ZONE], cv[V_LEAKAGE], dmax)
        xc[ad] = bounded_bound_step(delta_hat[0], r1, dt, dmax[0])
        xc[ad + 1] = bounded_bound_step(delta_hat[1], r2, dt, dmax[1])
    else:
        xc[ad] = bound_estimate_step(delta_hat[0], r1, dt)
        xc[ad + 1] = bound_estimate_step(delta_hat[1], r2, dt)
