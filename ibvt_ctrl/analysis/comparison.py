"""ESO versus Kalman: the three controllers across realistic camera conditions.

The paper argues (§I) that a Kalman-filter visual state estimator needs Gaussian noise,
smooth motion and uniform sampling while its adaptive law and ESOs do not. This module
runs ``adaptive-eso``, ``kalman-vse`` and ``backstepping`` on the paper scenario under the
camera conditions of :func:`camera_cases` (N seeds each where the condition is random) and
summarises each run. Pure computation: the report layer writes the files.
"""
from __future__ import annotations

import math
import os
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field

import numpy as np

from ..errors import IbvtError
from ..laws.controller import ControllerOptions
from ..scenario import MANEUVER_STEP_TIMES, Scenario, maneuver_scenario, paper_scenario
from ..sensing import CameraConditions
from ..sim.engines import simulate
from .metrics import steady_state_metrics

__all__ = ["COMPARED_CONTROLLERS", "IDEAL_CASE", "CameraCase", "CaseRecord", "camera_cases",
           "run_case", "run_cases", "summarize", "winners", "TIE_RATIO", "PAPER_CLAIMS",
           "degradation", "claim_verdicts"]

COMPARED_CONTROLLERS = ("adaptive-eso", "kalman-vse", "backstepping")
#: Key of the ideal-camera case of :func:`camera_cases`, the reference of :func:`degradation`.
IDEAL_CASE = "ideal"


@dataclass(frozen=True)
class CameraCase:
    """One test condition: a camera (and optionally a manoeuvring target).

    ``name`` is what a reader is shown; ``key`` (keyword-only; default: the name) is the
    stable identifier that records, summaries and code find the case by. ``random`` says
    whether the condition draws random numbers (then it is run with several seeds);
    ``maneuver`` replaces the paper's smooth θ(t) by steps.
    """

    name: str
    conditions: CameraConditions = field(default_factory=CameraConditions)
    maneuver: bool = False
    maneuver_times: tuple = MANEUVER_STEP_TIMES
    key: str | None = field(default=None, kw_only=True)

    def __post_init__(self):
        if self.key is None:
            object.__setattr__(self, "key", self.name)

    @property
    def random(self) -> bool:
        c = self.conditions
        return bool(c.noise_px > 0 or c.outlier_prob > 0 or c.jitter > 0 or c.drop_prob > 0)

    def scenario(self, seed: int, t_final: float) -> Scenario:
        cond = self.conditions.replace(seed=seed)
        if self.maneuver:
            return maneuver_scenario(self.maneuver_times, t_final=t_final, camera_conditions=cond)
        return paper_scenario(t_final=t_final, camera_conditions=cond)


def camera_cases(t_final: float = 20.0) -> list:
    """The conditions of the study, ideal first (key :data:`IDEAL_CASE`). The occlusion
    and the target's manoeuvres fall in the steady-state window: at 40 % of the horizon
    (8 s of 20 s) and at the default step times scaled by ``t_final / 20``."""
    C = CameraConditions
    t_occ = round(0.4 * t_final, 3)
    steps = tuple(round(v * t_final / 20.0, 3) for v in MANEUVER_STEP_TIMES)
    return [
        CameraCase("ideal camera", key=IDEAL_CASE),
        CameraCase("Gaussian noise 0.5 px", C(noise_px=0.5), key="noise-0.5px"),
        CameraCase("Gaussian noise 2 px", C(noise_px=2.0), key="noise-2px"),
        CameraCase("Student-t noise, scale 1 px, 3 dof",
                   C(noise_px=1.0, noise="student-t", noise_dof=3.0), key="student-t"),
        CameraCase("outliers 2 % ±30 px (+0.5 px noise)",
                   C(noise_px=0.5, outlier_prob=0.02, outlier_px=30.0), key="outliers"),
        CameraCase("quantized to 1 px", C(quantize=True), key="quantized"),
        CameraCase("latency 1 frame", C(latency_frames=1), key="latency-1"),
        CameraCase("latency 2 frames", C(latency_frames=2), key="latency-2"),
        CameraCase("frame-time jitter ±5 %", C(jitter=0.05), key="jitter-5"),
        CameraCase("frame-time jitter ±20 %", C(jitter=0.2), key="jitter-20"),
        CameraCase("20 % dropped frames", C(drop_prob=0.2), key="dropped-20"),
        CameraCase(f"occlusion 0.3 s (t = {t_occ:g}–{t_occ + 0.3:g} s)",
                   C(occlusions=((t_occ, t_occ + 0.3),)), key="occlusion"),
        CameraCase("manoeuvring target (steps in θ)", maneuver=True, maneuver_times=steps,
                   key="maneuver"),
    ]


