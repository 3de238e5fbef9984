"""Reproduction of the paper's §IV: runs, the table of maximum steady-state errors, the
d̄-reading comparison, the field-of-view check and the camera-period sweep.

Pure computation: returns records; the report layer turns them into files.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

from ..errors import IbvtError
from ..laws.controller import ControllerOptions
from ..scenario import Scenario
from ..sim.engines import simulate
from ..sim.result import SimulationResult
from .metrics import steady_state_metrics

__all__ = [
    "PAPER_MAX_ERROR_PX",
    "TARGET_MAX_ERROR_PX",
    "Variant",
    "RunRecord",
    "run_variant",
    "reproduction_variants",
    "period_sweep_variants",
]

#: The paper's reported maximum steady-state errors [px] (§IV): (x, y).
PAPER_MAX_ERROR_PX = {"backstepping": (49.01, 2.32), "adaptive-eso": (2.08, 0.1)}
#: The targets of the reproduction (issue 3): proposed <= these; baseline >= 10× in x.
TARGET_MAX_ERROR_PX = {"adaptive-eso": (2.5, 0.3)}


@dataclass(frozen=True)
class Variant:
    """One configuration to simulate: a controller, an engine and what differs from the
    paper scenario and the default gains/options.

    ``label`` is what a reader is shown; ``key`` (keyword-only) is the stable identifier
    that code finds the run by, so that a label can be reworded freely. ``slow``
    (keyword-only) marks a slow demonstration, which a report runs only when asked to.
    """

    label: str
    controller: str
    engine: str
    period: float = 0.01
    gains: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)
    scenario: dict = field(default_factory=dict)
    engine_kwargs: dict = field(default_factory=dict)
    key: str = field(kw_only=True)
    slow: bool = field(default=False, kw_only=True)

    def build(self, base: Scenario) -> tuple:
        p = base.params
        if self.gains:
            p = p.replace(gains=replace(p.gains, **self.gains))
        sc = base.replace(params=p, dt=self.period, **self.scenario)
        return sc, ControllerOptions(**self.options)


@dataclass
class RunRecord:
    """Outcome of one variant: metrics on success, the error on failure."""

    variant: Variant
    result: SimulationResult | None
    metrics: dict | None
    error: str | None
    error_type: str | None
    error_time_s: float | None
    wall_time_s: float

    @property
    def ok(self) -> bool:
        return self.error is None

    def row(self) -> dict:
        v = self.variant
        out = {"label": v.label, "controller": v.controller, "engine": v.engine,
               "period_ms": None if v.engine == "python-control" else v.period * 1e3,
               "ok": self.ok, "wall_time_s": round(self.wall_time_s, 3)}
        if self.ok:
            m = self.metrics
            out.update(max_x_px=m["max_abs_error_px"]["x"], max_y_px=m["max_abs_error_px"]["y"],
                       rms_x_px=m["rms_error_px"]["x"], rms_y_px=m["rms_error_px"]["y"],
                       max_u_V=m["max_abs_voltage_V"], max_u_ss_V=m["max_abs_voltage_ss_V"],
                       tv_u_V=m["voltage_total_variation_V"])
        else:
            out.update(error=self.error, error_type=self.error_type, error_time_s=self.error_time_s)
        return out


def run_variant(variant: Variant, base: Scenario) -> RunRecord:
    """Simulate one variant; a lost target or a divergence is recorded, not raised."""
    import time

    sc, opts = variant.build(base)
    start = time.perf_counter()
    try:
        res = simulate(sc, variant.controller, variant.engine, options=opts,
                       **variant.engine_kwargs)
    except IbvtError as exc:
        return RunRecord(variant, None, None, str(exc), type(exc).__name__,
                         getattr(exc, "t", None), time.perf_counter() - start)
    return RunRecord(variant, res, steady_state_metrics(res), None, None, None,
                     res.wall_time_s)


def reproduction_variants(quick: bool = False) -> list:
    """The variants of the §IV table (quick: without the slow continuous adaptive runs and
    the 1 and 2 ms runs). Keys ``"<controller>/<engine>"``, e.g. ``"proposed/sampled-10ms"``."""
    v = [
        Variant("standard backstepping · python-control (continuous)", "backstepping",
                "python-control", key="backstepping/python-control"),
        Variant("standard backstepping · sampled 10 ms", "backstepping", "sampled",
                key="backstepping/sampled-10ms"),
        # rtol 1e-5: a third fewer right-hand sides than the engine's 1e-6 (the report's
        # longest run), 9e-5 px from it over 5 s (measured 2026-12-16)
        Variant("proposed, boundary layer 3e-6 m · python-control (continuous)",
                "adaptive-eso", "python-control", engine_kwargs=dict(rtol=1e-5),
                key="proposed/python-control"),
        Variant("proposed, boundary layer 3e-6 m · sampled 10 ms", "adaptive-eso", "sampled",
                key="proposed/sampled-10ms"),
        Variant("proposed, boundary layer 1e-6 m · sampled 5 ms", "adaptive-eso", "sampled",
                period=0.005, gains=dict(sgn_boundary_layer=1e-6), key="proposed/sampled-5ms"),
        Variant("proposed, boundary layer 2e-7 m · sampled 2 ms", "adaptive-eso", "sampled",
                period=0.002, gains=dict(sgn_boundary_layer=2e-7), key="proposed/sampled-2ms"),
        Variant("proposed as printed (exact sgn, no motor-ZOH compensation) · sampled 10 ms",
                "adaptive-eso", "sampled", gains=dict(sgn_boundary_layer=0.0),
                options=dict(motor_zoh_compensation=False),
                key="proposed-as-printed/sampled-10ms"),
        Variant("proposed, exact sgn · sampled 1 ms", "adaptive-eso", "sampled", period=0.001,
                gains=dict(sgn_boundary_layer=0.0), key="proposed-exact-sgn/sampled-1ms"),
        # a slow demonstration: the chattering loop takes the integrator ~2 min
        Variant("proposed, exact sgn · python-control (continuous)", "adaptive-eso",
                "python-control", gains=dict(sgn_boundary_layer=0.0),
                key="proposed-exact-sgn/python-control", slow=True),
    ]
    if quick:
        v = [x for x in v if not (x.controller == "adaptive-eso" and x.engine == "python-control")
             and x.period >= 0.005]
    return v


def period_sweep_variants(periods_ms=(1, 2, 5, 10, 20)) -> list:
    """Camera-period sweep: baseline, the paper's design as printed, with the motor-ZOH
    compensation, and with the compensation and a boundary layer scaled with the period.

    A variant's key names its series, the same at every period (the period tells the
    runs of a series apart)."""
    out = []
    for ms in periods_ms:
        Ts = ms * 1e-3
        out += [
            Variant("standard backstepping", "backstepping", "sampled", period=Ts,
                    key="backstepping"),
            Variant("proposed as printed (ϵ = 3e-6 m, no motor-ZOH compensation)",
                    "adaptive-eso", "sampled", period=Ts,
                    options=dict(motor_zoh_compensation=False), key="proposed-as-printed"),
            Variant("proposed + motor-ZOH compensation (ϵ = 3e-6 m)", "adaptive-eso",
                    "sampled", period=Ts, key="proposed-zoh"),
            Variant("proposed + motor-ZOH compensation, ϵ = 3e-6 m · Ts/10 ms", "adaptive-eso",
                    "sampled", period=Ts, gains=dict(sgn_boundary_layer=3e-6 * ms / 10.0),
                    key="proposed-zoh-scaled-layer"),
        ]
    return out
