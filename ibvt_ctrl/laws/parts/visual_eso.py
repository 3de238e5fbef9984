"""robust-eso's visual observer: an ESO on the image dynamics ṡ = Jϖ + η (a visual
estimator).

The law is fed the observer's η̂, the target's image velocity (``docs/robust.md``), and
takes its estimate ŝ as the image point (``RobustTuning.law_point = "estimate"``, the
default: the pixel noise filtered at the observer's bandwidth) or the measured point.
Each image axis has its own bandwidth (x, y: ``docs/real-camera.md``). In the current
form the frame's point corrects the prior first, in the ``"zoh"``/``"euler"`` forms the
point enters the prediction (and the law's ŝ is the prior). With
``RobustTuning.visual_motion_model = "ramp"`` the observer is the ramp ESO
(:class:`~ibvt_ctrl.laws.eso.DiscreteRampESO`, current form): η̂'s rate ``eta_rate_hat`` is a
third state per axis, so that a target whose image velocity changes steadily is followed
without the two-state observer's lag. The part owns the state blocks ``s_hat``,
``eta_hat``, ``eta_rate_hat``, its flags and the observer's gains.
"""
from __future__ import annotations

import numpy as np

from ...kernels import components, kernel, stack
from ...model.camera import check_image_point
from ..eso import (
    eso_correct,
    eso_predict_current,
    eso_predict_linear,
    eso_rhs,
    ramp_eso_correct,
    ramp_eso_predict,
    ramp_eso_rhs,
)
from .base import Part, VisualEstimator, VisualTerms, register_visual_estimator
from .law import pair, quad

__all__ = ["ESTIMATOR", "delay_frames"]