@dataclass
class CaseRecord:
    """Summary of one run (no traces, so that records are cheap to pass between processes)."""

    case: str                               # the case's key
    controller: str
    seed: int
    ok: bool
    failure: str | None = None
    failure_time_s: float | None = None
    max_error_px: tuple | None = None       # (x, y), t >= steady-state start
    rms_error_px: tuple | None = None
    rms_voltage_V: float | None = None      # control effort over the window
    max_voltage_V: float | None = None      # whole run
    voltage_tv_V: float | None = None       # chatter, window
    eps_err_rms: float | None = None        # ε̂ - ε [rad/s²]
    d_err_rms: float | None = None          # d̂ - d [N·m/s]
    theta_err_rms: float | None = None      # θ̂ - θ [m/s] (kalman-vse)
    frames_lost: int = 0
    wall_time_s: float = 0.0


def _rms(a):
    return float(np.sqrt(np.mean(np.square(a))))


def run_case(case: CameraCase, controller: str, seed: int, t_final: float = 20.0,
             options: ControllerOptions | None = None) -> CaseRecord:
    """Simulate one controller on one condition and seed (sampled engine, 10 ms)."""
    sc = case.scenario(seed, t_final)
    try:
        res = simulate(sc, controller, "sampled", options=options)
    except IbvtError as exc:
        return CaseRecord(case.key, controller, seed, False, f"{type(exc).__name__}: "
                          f"{getattr(exc, 'condition', str(exc))}", getattr(exc, "t", None))
    m = steady_state_metrics(res)
    mask = res.t >= sc.steady_state_start
    u = res.stack(("u1", "u2"))[mask]
    rec = CaseRecord(case.key, controller, seed, True,
                     max_error_px=(m["max_abs_error_px"]["x"], m["max_abs_error_px"]["y"]),
                     rms_error_px=(m["rms_error_px"]["x"], m["rms_error_px"]["y"]),
                     rms_voltage_V=_rms(u), max_voltage_V=m["max_abs_voltage_V"],
                     voltage_tv_V=m["voltage_total_variation_V"],
                     frames_lost=int(res.info.get("frames_lost", 0)),
                     wall_time_s=res.wall_time_s)
    if controller != "backstepping":
        rec.eps_err_rms = _rms((res.stack(("eps_hat1", "eps_hat2"))
                                - res.stack(("eps1", "eps2")))[mask])
        rec.d_err_rms = _rms((res.stack(("d_hat1", "d_hat2")) - res.stack(("d1", "d2")))[mask])
    if controller == "kalman-vse":
        rec.theta_err_rms = _rms((res.stack(("theta_hat1", "theta_hat2"))
                                  - res.stack(("theta1", "theta2")))[mask])
    return rec


def _run_tuple(args):
    return run_case(*args)


def run_cases(cases, seeds, t_final: float = 20.0, controllers=COMPARED_CONTROLLERS,
              executor: Executor | None = None, progress=None) -> list:
    """Run every (case, controller, seed): random cases with each seed, the others once.

    Parameters
    ----------
    executor : concurrent.futures.Executor, optional
        Default: a process pool with one worker per core.
    progress : callable, optional
        ``progress(done, total)`` after each completed run.

    Returns
    -------
    list of CaseRecord
        In the order (case, controller, seed), whatever order the runs finish in.
    """
    jobs = [(case, ctrl, seed, t_final)
            for case in cases for ctrl in controllers
            for seed in (seeds if case.random else seeds[:1])]
    own = executor is None
    pool = ProcessPoolExecutor(max_workers=os.cpu_count() or 1) if own else executor
    try:
        futures = {pool.submit(_run_tuple, job): i for i, job in enumerate(jobs)}
        out = [None] * len(jobs)
        for n, fut in enumerate(as_completed(futures), 1):
            out[futures[fut]] = fut.result()
            if progress is not None:
                progress(n, len(jobs))
        return out
    finally:
        if own:
            pool.shutdown()


def summarize(records) -> dict:
    """Per (case, controller): runs, failures, failure rate and, over the runs that did not
    fail, the worst and median maximum error, mean RMS error, effort, chatter and
    estimator errors. Keys ``summary[case key][controller]``."""
    out: dict = {}
    for r in records:
        out.setdefault(r.case, {}).setdefault(r.controller, []).append(r)
    summary: dict = {}
    for case, by_ctrl in out.items():
        summary[case] = {}
        for ctrl, recs in by_ctrl.items():
            ok = [r for r in recs if r.ok]
            s = {"runs": len(recs), "failures": len(recs) - len(ok),
                 "failure_rate": (len(recs) - len(ok)) / len(recs),
                 "failures_detail": [f"seed {r.seed}: {r.failure} at t = {r.failure_time_s:.3g} s"
                                     if r.failure_time_s is not None else
                                     f"seed {r.seed}: {r.failure}" for r in recs if not r.ok]}
            if ok:
                mx = np.array([r.max_error_px for r in ok])
                rms = np.array([r.rms_error_px for r in ok])
                s.update({
                    "worst_max_error_px": {"x": float(mx[:, 0].max()), "y": float(mx[:, 1].max())},
                    "median_max_error_px": {"x": float(np.median(mx[:, 0])),
                                            "y": float(np.median(mx[:, 1]))},
                    "mean_rms_error_px": {"x": float(rms[:, 0].mean()), "y": float(rms[:, 1].mean())},
                    "mean_rms_voltage_V": float(np.mean([r.rms_voltage_V for r in ok])),
                    "worst_max_voltage_V": float(np.max([r.max_voltage_V for r in ok])),
                    "mean_voltage_tv_V": float(np.mean([r.voltage_tv_V for r in ok])),
                })
                for key in ("eps_err_rms", "d_err_rms", "theta_err_rms"):
                    vals = [getattr(r, key) for r in ok if getattr(r, key) is not None]
                    if vals:
                        s["mean_" + key] = float(np.mean(vals))
            summary[case][ctrl] = s
    return summary


