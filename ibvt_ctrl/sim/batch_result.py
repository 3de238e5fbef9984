"""The results of the batch engine: :class:`BatchResult` and :class:`RunFailure`."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .. import errors as _errors
from ..errors import SimulationError, SingularInteractionError, TargetLostError
from ..laws.controller import CONTROLLER_OUTPUTS
from .result import SimulationResult
from .sampling import sampled_signals

__all__ = ["BATCH_METRICS", "RUN_STATUSES", "RunFailure", "BatchResult"]

#: Status of a run: finished, diverged (a signal not finite or beyond its limit), or the
#: target lost (left the image, or reached the horizon y <= 0).
RUN_STATUSES = ("ok", "diverged", "target_lost")

#: Per-run metrics, the definitions of :func:`~ibvt_ctrl.analysis.metrics.steady_state_metrics`
#: flattened: image error [px] over the steady-state window, voltages [V].
BATCH_METRICS = ("max_abs_error_px_x", "max_abs_error_px_y", "rms_error_px_x",
                 "rms_error_px_y", "max_abs_voltage_V", "max_abs_voltage_ss_V",
                 "voltage_total_variation_V", "steady_state_from_s")


# --------------------------------------------------------------------------- failures
@dataclass(frozen=True)
class RunFailure:
    """Why and when one run of a batch stopped.

    Attributes
    ----------
    status : {"diverged", "target_lost"}
    error_type : str
        Name of the :mod:`ibvt_ctrl.errors` exception the sampled engine raises for it.
    condition : str
        The violated condition, in words.
    t : float
        Time [s] (the sample, or the RK4 substep start for a failure between samples).
    signal : str or None
        The signal that violated the condition.
    state : ndarray
        The run's plant (or controller) state at ``t``.
    """

    status: str
    error_type: str
    condition: str
    t: float
    signal: str | None
    state: np.ndarray = field(repr=False)

    @classmethod
    def from_exception(cls, exc: SimulationError) -> "RunFailure":
        lost = isinstance(exc, (TargetLostError, SingularInteractionError))
        return cls("target_lost" if lost else "diverged", type(exc).__name__, exc.condition,
                   exc.t, exc.signal, exc.state)

    def to_exception(self) -> SimulationError:
        """The exception the ``"sampled"`` engine would raise for this run."""
        cls = getattr(_errors, self.error_type, SimulationError)
        return cls(self.condition, t=self.t, state=self.state, signal=self.signal)

    def __str__(self) -> str:
        return str(self.to_exception())


#: ``BatchResult.info`` entries that hold one value per run (lists), and entries that hold
#: one value for the batch or, where its runs differ, a list of each run's.
_PER_RUN_INFO = ("frames_lost", "frames_rejected", "run_options")
_SHARED_OR_PER_RUN_INFO = ("eso_form", "derivative", "parallel")


# --------------------------------------------------------------------------- result
@dataclass(frozen=True)
class BatchResult:
    """Metrics, statuses and (optionally) traces of N closed-loop runs.

    Attributes
    ----------
    scenarios : tuple of Scenario
        The runs, in order.
    controller : str
    status : ndarray of str, shape (N,)
        One of :data:`RUN_STATUSES` per run.
    failures : tuple of (RunFailure or None)
        Why each failed run stopped; None for the runs that finished.
    metrics : dict of str to ndarray (N,)
        :data:`BATCH_METRICS`; NaN for a failed run (its ``status`` says why).
    t : ndarray (n_t,) or None
        Recorded sample times [s] (every ``decimate``-th sample) with ``keep="traces"``.
    states : ndarray (n_t, N, 6 or 9) or None
        Plant (and pose) states at ``t``; NaN after a run's failure.
    outputs : ndarray (n_t, N, len(output_names)) or None
        Controller outputs at ``t``; NaN after a run's failure.
    measured : ndarray (n_t, N, 3) or None
        The image point given to the controller [px] and 1.0 where it was a fresh image.
    wall_time_s : float
        Wall-clock time of the simulation [s].
    info : dict
        Period, substeps, decimation, backend, whether the parallel loop ran
        (``parallel``), frames lost and rejected per run, each run's options as the batch
        resolved them (``run_options``).
    output_names : tuple of str
        Names of the controller outputs (``ControllerCore.output_names``).
    """

    scenarios: tuple
    controller: str
    status: np.ndarray
    failures: tuple
    metrics: dict
    t: np.ndarray | None = None
    states: np.ndarray | None = None
    outputs: np.ndarray | None = None
    wall_time_s: float = 0.0
    info: dict = field(default_factory=dict)
    measured: np.ndarray | None = None
    output_names: tuple = CONTROLLER_OUTPUTS

    def __len__(self) -> int:
        return len(self.scenarios)

    @property
    def ok(self) -> np.ndarray:
        """True for the runs that finished, shape (N,)."""
        return self.status == "ok"

    @property
    def fail_time_s(self) -> np.ndarray:
        """Failure time [s] per run; NaN for the runs with ``status == "ok"``."""
        return np.array([np.nan if f is None else f.t for f in self.failures])

    @property
    def fail_signal(self) -> tuple:
        """The signal that failed, per run (None for the runs that finished)."""
        return tuple(None if f is None else f.signal for f in self.failures)

    def run_metrics(self, i: int) -> dict:
        """Metrics of run ``i`` in the layout of
        :func:`~ibvt_ctrl.analysis.metrics.steady_state_metrics` (the keys it shares)."""
        self._check_index(i)
        if self.failures[i] is not None:
            raise self.failures[i].to_exception()
        m = {k: float(v[i]) for k, v in self.metrics.items()}
        return {"max_abs_error_px": {"x": m["max_abs_error_px_x"], "y": m["max_abs_error_px_y"]},
                "rms_error_px": {"x": m["rms_error_px_x"], "y": m["rms_error_px_y"]},
                "max_abs_voltage_V": m["max_abs_voltage_V"],
                "max_abs_voltage_ss_V": m["max_abs_voltage_ss_V"],
                "voltage_total_variation_V": m["voltage_total_variation_V"],
                "steady_state_from_s": m["steady_state_from_s"]}

    def run(self, i: int, *, upto_failure: bool = False) -> SimulationResult:
        """Run ``i`` as a :class:`SimulationResult` (needs ``keep="traces"``).

        Parameters
        ----------
        i : int
        upto_failure : bool
            For a failed run, return the samples recorded before the failure instead of
            raising its exception.

        Raises
        ------
        SimulationError
            Run ``i`` failed (and ``upto_failure`` is false): the exception the
            ``"sampled"`` engine raises for it.
        """
        self._check_index(i)
        if self.states is None:
            raise ValueError("this batch kept metrics only (keep='metrics'); simulate with "
                             "keep='traces' to get the runs' time histories")
        fail = self.failures[i]
        if fail is not None and not upto_failure:
            raise fail.to_exception()
        states, outs, t = self.states[:, i], self.outputs[:, i], self.t
        measured = None if self.measured is None else self.measured[:, i]
        if fail is not None:  # the samples before the failure (NaN from there on)
            recorded = np.all(np.isfinite(states), axis=1) & np.all(np.isfinite(outs), axis=1)
            n_ok = int(np.argmin(recorded)) if not recorded.all() else len(t)
            states, outs, t = states[:n_ok], outs[:n_ok], t[:n_ok]
            measured = None if measured is None else measured[:n_ok]
        sc = self.scenarios[i]
        signals = sampled_signals(t, states, outs, sc, self.output_names, measured)
        return SimulationResult(t=t, signals=signals, scenario=sc,
                                controller=self.controller, engine="batch",
                                wall_time_s=self.wall_time_s / len(self), info=dict(self.info))

    def _check_index(self, i):
        if not (-len(self) <= i < len(self)):
            raise IndexError(f"run index {i} is out of range for a batch of {len(self)} runs")

    @classmethod
    def concatenate(cls, parts: Sequence["BatchResult"], order=None) -> "BatchResult":
        """One result from the results of several batches (same controller, horizon,
        period and keep mode), runs in the order of ``parts``; ``order[j]`` is the
        position in the merged result of the j-th run of the concatenation.

        ``info`` is the first part's, with the per-run entries (``frames_lost``,
        ``frames_rejected``, ``run_options``, and ``eso_form``/``derivative``/``parallel``
        where the parts differ) merged
        run by run, ``jit_s`` summed over the parts, ``n_parts`` and
        ``part_wall_times_s``."""
        parts = list(parts)
        if not parts:
            raise ValueError("parts is empty; give at least one BatchResult")
        first = parts[0]
        for k, p in enumerate(parts[1:], 1):
            if p.controller != first.controller:
                raise ValueError(f"parts[{k}].controller = {p.controller!r} differs from "
                                 f"parts[0].controller = {first.controller!r}")
            if (p.states is None) != (first.states is None):
                raise ValueError(f"parts[{k}] and parts[0] differ in keep mode (traces)")
        n = sum(len(p) for p in parts)
        perm = np.arange(n) if order is None else np.asarray(order)
        inv = np.empty(n, dtype=int)
        inv[perm] = np.arange(n)

        def cat(arrays, axis=0):
            return np.concatenate(arrays, axis=axis).take(inv, axis=axis)

        scen = [s for p in parts for s in p.scenarios]
        fails = [f for p in parts for f in p.failures]
        traces = first.states is not None
        info = dict(first.info, n_parts=len(parts),
                    part_wall_times_s=[p.wall_time_s for p in parts])
        if all("jit_s" in p.info for p in parts):
            info["jit_s"] = sum(p.info["jit_s"] for p in parts)
        for key in _PER_RUN_INFO:
            if all(key in p.info for p in parts):
                runs = [v for p in parts for v in p.info[key]]
                info[key] = [runs[j] for j in inv]
        for key in _SHARED_OR_PER_RUN_INFO:
            if not all(key in p.info for p in parts):
                continue
            values = [p.info[key] for p in parts]
            if any(isinstance(v, list) for v in values) or any(v != values[0] for v in values):
                runs = [x for p, v in zip(parts, values)
                        for x in (v if isinstance(v, list) else [v] * len(p))]
                info[key] = [runs[j] for j in inv]
        return cls(scenarios=tuple(scen[j] for j in inv), controller=first.controller,
                   status=cat([p.status for p in parts]),
                   failures=tuple(fails[j] for j in inv),
                   metrics={k: cat([p.metrics[k] for p in parts]) for k in BATCH_METRICS},
                   t=first.t, states=cat([p.states for p in parts], 1) if traces else None,
                   outputs=cat([p.outputs for p in parts], 1) if traces else None,
                   measured=cat([p.measured for p in parts], 1) if traces else None,
                   wall_time_s=sum(p.wall_time_s for p in parts), info=info,
                   output_names=first.output_names)
