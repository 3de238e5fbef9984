"""Round-off sensitivity, measured (``docs/reproducibility.md``): a run is rerun with its
initial image point moved by ±1e-12·|s| (five reruns, in one batch with it); it is **round-off
chaotic** if a reported metric spreads over the ensemble by more than max(1 %, 0.01 px) of
itself, or if the reruns do not all end alike (kept or lost). A chaotic run is reported as its
ensemble's range, and verdicts are taken over the ensemble: the last bits of the arithmetic,
which differ between CPUs, decide its exact size.

For an image-frame scenario the perturbation scales ``s0_px``; for a world-frame one (the
``robot`` scenario) it moves the robot's start sideways by the distance that shifts the
image point by the same amount (Z/λ · 1e-12·|s|).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..scenario import Scenario
from ..sim.batch import simulate_batch
from ..sim.engines import start_perturbation

__all__ = ["PERTURBATIONS", "SPREAD_REL", "SPREAD_PX", "NEAR_LOSS_PX", "perturbed",
           "EnsembleMetric", "ensemble_metric", "ensemble_check", "range_text"]

#: The reruns' relative perturbations of the initial image point.
PERTURBATIONS = (-2e-12, -1e-12, 1e-12, 2e-12, 3e-12)
#: A metric is round-off chaotic beyond this relative spread, or beyond this many pixels.
SPREAD_REL = 0.01
SPREAD_PX = 0.01
#: A run whose steady-state error passes this [px] nearly lost the target (the image's
#: half-width is 256 px): the studies check it whatever its supply, as a run that failed.
NEAR_LOSS_PX = 100.0


def perturbed(scenario: Scenario, rel: float) -> Scenario:
    """``scenario`` with its initial image point moved by ``rel``·|s0|
    (:meth:`~ibvt_ctrl.scenario.Scenario.perturbed_start`)."""
    return scenario.perturbed_start(rel)


@dataclass(frozen=True)
class EnsembleMetric:
    """One metric of one run over its ensemble.

    Attributes
    ----------
    nominal : float
        The run's own value (NaN when it failed).
    low, high : float
        The ensemble's range (the run and its reruns; NaN where every member failed).
    chaotic : bool
        Round-off chaotic (module notes).
    lost : int
        Members that failed.
    members : int
        The ensemble's size (the run and its reruns).
    """

    nominal: float
    low: float
    high: float
    chaotic: bool
    lost: int
    members: int = 1 + len(PERTURBATIONS)

    def as_dict(self) -> dict:
        return dict(value=self.nominal, low=self.low, high=self.high,
                    round_off_chaotic=self.chaotic, ensemble_lost=self.lost)


def ensemble_metric(values, ok, pixels: bool = True) -> EnsembleMetric:
    """One metric judged over an ensemble: ``values`` of the run (first) and its reruns,
    ``ok`` whether each kept the target. Round-off chaotic when the members do not all end
    alike, or when the metric spreads over those that kept the target by more than
    max(:data:`SPREAD_REL` of the run's value, :data:`SPREAD_PX` for a pixel metric)."""
    v = np.asarray(values, dtype=float)
    ok = np.asarray(ok, dtype=bool)
    good = v[ok & np.isfinite(v)]
    low = float(good.min()) if good.size else math.nan
    high = float(good.max()) if good.size else math.nan
    nominal = float(v[0]) if ok[0] else math.nan
    floor = SPREAD_PX if pixels else 0.0
    spread = high - low if good.size else 0.0
    ref = abs(nominal) if math.isfinite(nominal) else abs(high)
    chaotic = bool((0 < ok.sum() < ok.size) or spread > max(SPREAD_REL * ref, floor))
    return EnsembleMetric(nominal, low, high, chaotic, int((~ok).sum()), int(ok.size))


def ensemble_check(scenarios, controller: str, metrics=("max_abs_error_px_x",
                                                        "max_abs_error_px_y"), *,
                   options=None, perturbations=PERTURBATIONS,
                   substeps: int | None = None, nominal=None) -> list:
    """Run each scenario and its reruns (one compiled batch) and judge each metric.

    Parameters
    ----------
    scenarios : sequence of Scenario
    controller : str
    metrics : sequence of str
        Of :data:`~ibvt_ctrl.sim.batch_result.BATCH_METRICS` (pixel metrics take the
        0.01 px floor; the others only the 1 %).
    options : ControllerOptions, optional
        As :func:`~ibvt_ctrl.sim.batch.simulate_batch`.
    substeps : int, optional
        RK4 substeps per frame (as the runs being checked had).
    nominal : tuple (BatchResult, sequence of int), optional
        The batch the scenarios themselves were run in (by
        :func:`~ibvt_ctrl.sim.batch.simulate_batch`, with this ``controller``, ``options``
        and ``substeps``) and each scenario's index in it: the runs' own status and metrics
        are read from it instead of being run again (a batch run with another period,
        substeps, backend or options is refused once the reruns have run). A run of a
        batch does not depend on the other runs in it or on the threads, so the verdicts
        are the same to the last bit (``tests/test_roundoff.py``); only the reruns run.

    Returns
    -------
    list of dict
        Per scenario: ``{metric: EnsembleMetric}``, ``"chaotic"`` (any metric chaotic) and
        ``"status"`` (the run's own status).

    Raises
    ------
    ValueError
        ``nominal`` does not hold these scenarios, or was run otherwise.
    """
    scenarios = list(scenarios)
    m = len(perturbations)
    if nominal is not None:
        own, index = nominal[0], [int(i) for i in nominal[1]]
        rel = start_perturbation()      # the batch holds its runs as the test hook moved them
        held = [sc.perturbed_start(rel) if rel else sc for sc in scenarios]
        if len(index) != len(scenarios) or any(
                not 0 <= i < len(own) or own.scenarios[i] != sc
                for i, sc in zip(index, held)):
            raise ValueError(f"nominal = (a batch of {len(own)} runs, indices {index}) must "
                             f"hold the {len(scenarios)} scenarios checked, at those indices")
        if own.controller != controller:
            raise ValueError(f"nominal's controller {own.controller!r} must be the one "
                             f"checked, {controller!r}")
        runs = [perturbed(sc, p) for sc in scenarios for p in perturbations]
        reruns = simulate_batch(runs, controller, options=options, substeps=substeps)
        # the reruns must have been run as the runs were: the same period, substeps,
        # backend and options (each run's, as the batch resolved them)
        for key in ("period", "substeps", "backend"):
            if own.info.get(key) != reruns.info.get(key):
                raise ValueError(f"nominal's {key} = {own.info.get(key)!r} must be the "
                                 f"reruns' {reruns.info.get(key)!r}")
        mine = own.info.get("run_options")
        theirs = reruns.info["run_options"]
        if mine is None or any(mine[i] != theirs[k * m] for k, i in enumerate(index)):
            raise ValueError("nominal's runs must have been run with the options checked")
        status = [np.concatenate([own.status[i:i + 1], reruns.status[k * m:(k + 1) * m]])
                  for k, i in enumerate(index)]
        values = {name: [np.concatenate([own.metrics[name][i:i + 1],
                                         reruns.metrics[name][k * m:(k + 1) * m]])
                         for k, i in enumerate(index)] for name in metrics}
    else:
        runs = [r for sc in scenarios for r in [sc] + [perturbed(sc, p) for p in perturbations]]
        batch = simulate_batch(runs, controller, options=options, substeps=substeps)
        sl = [slice(k * (m + 1), (k + 1) * (m + 1)) for k in range(len(scenarios))]
        status = [batch.status[s] for s in sl]
        values = {name: [batch.metrics[name][s] for s in sl] for name in metrics}
    out = []
    for k in range(len(scenarios)):
        ok = status[k] == "ok"
        row = {"status": str(status[k][0])}
        chaotic_any = False
        for name in metrics:
            row[name] = ensemble_metric(values[name][k], ok, pixels="px" in name)
            chaotic_any |= row[name].chaotic
        row["chaotic"] = chaotic_any
        out.append(row)
    return out


def range_text(metric: EnsembleMetric, nd: int = 2, unit: str = "px") -> str:
    """``"1.23 px"``, or ``"129–199 px, round-off chaotic"`` for a chaotic metric."""
    if not math.isfinite(metric.low):
        return "lost in every member of the ensemble"
    if not metric.chaotic:
        return f"{metric.nominal:.{nd}f} {unit}"
    lost = f", lost in {metric.lost} of {metric.members}" if metric.lost else ""
    return f"{metric.low:.{nd}f}–{metric.high:.{nd}f} {unit}, round-off chaotic{lost}"