_PART = Part(
    "visual-eso",
    blocks=(("s_hat", "visual_observer", ("s_hat1", "s_hat2")),
            ("eta_hat", "visual_observer", ("eta_hat1", "eta_hat2")),
            ("eta_rate_hat", "visual_ramp", ("eta_rate_hat1", "eta_rate_hat2"))),
    flags=("visual_observer", "visual_compensation", "visual_linear", "visual_point",
           "visual_ramp"),
    vector=(("vis_gains", 4), ("vis_Ad", 8), ("vis_Bd", 8), ("vis_ramp_gains", 8)))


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
    the other forms); the posterior ŝ, η̂ kept in ``wx[0:4]``, the point in ``wx[4:6]``
    for the prediction and, the ramp ESO, its η̂ rate in ``wx[6:8]``. The law's point: ŝ
    or the measured one (``law_point``)."""
    v1 = pair(xc, flags[AT_S_HAT])
    v2 = pair(xc, flags[AT_ETA_HAT])
    if flags[F_RAMP] == 1:
        v3 = pair(xc, flags[AT_ETA_RATE_HAT])
        if image:
            g = V_VIS_RAMP
            a1, b1, c1 = ramp_eso_correct(v1[0], v2[0], v3[0], sm[0], cv[g], cv[g + 1],
                                          cv[g + 2], cv[g + 3])
            a2, b2, c2 = ramp_eso_correct(v1[1], v2[1], v3[1], sm[1], cv[g + 4], cv[g + 5],
                                          cv[g + 6], cv[g + 7])
            v1 = (a1, a2)
            v2 = (b1, b2)
            v3 = (c1, c2)
        wx[6] = v3[0]
        wx[7] = v3[1]
    elif image and flags[F_LINEAR] != 1:
        a1, b1 = eso_correct(v1[0], v2[0], sm[0], cv[V_VIS], cv[V_VIS + 1])
        a2, b2 = eso_correct(v1[1], v2[1], sm[1], cv[V_VIS + 2], cv[V_VIS + 3])
        v1 = (a1, a2)
        v2 = (b1, b2)
    wx[0] = v1[0]
    wx[1] = v1[1]
    wx[2] = v2[0]
    wx[3] = v2[1]
    wx[4] = sm[0]       # (the measured point, for the other forms' prediction)
    wx[5] = sm[1]
    point = (sm[0], sm[1])
    if flags[F_POINT] == 1:
        point = v1
    return 0, point, Zm, (0.0, 0.0), False, v2, flags[F_FEED] == 1


@kernel(inline=True)
def _predict(xc, flags, cv, wx, wP, s, J, w, dt, image):
    """ŝ, η̂ at the next frame: ``ŝ += Δt(Jϖ + η̂)``, η̂ held (current form, or a frame
    without an image: open loop), or ``Ad x̂ + Bd [Jϖ, s]`` with the measured s (the other
    forms), per image axis; the ramp ESO's ``ŝ += Δt(Jϖ + η̂) + Δt²/2 η̂̇``,
    ``η̂ += Δt η̂̇`` (without an image ``ŝ += Δt(Jϖ + η̂)``, η̂ held:
    :func:`~ibvt_ctrl.laws.eso.ramp_eso_predict`)."""
    known = (J[0] * w[0] + J[1] * w[1], J[2] * w[0] + J[3] * w[1])     # Jϖ (eq. 7)
    if flags[F_RAMP] == 1:
        p1, q1, r1 = ramp_eso_predict(wx[0], wx[2], wx[6], known[0], dt, image)
        p2, q2, r2 = ramp_eso_predict(wx[1], wx[3], wx[7], known[1], dt, image)
        c = flags[AT_ETA_RATE_HAT]
        xc[c] = r1
        xc[c + 1] = r2
    elif flags[F_LINEAR] == 1 and image:
        p1, q1 = eso_predict_linear(wx[0], wx[2], wx[4], known[0], quad(cv, V_VIS_AD),
                                    quad(cv, V_VIS_BD))
        p2, q2 = eso_predict_linear(wx[1], wx[3], wx[5], known[1], quad(cv, V_VIS_AD + 4),
                                    quad(cv, V_VIS_BD + 4))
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
    esos = core.visual_esos
    ramp = core.visual_ramp
    flag.update(visual_observer=True, visual_compensation=core.has_visual_compensation,
                visual_linear=esos is not None and esos[0].form != "current",
                work_size=8 if ramp else 6, visual_point=core.law_point == "estimate",
                visual_ramp=ramp)
    if ramp and esos is not None:
        put("vis_ramp_gains", np.concatenate([np.append(e.gains, e.half_d2) for e in esos]))
    elif esos is not None:
        put("vis_gains", [g for e in esos for g in (e.l1 + delay_frames(core, "visual") * e.l2,
                                                     e.l2 / e.period)])
        put("vis_Ad", np.concatenate([np.ravel(e.Ad) for e in esos]))
        put("vis_Bd", np.concatenate([np.ravel(e.Bd) for e in esos]))


def delay_frames(core, predictor: str) -> float:
    """D/Ts, the known delay in frames, for the observer whose η̂ predicts the delayed
    point forward (``predictor``: ``"visual"`` for this observer, ``"gate"`` for the gated
    path's predictor), else 0.

    The point the observer is corrected with is then ``z + D·η̂⁻`` (z the delayed point
    moved by the robot's own motion): its measurement model is ``H = [1, -D]``, not
    ``[1, 0]``. With the current form's gains ``(l1, l2/Ts)`` the error matrix
    ``(I - KH)Φ`` has the trace ``2 - l1 + l2(D/Ts - 1)`` and the determinant
    ``1 - l1 + l2 D/Ts``: the poles leave the unit circle once ``l2 D/Ts`` nears 1
    (ρ = 150 rad/s, 4 frames: 2.4). The gains ``(l1 + (D/Ts) l2, l2/Ts)`` put both poles
    back at ``p = exp(-ρTs)``: ``docs/real-camera.md``."""
    if core.latency_frames == 0:
        return 0.0
    uses_gate = core.has_gate_predictor
    return float(core.delay_frames) if (predictor == "gate") == uses_gate else 0.0


def _initial(core, meas):
    return {"s_hat": np.asarray(meas, dtype=float)[..., 0:2]}     # ŝ at the point, η̂ = 0


def _evaluate(core, blocks, s, Z, image):
    check_image_point(s, core.params.camera)
    esos = core.visual_esos
    v1, v2 = components(blocks["s_hat"]), components(blocks["eta_hat"])
    extras = {}
    if core.visual_ramp:
        v3 = components(blocks["eta_rate_hat"])
        if esos is not None and image:
            y = components(s)
            c = [e.correct(v1[i], v2[i], v3[i], y[i]) for i, e in enumerate(esos)]
            v1, v2, v3 = ((c[0][j], c[1][j]) for j in range(3))
        extras["eta_rate_hat"] = stack(*np.broadcast_arrays(*v3))
    elif esos is not None and esos[0].form == "current" and image:
        y = components(s)
        n = delay_frames(core, "visual")
        c = [eso_correct(v1[i], v2[i], y[i], e.l1 + n * e.l2, e.l2 / e.period)
             for i, e in enumerate(esos)]
        v1, v2 = (c[0][0], c[1][0]), (c[0][1], c[1][1])
    s_hat = stack(*np.broadcast_arrays(*v1))
    if core.sampled and core.law_point == "estimate":
        check_image_point(s_hat, core.params.camera)
        s = s_hat
    extras.update(s_hat=s_hat, eta_hat=stack(*np.broadcast_arrays(*v2)))
    return VisualTerms(s, Z, eta=v2 if core.has_visual_compensation else None,
                       extras=extras)


def _rates(core, t, blocks, meas):
    meas = np.asarray(meas, dtype=float)
    known = np.einsum("...ij,...j->...i", t.J, meas[..., 3:5])     # Jϖ (eq. 7)
    if core.visual_ramp:
        s_hat, eta_hat, rate = ramp_eso_rhs(t.s_hat, t.eta_hat, t.eta_rate_hat,
                                            meas[..., 0:2], known,
                                            np.asarray(core.visual_bandwidth))
        return {"s_hat": s_hat, "eta_hat": eta_hat, "eta_rate_hat": rate}
    s_hat, eta_hat = eso_rhs(t.s_hat, t.eta_hat, meas[..., 0:2], known,
                             np.asarray(core.visual_bandwidth))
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
F_POINT = _AT.flags["visual_point"]
F_RAMP = _AT.flags["visual_ramp"]
AT_ETA_RATE_HAT = _AT.flags["at_eta_rate_hat"]
V_VIS_RAMP = _AT.vector["vis_ramp_gains"]
AT_S_HAT = _AT.flags["at_s_hat"]
AT_ETA_HAT = _AT.flags["at_eta_hat"]
V_VIS = _AT.vector["vis_gains"]
V_VIS_AD = _AT.vector["vis_Ad"]
V_VIS_BD = _AT.vector["vis_Bd"]
