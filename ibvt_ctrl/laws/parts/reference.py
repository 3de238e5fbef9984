"""The point the law tracks: s_d, or robust-eso's reference trajectory s_r.

The reference approaches s_d at a capped image speed (:func:`~ibvt_ctrl.laws.robust.
reference_velocity`) and its velocity is fed forward. The part owns the state block
``s_ref``, the flag ``reference_trajectory`` and the reference's gain and speed cap.
"""
from __future__ import annotations

import numpy as np

from ...kernels import kernel
from ..robust import reference_step, reference_velocity
from .base import Part, register_part
from .law import pair

__all__ = ["PART", "reference_point", "reference_update"]

def _configure(core, flag, put):
    rob = core.options.robust
    flag["reference_trajectory"] = core.has_reference
    put("ref_gain", rob.reference_gain)
    put("ref_speed", core.params.camera.from_px(rob.reference_speed_px))


def _initial(core, meas):
    if not core.has_reference:
        return {}
    return {"s_ref": np.asarray(meas, dtype=float)[..., 0:2]}   # at the first image point


def _rates(core, t, blocks, meas):
    return {"s_ref": t.s_ref_dot} if core.has_reference else {}


PART = Part(
    "reference",
    blocks=(("s_ref", "reference_trajectory", ("s_ref1", "s_ref2")),),
    flags=("reference_trajectory",),
    vector=(("ref_gain", 1), ("ref_speed", 1)),
    configure=_configure, initial=_initial, rates=_rates)
_AT = register_part(PART)
F_REFERENCE = _AT.flags["reference_trajectory"]
AT_S_REF = _AT.flags["at_s_ref"]
V_REF_GAIN = _AT.vector["ref_gain"]
V_REF_SPEED = _AT.vector["ref_speed"]


@kernel(inline=True)
def reference_point(xc, flags, cv, sd):
    """``(s_r, ṡ_r)`` at this frame [m], [m/s] (a kernel): s_d and zero, or the
    reference trajectory's point and velocity."""
    if flags[F_REFERENCE] == 1:
        sr = pair(xc, flags[AT_S_REF])
        return sr, reference_velocity(sr, sd, cv[V_REF_GAIN], cv[V_REF_SPEED])
    return (sd[0], sd[1]), (0.0, 0.0)


@kernel(inline=True)
def reference_update(xc, flags, sr, sr_dot, dt):
    """s_r at the next frame into ``xc`` (a kernel; nothing without the reference)."""
    if flags[F_REFERENCE] == 1:
        a = flags[AT_S_REF]
        r1, r2 = reference_step(sr, sr_dot, dt)
        xc[a] = r1
        xc[a + 1] = r2