#: Errors within this ratio of each other count as a tie.
TIE_RATIO = 1.1


def winners(summary, contenders=("adaptive-eso", "kalman-vse")) -> dict:
    """Per case: which contender has the lower worst-case maximum x error (a controller
    that failed in any run loses to one that did not), and the ratio of the other's error
    to the winner's. ``{case key: (winner or None, ratio or None, reason)}``; errors within
    :data:`TIE_RATIO` of each other are a tie (winner None)."""
    out = {}
    for case, by_ctrl in summary.items():
        a, b = (by_ctrl.get(c) for c in contenders)
        if a is None or b is None:
            continue
        fa, fb = a["failures"] > 0, b["failures"] > 0
        if fa and fb:
            out[case] = (None, None, "both fail in some runs")
        elif fa or fb:
            w = contenders[1] if fa else contenders[0]
            out[case] = (w, None, f"{contenders[0] if fa else contenders[1]} fails in "
                                  f"{(a if fa else b)['failures']} of {(a if fa else b)['runs']} runs")
        else:
            ea, eb = a["worst_max_error_px"]["x"], b["worst_max_error_px"]["x"]
            lo, hi = min(ea, eb), max(ea, eb)
            ratio = hi / lo if lo > 0 else (1.0 if hi == 0 else math.inf)
            w = contenders[0] if ea <= eb else contenders[1]
            if ratio < TIE_RATIO:
                out[case] = (None, ratio, f"a tie: worst max |e_x| within {TIE_RATIO:g}×")
            else:
                out[case] = (w, ratio, "lower worst-case max |e_x|")
    return out


#: The paper's §I claims: the Kalman VSE needs these, the adaptive law and ESOs do not;
#: each with the conditions (keys of :func:`camera_cases`) that test it.
PAPER_CLAIMS = {
    "Gaussian noise": ("student-t", "outliers"),
    "smooth target motion": ("maneuver",),
    "uniform sampling": ("jitter-5", "jitter-20", "dropped-20"),
}


def degradation(summary, case: str, controller: str, ideal: str = IDEAL_CASE):
    """How much worse ``controller`` does under ``case`` than on the ideal camera (case
    keys): the failure rate, and the ratio of the worst max |e_x| (None when every run
    failed)."""
    s, s0 = summary[case][controller], summary[ideal][controller]
    ratio = None
    if "worst_max_error_px" in s and "worst_max_error_px" in s0:
        ratio = s["worst_max_error_px"]["x"] / s0["worst_max_error_px"]["x"]
    return s["failure_rate"], ratio


def claim_verdicts(summary, claims=PAPER_CLAIMS, kalman="kalman-vse", eso="adaptive-eso"):
    """Judge each claim by how each estimator degrades against its own ideal-camera result
    (not by which is better in absolute terms). A condition supports the claim when the
    Kalman VSE fails more often, or, neither failing, degrades more than :data:`TIE_RATIO`
    times as much as the ESO controller; it contradicts it in the opposite case; otherwise
    it is neutral. ``{claim: (verdict, [(case key, 'supports'|'contradicts'|'neutral',
    detail)])}`` with verdict ``supported``, ``not supported``, ``partly supported``,
    ``undecided`` or ``no data``."""
    out = {}
    for claim, cases in claims.items():
        rows = []
        for case in summary:
            if case not in cases or IDEAL_CASE not in summary:
                continue
            fk, rk = degradation(summary, case, kalman)
            fe, re_ = degradation(summary, case, eso)
            detail = (f"{kalman}: fails {fk:.0%}" + (f", error ×{rk:.2g} of ideal" if rk else "")
                      + f"; {eso}: fails {fe:.0%}" + (f", error ×{re_:.2g} of ideal" if re_ else ""))
            if fk != fe:
                call = "supports" if fk > fe else "contradicts"
            elif rk is not None and re_ is not None and max(rk, re_) > TIE_RATIO * min(rk, re_):
                call = "supports" if rk > re_ else "contradicts"
            else:
                call = "neutral"
            rows.append((case, call, detail))
        calls = [c for _, c, _ in rows]
        if not rows:
            verdict = "no data"
        elif all(c == "supports" for c in calls):
            verdict = "supported"
        elif "supports" not in calls and "contradicts" in calls:
            verdict = "not supported"
        elif "supports" in calls and "contradicts" in calls or "supports" in calls:
            verdict = "partly supported"
        else:
            verdict = "undecided"
        out[claim] = (verdict, rows)
    return out
