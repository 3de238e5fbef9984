"""Gains for a camera and motors (``docs/tuning.md``): what each controller may tune, the
camera it is tuned for, the protocol and objective, and the seeded search.

A candidate is a point of the controller's :data:`TUNABLES` (log-scaled bounds). It becomes
the tables of a scenario file (:func:`candidate_tables`), read by
:func:`~ibvt_ctrl.config.scenario_from_mapping` like any file, so the file the tuning writes
runs exactly what was tuned. The objective (:func:`evaluate`) runs the compiled batch engine
on the training runs of :class:`TuneProtocol`: the 95th percentile over the runs the
candidate kept of the worst image error after the steady-state start, plus a weight on the
RMS voltage departure from the same gains through an ideal camera (same start), plus
:attr:`TuneProtocol.fail_px` · (1 + lost) when it lost any: a loss ranks a candidate worst,
and among candidates that lose the same number the better tracking of the others ranks
first. The constraint (:func:`latency_constraint`) is the
sampled linearization of :mod:`~ibvt_ctrl.analysis.noise_gain`: the loop must stay stable
with one frame of latency beyond the known one. The search is scipy's
:func:`~scipy.optimize.differential_evolution`, seeded, with the defaults in its first
population and a budget counted in evaluations (so a seed gives one result on any machine).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..config import scenario_from_mapping
from ..laws import camera_rule
from ..laws.controller import CONTROLLERS

__all__ = ["Tunable", "TUNABLES", "tunables", "derivative_for", "CameraSpec", "TuneProtocol",
           "candidate_tables",
           "default_values", "scenario_mapping", "training_runs", "training_scenarios",
           "Evaluation",
           "evaluate", "latency_constraint", "TuneResult", "tune", "held_out_starts",
           "compare_held_out", "Objective", "log_search"]


@dataclass(frozen=True)
class Tunable:
    """One tuned gain.

    Attributes
    ----------
    name : str
        Its name in reports (``rho``, ``visual_bandwidth_x``, ...).
    unit : str
    bounds : (float, float)
        The search interval (searched in log scale).
    table, key : str
        Where it goes in a scenario file: ``table`` one of ``"gains"``, ``"controller"``,
        ``"controller.robust"``, ``"controller.kalman"``.
    form : {"scalar", "pair0", "pair1", "equal", "diag"}
        The value itself; the first or second of a pair; both keys of ``key`` (``"rho1,
        rho2"``); ``v·I`` of a 2×2 matrix.
    description : str
    """

    name: str
    unit: str
    bounds: tuple
    table: str
    key: str
    form: str
    description: str

    def __post_init__(self):
        lo, hi = self.bounds
        if not (0 < lo < hi and math.isfinite(hi)):
            raise ValueError(f"Tunable {self.name}: bounds = {self.bounds!r} must be 0 < lo < hi")
        if self.form not in ("scalar", "pair0", "pair1", "equal", "diag"):
            raise ValueError(f"Tunable {self.name}: form = {self.form!r}")


_RHO = Tunable("rho", "rad/s", (10.0, 200.0), "gains", "rho1,rho2", "equal",
               "bandwidth of the robot and motor ESOs (eqs. 25, 34), ρ1 = ρ2")
_GAMMA1 = Tunable("Gamma1", "1/s", (0.5, 20.0), "gains", "Gamma1", "diag",
                  "image-error gain Γ1 = γ1·I (eq. 17)")
_CMD_W = Tunable("command_filter_w", "rad/s", (10.0, 400.0), "controller",
                 "command_filter_bandwidth", "pair0", "bandwidth of the ϖ_d command filter")
_CMD_TAU = Tunable("command_filter_tau", "rad/s", (20.0, 1000.0), "controller",
                   "command_filter_bandwidth", "pair1", "bandwidth of the τ_d command filter")

#: The gains each controller may tune, with bounds and units: the one place they are
#: declared. The camera's noise and latency are inputs (:class:`CameraSpec`), not gains.
TUNABLES = {
    "robust-eso": (
        Tunable("visual_bandwidth_x", "rad/s", (10.0, 300.0), "controller.robust",
                "visual_bandwidth", "pair0", "visual observer bandwidth, image x"),
        Tunable("visual_bandwidth_y", "rad/s", (1.0, 160.0), "controller.robust",
                "visual_bandwidth", "pair1", "visual observer bandwidth, image y"),
        _RHO, _CMD_W, _CMD_TAU, _GAMMA1,
        Tunable("torque_gain", "1/s", (4.0, 100.0), "controller.robust", "torque_gain",
                "scalar", "stiff torque loop Γ3 = g·I"),
    ),
    "kalman-vse": (
        Tunable("target_accel_rms", "m/s²", (0.05, 20.0), "controller.kalman",
                "target_accel_rms", "scalar", "the target's RMS acceleration (the VSE's Q)"),
        _RHO, _CMD_W, _CMD_TAU, _GAMMA1,
    ),
}


@dataclass(frozen=True)
class CameraSpec:
    """The camera and supply a tuning is for.

    Attributes
    ----------
    noise_px : float
        Gaussian pixel noise σ [px] (the controller is told it).
    latency_frames : int
        Camera latency [frames] (the controller is told it: a known latency).
    drop_prob : float
        Probability of a dropped frame, in [0, 1).
    voltage_limit : float
        The supply [V].
    """

    noise_px: float = 0.0
    latency_frames: int = 0
    drop_prob: float = 0.0
    voltage_limit: float = 12.0

    def __post_init__(self):
        o = "CameraSpec"
        if not (isinstance(self.noise_px, (int, float)) and math.isfinite(self.noise_px)
                and self.noise_px >= 0):
            raise ValueError(f"{o}: noise_px = {self.noise_px!r} must be finite and >= 0 [px]")
        if (isinstance(self.latency_frames, bool) or not isinstance(self.latency_frames, int)
                or not 0 <= self.latency_frames <= 20):
            raise ValueError(f"{o}: latency_frames = {self.latency_frames!r} must be an "
                             f"integer in [0, 20]")
        if not (isinstance(self.drop_prob, (int, float)) and 0.0 <= self.drop_prob < 1.0):
            raise ValueError(f"{o}: drop_prob = {self.drop_prob!r} must be in [0, 1)")
        if not (isinstance(self.voltage_limit, (int, float))
                and math.isfinite(self.voltage_limit) and self.voltage_limit > 0):
            raise ValueError(f"{o}: voltage_limit = {self.voltage_limit!r} must be > 0 [V]")

    def camera_table(self) -> dict:
        """``[camera_conditions]`` of this camera (its seed set per run)."""
        out = {}
        if self.noise_px > 0:
            out["noise_px"] = float(self.noise_px)
        if self.latency_frames:
            out["latency_frames"] = int(self.latency_frames)
        if self.drop_prob > 0:
            out["drop_prob"] = float(self.drop_prob)
        return out

    def controller_table(self) -> dict:
        """What the controller is told: ``camera_noise_px``, ``known_latency_frames`` and
        the supply."""
        return {"camera_noise_px": float(self.noise_px),
                "known_latency_frames": int(self.latency_frames),
                "voltage_limit": float(self.voltage_limit)}

    @property
    def random(self) -> bool:
        """Whether runs differ by seed."""
        return self.noise_px > 0 or self.drop_prob > 0


@dataclass(frozen=True)
class TuneProtocol:
    """The training and held-out runs and the objective's weights.

    Attributes
    ----------
    grid : tuple of (distance [m], x0 [px])
        Training starts (the robot grid).
    seeds : tuple of int
        Camera seeds per training start (one run if the camera is not random).
    t_final, steady_from : float
        Training horizon and the start of the error window [s].
    weight_px_per_V : float
        Weight of the RMS voltage departure in the objective [px/V].
    departure_cap : {"baseline", None} or float
        A cap on the RMS voltage departure [V]: ``"baseline"`` (default) the defaults' own
        on the training runs (a tuned candidate may not spend more voltage noise than the
        defaults do), a number, or None (no cap). A candidate above it is penalized by
        :attr:`cap_penalty_px_per_V` per volt of excess.
    fail_px : float
        What a lost run counts as in ``p95_max_error_px`` [px], and the objective's price
        of each lost run (:class:`Evaluation`); also the kept runs' percentile when none
        was kept, and the voltage term when no run gave a voltage departure.
    held_out_n, held_out_seeds, held_out_t_final, held_out_start_seed
        Held-out validation: random starts (1–3 m, |x0| ≤ 150 px, drawn with
        ``held_out_start_seed``), one camera seed each, the horizon [s].
    """

    grid: tuple = tuple((d, x0) for d in (1.0, 2.0, 3.0) for x0 in (-150.0, 0.0, 150.0))
    seeds: tuple = (0, 1, 2)
    t_final: float = 40.0
    steady_from: float = 20.0
    weight_px_per_V: float = 0.05
    departure_cap: object = "baseline"
    cap_penalty_px_per_V: float = 100.0
    fail_px: float = 1000.0
    held_out_n: int = 10
    held_out_seeds: tuple = tuple(range(101, 111))
    held_out_t_final: float = 600.0
    held_out_start_seed: int = 7


def default_values(controller: str, spec: CameraSpec) -> np.ndarray:
    """The controller's camera-aware defaults for ``spec`` as a point of its tunables
    (the baseline the tuning must beat and the first member of its population)."""
    from ..params import paper_parameters

    g = paper_parameters().gains
    vis = camera_rule.visual_bandwidth(spec.noise_px)
    cmd = camera_rule.command_filter_bandwidth(kalman=controller == "kalman-vse")
    from ..laws.kalman import KalmanVSEParams
    from ..laws.robust import RobustTuning
    known = {"visual_bandwidth_x": vis[0], "visual_bandwidth_y": vis[1], "rho": g.rho1,
             "command_filter_w": cmd[0], "command_filter_tau": cmd[1],
             "Gamma1": g.Gamma1[0][0], "torque_gain": RobustTuning().torque_gain,
             "target_accel_rms": KalmanVSEParams().target_accel_rms}
    return np.array([known[t.name] for t in tunables(controller, spec)], dtype=float)


def _tunables(controller: str) -> tuple:
    if controller not in TUNABLES:
        raise ValueError(f"controller = {controller!r} has no tunable gains; tunable: "
                         f"{sorted(TUNABLES)} (of {sorted(CONTROLLERS)})")
    return TUNABLES[controller]


def derivative_for(controller: str, spec: CameraSpec | None) -> str:
    """The derivative estimate the controller's defaults take for the camera ``spec``
    (:func:`~ibvt_ctrl.laws.camera_rule.derivative`; ``"command-filtered"`` without a
    spec): the tuned file names it."""
    if spec is None:
        return "command-filtered"
    return camera_rule.derivative(spec.noise_px)


def tunables(controller: str, spec: CameraSpec | None = None) -> tuple:
    """The gains tuned for ``controller`` on the camera ``spec``: :data:`TUNABLES`, less
    the command filters' bandwidths where the defaults take the analytic derivatives
    (below 0.5 px, for both controllers), which have no filter to tune."""
    tun = _tunables(controller)
    if derivative_for(controller, spec) != "command-filtered":
        tun = tuple(t for t in tun if t.key != "command_filter_bandwidth")
    return tun


def candidate_tables(controller: str, values, spec: CameraSpec | None = None) -> dict:
    """The scenario-file tables of a candidate, a point of :func:`tunables` for ``spec``:
    ``{table: {key: value}}``, with the derivative estimate named."""
    tun = tunables(controller, spec)
    values = np.asarray(values, dtype=float)
    if values.shape != (len(tun),) or not np.all(np.isfinite(values)) or np.any(values <= 0):
        raise ValueError(f"values = {values!r} must be {len(tun)} positive numbers: "
                         f"{[t.name for t in tun]}")
    tables: dict = {}
    for t, v in zip(tun, values):
        table = tables.setdefault(t.table, {})
        v = float(v)
        if t.form == "scalar":
            table[t.key] = v
        elif t.form == "equal":
            for k in t.key.split(","):
                table[k] = v
        elif t.form == "diag":
            table[t.key] = [[v, 0.0], [0.0, v]]
        else:
            pair = table.setdefault(t.key, [math.nan, math.nan])
            pair[0 if t.form == "pair0" else 1] = v
    # (named: the file keeps its meaning if the camera rule's default changes)
    tables.setdefault("controller", {})["derivative"] = derivative_for(controller, spec)
    return tables


def _merge(base: dict, extra: dict) -> dict:
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for k, v in extra.items():
        if isinstance(v, dict):
            out[k] = _merge(out.get(k, {}), v)
        else:
            out[k] = v
    return out


def scenario_mapping(controller: str, values, spec: CameraSpec, protocol: TuneProtocol,
                     base: dict | None = None) -> dict:
    """The whole scenario file of a candidate (a mapping for ``tomllib``-style files):
    ``base = "robot"`` (its ten minutes, the error window from 20 s), the camera, what the
    controller is told and the candidate's tables, on top of ``base`` (a scenario file's
    own mapping). The runs of :func:`evaluate` set their own horizon."""
    tables = candidate_tables(controller, values, spec)
    nested = {"controller": {}}
    for name, table in tables.items():
        if name.startswith("controller."):
            nested["controller"][name.split(".", 1)[1]] = table
        elif name == "controller":
            nested["controller"].update(table)
        else:
            nested[name] = table
    own = {"base": "robot", "camera_conditions": spec.camera_table(),
           "controller": spec.controller_table()}
    return _merge(_merge(base or {}, own), nested)


def _run_mapping(mapping: dict, start, seed, ideal: bool) -> dict:
    m = _merge(mapping, {"distance": float(start[0]), "x0_px": float(start[1])})
    if ideal:       # the reference: no camera latency, and the controller told so
        m = _merge(m, {"controller": {"known_latency_frames": 0}})
    cam = {} if ideal else dict(mapping.get("camera_conditions", {}))
    if cam:
        cam["seed"] = int(seed)
    m["camera_conditions"] = cam
    return m


def training_runs(spec: CameraSpec, protocol: TuneProtocol) -> list:
    """The training runs as ``(start, seed)`` pairs: each seed × each start of the grid
    (one seed if the camera is not random)."""
    seeds = protocol.seeds if spec.random else protocol.seeds[:1]
    return [(s, k) for k in seeds for s in protocol.grid]


def training_scenarios(mapping: dict, runs, *, t_final=None) -> tuple[list, list, np.ndarray]:
    """The scenarios of one candidate's runs ``[(start, seed), ...]``: through its camera,
    through an ideal camera (one per distinct start), and for each run the index of its
    ideal run."""
    if t_final is not None:
        mapping = _merge(mapping, {"t_final": float(t_final)})
    starts = list(dict.fromkeys(s for s, _ in runs))
    noisy = [scenario_from_mapping(_run_mapping(mapping, s, k, False), "candidate")
             for s, k in runs]
    ideal = [scenario_from_mapping(_run_mapping(mapping, s, 0, True), "candidate")
             for s in starts]
    return noisy, ideal, np.array([starts.index(s) for s, _ in runs], dtype=int)


@dataclass(frozen=True)
class Evaluation:
    """One candidate on a set of runs.

    Attributes
    ----------
    objective : float
        ``p95_kept_px + weight · rms_departure_V``, plus ``fail_px · (1 + lost)`` when any
        run was lost (so that one lost run of 27 ranks worse than any candidate that keeps
        them all, which the percentile alone would not do), plus the penalty of an
        infeasible candidate (:func:`tune`). The kept runs' percentile, not
        ``p95_max_error_px``: where every candidate loses a run or two (kalman-vse at 1 px,
        4 frames and 10 % drops loses 2 of 36 training runs, defaults and tuned gains
        alike), the percentile over all runs is ``fail_px`` for all of them, and the search
        ranked them by the voltage departure alone (2026-12-24: a tuned file with 34 px of
        error where the defaults keep 4 px, ``docs/tuning.md``).
    p95_max_error_px : float
        95th percentile over the runs of max(max |e_x|, max |e_y|) after ``steady_from``
        (a lost run counts as ``fail_px``) [px].
    p95_kept_px : float
        The same over the runs kept (in both cameras) alone [px]; ``fail_px`` when none
        was.
    max_error_px : float
        The worst of those [px].
    rms_departure_V : float
        RMS over runs, motors and frames after ``steady_from`` of u(camera) − u(ideal
        camera), same gains and start [V] (NaN when no run kept the target in both).
    lost : int
        Runs that lost the target or diverged (either camera).
    runs : int
    """

    objective: float
    p95_max_error_px: float
    max_error_px: float
    rms_departure_V: float
    lost: int
    runs: int
    p95_kept_px: float = math.nan


def evaluate(mapping: dict, controller: str, spec: CameraSpec, protocol: TuneProtocol, *,
             runs=None, t_final=None) -> Evaluation:
    """Run a candidate's scenario file on ``runs`` (``[(start, seed), ...]``, default
    :func:`training_runs`; compiled batch engine) for ``t_final`` (default the protocol's
    training horizon), the error window from the protocol's ``steady_from``, and score it
    (:class:`Evaluation`)."""
    from ..sim.batch import simulate_batch

    runs = training_runs(spec, protocol) if runs is None else list(runs)
    mapping = _merge(mapping, {"steady_state_from": float(protocol.steady_from)})
    noisy, ideal, which = training_scenarios(
        mapping, runs, t_final=protocol.t_final if t_final is None else t_final)
    nb = simulate_batch(noisy, controller, keep="traces")
    ib = simulate_batch(ideal, controller, keep="traces")
    worst = np.maximum(nb.metrics["max_abs_error_px_x"], nb.metrics["max_abs_error_px_y"])
    ok = (nb.status == "ok") & np.isfinite(worst)     # (a run without an error is lost)
    kept = ok & (ib.status == "ok")[which]
    worst = np.where(ok, worst, protocol.fail_px)
    p95 = float(np.percentile(worst, 95))
    p95_kept = float(np.percentile(worst[kept], 95)) if kept.any() else protocol.fail_px
    w = nb.t >= protocol.steady_from
    iu = [nb.output_names.index(n) for n in ("u1", "u2")]
    dep = math.nan
    if kept.any():
        idx = np.flatnonzero(kept)
        du = nb.outputs[w][:, idx][:, :, iu] - ib.outputs[w][:, which[idx]][:, :, iu]
        dep = float(np.sqrt(np.mean(du ** 2)))
    lost = int((~ok).sum() + (ib.status != "ok").sum())
    dep_term = protocol.fail_px if not math.isfinite(dep) else protocol.weight_px_per_V * dep
    objective = p95_kept + dep_term
    if lost:        # any lost run ranks worst (a percentile alone would hide one of 27)
        objective += protocol.fail_px * (1 + lost)
    return Evaluation(objective, p95, float(worst.max()), dep, lost,
                      len(noisy) + len(ideal), p95_kept)


def latency_constraint(mapping: dict, controller: str, spec: CameraSpec) -> float:
    """The constraint of a candidate: the spectral radius of the sampled linearization
    (:mod:`~ibvt_ctrl.analysis.noise_gain`, robot operating point at 2 m, δ̂ at the
    controller's δ_max, where robust-eso's layer gain is all on) with the known latency
    plus one frame, and plus half a frame (stability need not be monotone in the delay):
    feasible below 1. Returns the largest of them (inf if the point is not an equilibrium
    or the loop cannot be built)."""
    from . import noise_gain as ng

    sc = scenario_from_mapping(_merge(mapping, {"distance": 2.0, "x0_px": 0.0}), "candidate")
    opts = sc.options_for_run(None)
    try:
        op = ng.sampled_operating_point(sc, controller, opts,
                                        delta_hat=opts.robust.delta_max)
        K = ng.discrete_controller(op)
        plant, cam = ng.discrete_plant(sc), ng.camera_block(sc)
        L = spec.latency_frames
        return max(ng.spectral_radius(ng.noise_loop(plant, K, cam, L + extra))
                   for extra in (0.0, 0.5, 1.0))
    except (ValueError, np.linalg.LinAlgError):
        return math.inf


@dataclass
class Objective:
    """The search's objective: the log-scaled point to its score, every evaluation kept
    (``history``: values, Evaluation, constraint) and counted."""

    controller: str
    spec: CameraSpec
    protocol: TuneProtocol
    base: dict | None = None
    cap_V: float = math.inf
    history: list = field(default_factory=list)

    def values(self, z) -> np.ndarray:
        return np.exp(np.asarray(z, dtype=float))

    def __call__(self, z) -> float:
        v = self.values(z)
        mapping = scenario_mapping(self.controller, v, self.spec, self.protocol, self.base)
        ev = evaluate(mapping, self.controller, self.spec, self.protocol)
        rho = math.nan
        score = ev.objective
        if math.isfinite(ev.rms_departure_V) and ev.rms_departure_V > self.cap_V:
            score += self.protocol.cap_penalty_px_per_V * (ev.rms_departure_V - self.cap_V)
        if ev.lost == 0:                 # (a candidate that loses runs is already ranked)
            rho = latency_constraint(mapping, self.controller, self.spec)
            if not rho < 1.0:            # infeasible: worse than any feasible candidate
                score = self.protocol.fail_px + ev.objective + min(rho, 10.0)
        self.history.append((v, ev, rho, score))
        return float(score)


@dataclass(frozen=True)
class TuneResult:
    """What :func:`tune` found.

    Attributes
    ----------
    controller : str
    spec : CameraSpec
    protocol : TuneProtocol
    values, default : ndarray
        The tuned and the default point of :func:`tunables` for the camera.
    tuned, baseline : Evaluation
        On the training runs.
    constraint, baseline_constraint : float
        Their spectral radii (:func:`latency_constraint`).
    cap_V : float
        The cap on the voltage departure the search used [V] (inf: none).
    evaluations : int
        Of the search (the defaults' evaluation before it not counted).
    stopped_by : str
        ``"evaluations"``, ``"converged"`` or ``"time"`` (then the result depends on the
        machine's speed).
    wall_time_s : float
    seed : int
    history : list of (values, Evaluation, constraint, score)
    mapping : dict
        The tuned scenario file.
    """

    controller: str
    spec: CameraSpec
    protocol: TuneProtocol
    values: np.ndarray
    default: np.ndarray
    tuned: Evaluation
    baseline: Evaluation
    constraint: float
    baseline_constraint: float
    cap_V: float
    evaluations: int
    stopped_by: str
    wall_time_s: float
    seed: int
    history: list
    mapping: dict


def tune(controller: str, spec: CameraSpec, protocol: TuneProtocol | None = None, *,
         max_evals: int = 300, budget_s: float = 300.0, seed: int = 0, popsize: int = 3,
         base: dict | None = None, progress: Callable[[int, int, float], None] | None = None
         ) -> TuneResult:
    """Tune ``controller``'s gains for a camera (module notes).

    Parameters
    ----------
    controller : {"robust-eso", "kalman-vse"}
    spec : CameraSpec
    protocol : TuneProtocol, optional
    max_evals : int
        Evaluations of the objective (the search stops there, inside a generation if need
        be): with ``seed`` it fixes the result.
    budget_s : float
        A wall-time cap [s]; a search it stops is marked ``stopped_by = "time"``.
    seed : int
        Seeds the search (the camera's seeds are the protocol's).
    popsize : int
        scipy's population multiplier (``popsize · len(tunables)`` members).
    base : dict, optional
        A scenario file's mapping the candidates are laid on (its other keys kept).
    progress : callable, optional
        ``progress(evaluations, max_evals, best)`` after each evaluation.

    Raises
    ------
    ValueError
        For an unknown controller or a budget that is not positive.
    """
    tun = tunables(controller, spec)
    protocol = protocol or TuneProtocol()
    if isinstance(max_evals, bool) or not isinstance(max_evals, int) or max_evals < 1:
        raise ValueError(f"max_evals = {max_evals!r} must be an integer >= 1")
    if not (math.isfinite(budget_s) and budget_s > 0):
        raise ValueError(f"budget_s = {budget_s!r} must be > 0 [s]")
    structure = ((base or {}).get("controller") or {}).get("observer_structure")
    if structure == "cascade" and any(t.name == "rho" for t in tun):
        raise ValueError("tune's 'rho' is the single ESOs' ρ1 = ρ2, which the cascade ESO "
                         "(controller.observer_structure = 'cascade') does not use: tune "
                         "without it")
    obj = Objective(controller, spec, protocol, base)
    default = default_values(controller, spec)
    bounds = [(math.log(t.bounds[0]), math.log(t.bounds[1])) for t in tun]
    z0 = np.clip(np.log(default), [b[0] for b in bounds], [b[1] for b in bounds])
    t0 = time.perf_counter()
    base_map = scenario_mapping(controller, default, spec, protocol, base)   # (unclipped)
    first = evaluate(base_map, controller, spec, protocol)
    first_rho = latency_constraint(base_map, controller, spec) if first.lost == 0 else math.nan
    cap = protocol.departure_cap
    if cap == "baseline":                    # the defaults' own voltage departure
        obj.cap_V = (first.rms_departure_V if math.isfinite(first.rms_departure_V)
                     else math.inf)
    elif cap is not None:
        obj.cap_V = float(cap)
    remaining = max(1.0, budget_s - (time.perf_counter() - t0))
    found = log_search(obj, bounds, z0, seed=seed, max_evals=max_evals, budget_s=remaining,
                       popsize=popsize, progress=progress)
    k = found["best_index"]                  # the best evaluated
    values = obj.history[k][0]
    return TuneResult(controller, spec, protocol, values, default, obj.history[k][1],
                      first, obj.history[k][2], first_rho, obj.cap_V, len(obj.history),
                      found["stopped_by"], time.perf_counter() - t0, int(seed),
                      obj.history, scenario_mapping(controller, values, spec, protocol, base))


def log_search(fun: Callable, bounds, z0, *, seed: int, max_evals: int, budget_s: float,
               popsize: int = 3, progress=None) -> dict:
    """Minimize ``fun(z)`` over the box ``bounds`` (of the log of the gains) by scipy's
    differential evolution: Sobol initial population with ``z0`` in it, seeded, no polish,
    stopped after exactly ``max_evals`` evaluations (inside a generation if need be) or at
    ``budget_s`` of wall time.

    Returns
    -------
    dict
        ``best_z``, ``best_f``, ``best_index`` (into the evaluations, in order),
        ``scores`` (every evaluation's value), ``evaluations`` and ``stopped_by``
        (``"evaluations"``, ``"time"`` or ``"converged"``).
    """
    from scipy.optimize import differential_evolution

    t0 = time.perf_counter()
    state = {"stopped_by": "evaluations", "zs": [], "fs": []}

    def counted(z):
        if len(state["fs"]) >= max_evals:
            raise _Stop
        if time.perf_counter() - t0 > budget_s:
            state["stopped_by"] = "time"
            raise _Stop
        f = float(fun(z))
        state["zs"].append(np.array(z, dtype=float))
        state["fs"].append(f)
        if progress is not None:
            progress(len(state["fs"]), max_evals, min(state["fs"]))
        return f

    try:
        differential_evolution(counted, bounds, x0=z0, seed=seed, popsize=popsize,
                               maxiter=1_000_000, tol=0.0, atol=0.0, polish=False,
                               init="sobol", updating="immediate", workers=1)
        state["stopped_by"] = "converged"
    except _Stop:                            # (the budget: the best evaluated so far)
        pass
    k = int(np.argmin(state["fs"]))
    return dict(best_z=state["zs"][k], best_f=state["fs"][k], best_index=k,
                scores=list(state["fs"]), evaluations=len(state["fs"]),
                stopped_by=state["stopped_by"])


class _Stop(Exception):
    """The search's budget is spent."""


def held_out_starts(protocol: TuneProtocol) -> list:
    """The held-out starts: distance U(1, 3) m and x0 U(−150, 150) px, seeded."""
    rng = np.random.default_rng(protocol.held_out_start_seed)
    return [(float(rng.uniform(1.0, 3.0)), float(rng.uniform(-150.0, 150.0)))
            for _ in range(protocol.held_out_n)]


def compare_held_out(controller: str, mappings: dict, spec: CameraSpec,
                     protocol: TuneProtocol, *, t_final: float | None = None) -> dict:
    """Each scenario file of ``mappings`` (``{label: mapping}``) on the held-out runs: start
    k with camera seed ``held_out_seeds[k]``, ``t_final`` (default the protocol's held-out
    horizon), error window from ``steady_from``: ``{label: Evaluation}``."""
    if len(protocol.held_out_seeds) < protocol.held_out_n:
        raise ValueError(f"held_out_seeds has {len(protocol.held_out_seeds)} seeds for "
                         f"held_out_n = {protocol.held_out_n} runs; give one per run")
    runs = list(zip(held_out_starts(protocol), protocol.held_out_seeds))
    return {label: evaluate(mapping, controller, spec, protocol, runs=runs,
                            t_final=t_final or protocol.held_out_t_final)
            for label, mapping in mappings.items()}
