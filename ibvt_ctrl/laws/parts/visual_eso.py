"""robust-eso's visual observer: an ESO on the image dynamics ṡ = Jϖ + η (a visual
estimator).

The law takes the measured point and is fed the observer's η̂, the target's image
velocity (``docs/robust.md``); in the current form the frame's point corrects the prior
first, in the ``"zoh"``/``"euler"`` forms the point enters the prediction. The part owns
the state blocks ``s_hat``, ``eta_hat``, its flags and the observer's gains.
"""
from __future__ import annotations

import numpy as np

from ...kernels import components, kernel, stack
from ...model.camera import check_image_point
from ..eso import eso_correct, eso_predict_current, eso_predict_linear, eso_rhs
from .base import Part, VisualEstimator, VisualTerms, register_visual_estimator
from .law import CORRECTION_ESO, CORRECTION_NONE, observer_correction, pair, quad

__all__ = ["ESTIMATOR"]

_PART = Part(
    "visual-eso",
    blocks=(("s_hat", "visual_observer", ("s_hat1", "s_hat2")),
            ("eta_hat", "visual_observer", ("eta_hat1", "eta_hat2"))),
    flags=("visual_observer", "visual_compensation", "visual_linear"),
    vector=(("vis_gains", 2), ("vis_Ad", 4), ("vis_Bd", 4)))


@kernel(inline=True)
def _load(xc, flags, cv, wx, wP):
    return None


@kernel(inline=True)
def _motion(xc, flags, cv, wx, wP, s, Z):
    return pair(xc, flags[AT_ETA_HAT])


@kernel(inline=True)
def _gate(xc, flags, cv, wx, wP, sm):
    return False, 0.0


@kernel(inline=True)
def _correct(xc, flags, cv, wx, wP, sm, Zm, image):
    """The current form's correction with the frame's point (none without an image or in
    the other forms); the posterior ŝ, η̂ kept in ``wx[0:4]`` for the prediction."""
    v1 = pair(xc, flags[AT_S_HAT])
    v2 = pair(xc, flags[AT_ETA_HAT])
    if image and flags[F_LINEAR] != 1:
        a1, b1 = eso_correct(v1[0], v2[0], sm[0], cv[V_VIS], cv[V_VIS + 1])
        a2, b2 = eso_correct(v1[1], v2[1], sm[1], cv[V_VIS], cv[V_VIS + 1])
        v1 = (a1, a2)
        v2 = (b1, b2)
    wx[0] = v1[0]
    wx[1] = v1[1]
    wx[2] = v2[0]
    wx[3] = v2[1]
    return 0, (sm[0], sm[1]), Zm, (0.0, 0.0), False, v2, flags[F_FEED] == 1


@kernel(inline=True)
def _predict(xc, flags, cv, wx, wP, s, J, w, dt, image):
    """ŝ, η̂ at the next frame: ``ŝ += Δt(Jϖ + η̂)``, η̂ held (current form, or a frame
    without an image: open loop), or ``Ad x̂ + Bd [Jϖ, s]`` (the other forms)."""
    known = (J[0] * w[0] + J[1] * w[1], J[2] * w[0] + J[3] * w[1])     # Jϖ (eq. 7)
    if flags[F_LINEAR] == 1 and image:
        p1, q1 = eso_predict_linear(wx[0], wx[2], s[0], known[0], quad(cv, V_VIS_AD),
                                    quad(cv, V_VIS_BD))
        p2, q2 = eso_predict_linear(wx[1], wx[3], s[1], known[1], quad(cv, V_VIS_AD),
                                    quad(cv, V_VIS_BD))
    else:
        p1, q1 = eso_predict_current(wx[0], wx[2], known[0], dt)
        p2, q2 = eso_predict_current(wx[1], wx[3], known[1], dt)
    a = flags[AT_S_HAT]
    b = flags[AT_ETA_HAT]
    xc[a] = p1
    xc[a + 1] = p2
    xc[b] = q1
    xc[b + 1] = q2


@kernel(inline=True)
def _outputs(out, i0, flags, cv, wx, wP):
    return None


def _configure(core, flag, put):
    eso = core.visual_eso
    flag.update(visual_observer=True, visual_compensation=core.has_visual_compensation,
                visual_linear=eso is not None and eso.form != "current", work_size=4)
    if eso is not None:
        put("vis_gains", (eso.l1, eso.l2 / eso.period))
        put("vis_Ad", eso.Ad)
        put("vis_Bd", eso.Bd)


def _initial(core, meas):
    return {"s_hat": np.asarray(meas, dtype=float)[..., 0:2]}     # ŝ at the point, η̂ = 0


def _evaluate(core, blocks, s, Z, image):
    check_image_point(s, core.params.camera)
    eso = core.visual_eso
    v1, v2 = components(blocks["s_hat"]), components(blocks["eta_hat"])
    if eso is not None and eso.form == "current" and image:
        v1, v2, _ = observer_correction(v1, v2, components(s), ((0.0, 0.0),) * 3,
                                        (eso.l1, eso.l2 / eso.period), CORRECTION_ESO)
    else:
        v1, v2, _ = observer_correction(v1, v2, components(s), ((0.0, 0.0),) * 3,
                                        (0.0, 0.0), CORRECTION_NONE)
    return VisualTerms(s, Z, eta=v2 if core.has_visual_compensation else None,
                       extras={"s_hat": stack(*v1), "eta_hat": stack(*v2)})


def _rates(core, t, blocks, meas):
    meas = np.asarray(meas, dtype=float)
    known = np.einsum("...ij,...j->...i", t.J, meas[..., 3:5])     # Jϖ (eq. 7)
    s_hat, eta_hat = eso_rhs(t.s_hat, t.eta_hat, meas[..., 0:2], known,
                             core.options.robust.visual_bandwidth)
    return {"s_hat": s_hat, "eta_hat": eta_hat}


ESTIMATOR = VisualEstimator(
    "visual-eso", _PART,
    kernels={"load": _load, "motion": _motion, "gate": _gate, "correct": _correct,
             "predict": _predict, "outputs": _outputs},
    configure=_configure, initial=_initial, evaluate=_evaluate, rates=_rates,
    needs="visual_observer")
_AT = register_visual_estimator(ESTIMATOR)
F_FEED = _AT.flags["visual_compensation"]
F_LINEAR = _AT.flags["visual_linear"]
AT_S_HAT = _AT.flags["at_s_hat"]
AT_ETA_HAT = _AT.flags["at_eta_hat"]
V_VIS = _AT.vector["vis_gains"]
V_VIS_AD = _AT.vector["vis_Ad"]
V_VIS_BD = _AT.vector["vis_Bd"]
