"""The modifications of the ``"robust-eso"`` controller: tuning and kernels.

The paper's law (eqs. 18–19, 39–41) is kept; ``docs/robust.md`` says why each
modification is there, what it buys (measured) and what can be proved:

visual observer (``ControllerOptions.visual_observer``)
    An ESO on the image dynamics ``ṡ = Jϖ + η`` (eq. 7, η = Φθ the target-motion term,
    ϖ measured) that estimates η as an extended state; the law cancels it,
    ``ϖ_d = -J⁻¹(Γ1 e1 + η̂ - ṡ_r + Φ sgn(Φᵀe1) ⊙ δ̂)`` — the ADRC way. The sgn·δ̂ term
    then handles only the residual η - η̂: δ̂ adapts on what the ESO leaves and the
    leakage pulls it back, so the two never compensate the same motion in full.
bounded adaptation (``bounded_adaptation``)
    eq. 19 with leakage (σ-modification, rate ``leakage`` [1/s], a name kept apart from
    the paper's σ), projection onto ``[0, delta_max]`` and an optional dead zone on |e1|
    [px] (off by default): ``δ̂̇ = Proj(W⁻¹|Φᵀe1|·dz(e1) - k_ℓ δ̂)``.
scaled boundary layer (``scaled_layer``)
    Each channel's layer of the sgn·δ̂ term widened to ``max(ϵ, δ̂_i|Φ_i|²/g_max)``: each
    channel's gain on e1 stays below ``layer_gain`` (g_max [1/s]) whatever δ̂ and the
    depth (the two channels together below 2 g_max; below g_max at x = 0).
    The paper's fixed layer acts as a gain ``(λ/Z)²δ̂/ϵ`` that passes 1/Ts as δ̂ grows or
    the target comes near (400 /s at Z = 2 m, δ̂ = 4 m/s): the sampled loop then chatters.
stiff torque loop (``stiff_torque_loop``)
    The torque-error gain Γ3 of eq. 41 raised from the paper's 4 /s to ``torque_gain``
    (24 /s): under motor mismatch the voltage law's cancellation of Rτ + K1ϖ leaves an
    unstable torque pole at 10 ms, which the paper's Γ3 does not dominate.
command limits (``command_limits``)
    Anti-windup under the voltage limit: ϖ_d scaled (both wheels by one factor, so the
    image-plane direction of Jϖ_d is kept) to the wheel speed the limited voltage can hold,
    ``speed_margin·K2 u_max/K1``; the motor ESO is told the applied voltage (as every
    controller's is), so saturation is not read as a disturbance.
reference trajectory (``reference_trajectory``)
    The law tracks ``s_r`` from s(0) to s_d, ``ṡ_r = sat_v(-k_r(s_r - s_d))`` (a first
    order approach whose image speed is capped at ``reference_speed_px`` [px/s]), with ṡ_r
    fed forward. Off by default (:data:`ROBUST_DEFAULTS`): measured, it does not lower
    the start's peak voltage and it can lose a target that starts off centre.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..kernels import kernel
from ..validation import positive_number, positive_pair, real_number, set_positive_fields

__all__ = ["LAW_POINTS", "VISUAL_MOTION_MODELS", "MODIFICATIONS", "ROBUST_DEFAULTS",
           "RobustTuning", "reference_velocity", "reference_step", "bounded_rate",
           "bounded_bound_step", "command_scale"]

#: The image points robust-eso's law may take (``RobustTuning.law_point``).
LAW_POINTS = ("estimate", "measured")
#: What robust-eso's visual observer assumes of η between frames
#: (``RobustTuning.visual_motion_model``).
VISUAL_MOTION_MODELS = ("constant", "ramp")
#: The switchable modifications, as named ``ControllerOptions`` fields.
MODIFICATIONS = ("visual_observer", "bounded_adaptation", "scaled_layer", "stiff_torque_loop",
                 "command_limits", "reference_trajectory")
#: robust-eso's default for each modification (a field left at None). The reference
#: trajectory is off: measured, it buys no lower peak voltage on the paper scenario (the
#: kilovolts come from the target's image motion at 0.25 m, not from the initial error)
#: and, holding e1 at zero at the start, it lets a target that starts 150 px off centre
#: leave the image before the visual observer has caught its motion (robot scenario at
#: 1 and 2 m); ``docs/robust.md``.
ROBUST_DEFAULTS = {"visual_observer": True, "bounded_adaptation": True, "scaled_layer": True,
                   "stiff_torque_loop": True, "command_limits": True,
                   "reference_trajectory": False}


@dataclass(frozen=True)
class RobustTuning:
    """Tuning of the robust-eso modifications (SI, pixels where named ``_px``).

    Parameters
    ----------
    visual_bandwidth : float or (float, float) or None
        Double pole of the visual observer's estimation error [rad/s], one for both
        image axes or (x, y). None (default): from the camera's noise
        (:func:`~ibvt_ctrl.laws.camera_rule.visual_bandwidth`: 150 rad/s on both axes
        for an ideal camera, (150, 11) rad/s at the assumed 0.1 px). Its estimate of η
        lags a target motion of frequency ω by about 2ω/ρ (the error transfer
        ``s(s + 2ρ)/(s + ρ)²``), so it must be fast: default 150 rad/s (ρTs = 1.5 at
        10 ms; the current form is stable for any ρTs), about the bandwidth of the
        Kalman VSE's default tuning. On the paper scenario at ±12 V (with a 1 px dead
        zone) the x error after 20 s is 8.9/3.4/2.1 px at 30/100/150 rad/s
        (``docs/robust.md``).
    delta_max : float or (float, float)
        Projection bound of δ̂ [m/s]: a stated bound on the target's speed relative to the
        camera, per component of θ. Default 4 m/s (a running person; the paper's θ peaks
        at 3.6 m/s).
    leakage : float
        Leakage rate k_ℓ of δ̂ [1/s] (σ-modification), >= 0. Default 0.02 /s: δ̂ settles
        inside [0, δ_max] where the adaptation balances the leakage (0: δ̂ ends on the
        projection bound, which then acts as a fixed gain).
    dead_zone_px : float
        |e1| below which δ̂ does not adapt [px], >= 0. Default 0 (none): with the scaled
        layer a larger δ̂ costs nothing in chatter, and a dead zone of 1 px (tried) leaves
        the error hovering above it (2.09 px against 1.10 px on the paper scenario at
        ±12 V over 600 s, ``docs/robust.md``).
    layer_gain : float or None
        g_max of the scaled boundary layer [1/s]. None (default): from the camera's noise
        (:func:`~ibvt_ctrl.laws.camera_rule.layer_gain`: 20 /s, ωTs = 0.2 at 10 ms, for
        an ideal camera, 7 /s at 0.1 px).
    law_point : {"estimate", "measured"} or None
        The image point a sampled controller's law takes when the visual observer is
        on: its estimate ŝ (the noise of the point filtered at the observer's bandwidth)
        or the measured point. None (default): the estimate, the measured point for a
        controller told its camera is ideal (``camera_noise_px = 0``). The continuous controller (an ideal camera)
        takes the measured point.
    visual_motion_model : {"constant", "ramp"}
        What the visual observer assumes of η between frames: ``"constant"`` (default; the
        two-state ESO of eqs. 25, 34 on the image, the double pole ``visual_bandwidth``) or
        ``"ramp"`` (the ramp ESO, :class:`~ibvt_ctrl.laws.eso.DiscreteRampESO`: η's rate
        a third state, the triple pole ``visual_bandwidth``; the current form only). A
        target whose image velocity varies at ω lags by about 2ω/ρ of it with the first,
        3(ω/ρ)² with the second, for more noise at the same ρ (``docs/robust.md``, "The
        ramp model of the visual observer").
    reference_gain : float
        k_r of the reference trajectory [1/s]. Default 2 /s.
    reference_speed_px : float
        Cap on the reference's image speed |ṡ_r| [px/s]. Default 150 px/s.
    speed_margin : float
        Fraction of the no-load wheel speed at the voltage limit that ϖ_d may ask
        (command limits), in (0, 1]. Default 0.85.
    torque_gain : float
        Γ3 = torque_gain·I of the stiff torque loop [1/s]. Default 24 /s: over ±30 %
        mismatched plants the share within 5 px rises from 85 % (Γ3 = 4) through 88 %
        (8) to a plateau of 92–94 % for 16–48 /s, with the nominal runs unchanged; 24 is in
        the middle of the plateau (``docs/robust.md``).
    """

    visual_bandwidth: float | tuple | None = None
    delta_max: tuple = (4.0, 4.0)
    leakage: float = 0.02
    dead_zone_px: float = 0.0
    layer_gain: float | None = None
    reference_gain: float = 2.0
    reference_speed_px: float = 150.0
    speed_margin: float = 0.85
    torque_gain: float = 24.0
    law_point: str | None = None
    visual_motion_model: str = "constant"

    def __post_init__(self):
        o = "RobustTuning"
        set_positive_fields(self, o, ("reference_gain", "reference_speed_px", "torque_gain"))
        if self.visual_bandwidth is not None:
            object.__setattr__(self, "visual_bandwidth", positive_pair(
                o, "visual_bandwidth", self.visual_bandwidth, "rad/s"))
        if self.layer_gain is not None:
            object.__setattr__(self, "layer_gain", positive_number(o, "layer_gain",
                                                                   self.layer_gain))
        if self.law_point is not None and self.law_point not in LAW_POINTS:
            raise ValueError(f"{o}.law_point = {self.law_point!r} must be one of {LAW_POINTS}")
        if self.visual_motion_model not in VISUAL_MOTION_MODELS:
            raise ValueError(f"{o}.visual_motion_model = {self.visual_motion_model!r} must be "
                             f"one of {VISUAL_MOTION_MODELS}")
        for name in ("leakage", "dead_zone_px"):       # 0: no leakage, no dead zone
            v = real_number(o, name, getattr(self, name))
            if v < 0.0:
                raise ValueError(f"{o}.{name} = {getattr(self, name)!r} must be >= 0")
            object.__setattr__(self, name, v)
        dm = self.delta_max
        dm = list(dm) if isinstance(dm, (list, tuple, np.ndarray)) else [dm]
        if len(dm) not in (1, 2):
            raise ValueError(f"{o}.delta_max = {self.delta_max!r} must be a scalar or two "
                             f"values [m/s]")
        dm = [positive_number(o, f"delta_max[{i}]", v) for i, v in enumerate(dm)]
        object.__setattr__(self, "delta_max", (dm[0], dm[-1]))
        m = real_number(o, "speed_margin", self.speed_margin)
        if not (np.isfinite(m) and 0.0 < m <= 1.0):
            raise ValueError(f"{o}.speed_margin = {self.speed_margin!r} must be in (0, 1]")
        object.__setattr__(self, "speed_margin", m)


# --------------------------------------------------------------------------- kernels
# Written with np.minimum/np.maximum rather than branches, so that each is one kernel for
# numba's scalars and numpy's batch arrays alike.
_TINY = 1e-300


@kernel
def reference_velocity(sr, sd, gain, speed):
    """ṡ_r = sat_v(-k_r(s_r - s_d)) [m/s] (a kernel): the first-order approach to s_d
    with its image speed capped at ``speed`` [m/s on the sensor]."""
    v1 = -gain * (sr[0] - sd[0])
    v2 = -gain * (sr[1] - sd[1])
    scale = np.minimum(1.0, speed / np.maximum(np.sqrt(v1 * v1 + v2 * v2), _TINY))
    return v1 * scale, v2 * scale


@kernel
def reference_step(sr, sr_dot, dt):
    """s_r at the next frame, ``s_r + Δt·ṡ_r`` (a kernel; the law fed ṡ_r forward)."""
    return sr[0] + dt * sr_dot[0], sr[1] + dt * sr_dot[1]


@kernel
def _projected(delta_hat, rate, delta_max):
    """``rate`` with no growth at ``delta_max`` and no decrease at 0."""
    return (np.maximum(rate, 0.0) * (delta_hat < delta_max)
            + np.minimum(rate, 0.0) * (delta_hat > 0.0))


@kernel
def bounded_rate(delta_hat, rate, e1, dead_zone, leakage, delta_max):
    """δ̂̇ of the bounded adaptation (a kernel, both components): eq. 19's ``rate`` scaled
    by the dead-zone factor ``max(0, |e1| - e0)/|e1|`` (continuous in e1), minus the
    leakage ``k_ℓ δ̂``, and projected: no growth at ``delta_max``, no decrease at 0."""
    n = np.sqrt(e1[0] * e1[0] + e1[1] * e1[1])
    f = np.maximum(n - dead_zone, 0.0) / np.maximum(n, _TINY)
    return (_projected(delta_hat[0], f * rate[0] - leakage * delta_hat[0], delta_max[0]),
            _projected(delta_hat[1], f * rate[1] - leakage * delta_hat[1], delta_max[1]))


@kernel
def bounded_bound_step(delta_hat, rate, dt, delta_max):
    """δ̂ at the next frame with the projection: ``clip(δ̂ + Δt·δ̂̇, 0, delta_max)``
    (a kernel, elementwise)."""
    return np.minimum(np.maximum(delta_hat + dt * rate, 0.0), delta_max)


@kernel
def command_scale(w_d, w_max):
    """The factor ``min(1, w_max / max|ϖ_d,i|)`` that brings both wheel-speed commands
    within ``w_max`` [rad/s] together (a kernel, elementwise; 1 for ``w_max = inf``)."""
    m = np.maximum(np.abs(w_d[0]), np.abs(w_d[1]))
    return np.minimum(1.0, w_max / np.maximum(m, _TINY))
