"""The pixel-noise path of the sampled loop, measured linearly (``docs/real-camera.md``).

The sampled controller (one frame of :func:`~ibvt_ctrl.laws.step.controller_step`, the
loop's own step) is linearized at the tracking equilibrium of a still target, s = s_d,
ϖ = τ = 0, by central differences of :meth:`~ibvt_ctrl.laws.controller.ControllerCore.step`;
the plant (:func:`~ibvt_ctrl.blocks.plant.make_plant`, linearized by
:func:`control.linearize`) is discretized with its zero-order-held voltages by
:func:`control.sample_system`. With the camera between them (the latency of the sampled
loop, whole frames and the interpolated fraction, then the pixel noise, then the depth of
the noisy row, as :func:`~ibvt_ctrl.sim.loop.sampled_loop` forms them) the blocks are
connected by name with :func:`control.interconnect` into a discrete-time system from the
pixel noise ``n_x, n_y`` [px] to the true image error and the voltages.

For white noise of σ px on each axis at the frame rate the stationary covariance of the
loop's state is ``σ²X`` with ``X`` from :func:`control.dlyap` (``A X Aᵀ - X + B Bᵀ = 0``),
and each output's RMS is ``σ`` times its **RMS gain** ``sqrt((C X Cᵀ + D Dᵀ)_ii)`` (its
H2 norm for a single output, :func:`control.norm`).

What is frozen. Four parts of the controller state are not linearizable or not dynamic at
the equilibrium and are held at stated values (parameters of the linear model):

* δ̂ (eq. 19 integrates ``|Φᵀe1|``, which has a kink at e1 = 0): at ``delta_hat``, the
  value the noisy run settles at (robust-eso's leakage balances the adaptation; the study
  passes the mean of its simulated runs over the steady window);
* the Kalman VSE's covariance P at its steady state (the filter is iterated at the
  equilibrium until P stops moving): the state's dependence on P is multiplied by the
  innovation, which is zero there, so this is exact to first order;
* the gate's statistics (rejection count, innovation scale, gap): every frame accepted;
* the intervals of the known-latency history (constant frame period).

The voltage's RMS is split **by path**: the controller's output is ``u = C_c x_c + D_c m``
with ``m`` the measurements, so ``u`` is the sum of one term per block of the controller
state (visual observer, ESOs, command filters, …), the direct image term ``D_c[:, x, y, Z]``
(the noisy point itself) and the direct wheel term ``D_c[:, w, τ]``. The RMS of each term
comes from the same covariance; the terms are correlated, so their squares need not add up
to the total's.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import control as ct
import numpy as np

from ..blocks.plant import make_plant
from ..laws.controller import CONTROLLER_INPUTS, ControllerCore, ControllerOptions
from ..model.camera import depth_of_row
from ..scenario import Scenario
from .linear import LINEARIZATION_EPS
from .margins import _first_unstable_delay_ms

__all__ = [
    "FROZEN_BLOCKS",
    "SampledOperatingPoint",
    "sampled_operating_point",
    "discrete_controller",
    "discrete_plant",
    "latency_block",
    "camera_block",
    "noise_loop",
    "NoiseGains",
    "noise_gains",
    "rms_gains",
    "path_matrices",
    "voltage_paths",
    "noise_latency_margin",
    "spectral_radius",
    "simulated_noise_rms",
    "NOISE_PATH_CONTROLLERS",
    "ESO_BANDWIDTHS",
    "VISUAL_BANDWIDTH_FACTORS",
    "noise_scenario",
    "noise_path_study",
]

#: Controller state blocks held at their operating value (module notes).
FROZEN_BLOCKS = ("delta_hat", "vse_P", "gate_count")
#: The measurements the linear controller reads (``x_d, y_d`` are constants).
_MEAS = CONTROLLER_INPUTS[:7]


def _frozen_mask(core: ControllerCore) -> np.ndarray:
    frozen = np.zeros(core.layout.size, dtype=bool)
    for block in core.layout.blocks:
        if block.name in FROZEN_BLOCKS:
            frozen[block.offset:block.offset + block.size] = True
        elif block.name == "w_hist":        # the intervals of the history are constants
            for i, label in enumerate(block.names):
                frozen[block.offset + i] = label.startswith("dt_")
    return frozen


@dataclass(frozen=True)
class SampledOperatingPoint:
    """The equilibrium of the sampled controller at s = s_d with a still target.

    Attributes
    ----------
    core : ControllerCore
        The sampled controller (period ``scenario.dt``).
    state : ndarray (n_c,)
        Its state there (δ̂ at ``delta_hat``, P settled).
    meas : ndarray (9,)
        ``CONTROLLER_INPUTS`` there: s_d, Z(s_d), zero wheel speeds and torques, s_d.
    free : ndarray of bool (n_c,)
        The states the linear model keeps (the others are :data:`FROZEN_BLOCKS`).
    residual : float
        ``max(|u|, |x_c⁺ - x_c|)`` over the kept states at the point (0 at an equilibrium).
    delta_hat : ndarray (2,) or None
        The frozen δ̂ [m/s] (None without a bound estimator).
    """

    core: ControllerCore
    state: np.ndarray
    meas: np.ndarray
    free: np.ndarray
    residual: float
    delta_hat: np.ndarray | None


def sampled_operating_point(scenario: Scenario, controller: str,
                            options: ControllerOptions | None = None, *, delta_hat=None,
                            settle_frames: int = 20000) -> SampledOperatingPoint:
    """The sampled controller of a run of ``scenario`` at its tracking equilibrium.

    Parameters
    ----------
    scenario : Scenario
        Supplies the controller's model (``controller_params``), s_d and the period ``dt``.
    controller : str
        Any of :data:`~ibvt_ctrl.laws.controller.CONTROLLERS`.
    options : ControllerOptions, optional
        Default ``scenario.controller_options``; the period is set to ``scenario.dt``.
    delta_hat : array_like (2,), optional
        The frozen δ̂ [m/s]; default 0 (the controller's initial value).
    settle_frames : int
        Most frames the step is iterated at the point for the Kalman VSE's P to settle.

    Raises
    ------
    ValueError
        For a negative or non-finite ``delta_hat``, or if the point is not an equilibrium
        (the controller asks a voltage there) or P does not settle.
    """
    opts = dataclasses.replace(scenario.options_for_run(options), period=scenario.dt)
    core = ControllerCore(controller, scenario.controller_params, opts)
    cam = scenario.controller_params.camera
    sd = np.asarray(scenario.sd, dtype=float)
    meas = np.concatenate([sd, [depth_of_row(sd[1], cam.focal_length, cam.height)],
                           np.zeros(4), sd])
    x = core.initial_state(meas)
    frozen_delta = None
    if core.has_bound_estimator:
        frozen_delta = np.zeros(2) if delta_hat is None else np.asarray(delta_hat, float)
        if (frozen_delta.shape != (2,) or not np.all(np.isfinite(frozen_delta))
                or np.any(frozen_delta < 0)):
            raise ValueError(f"delta_hat = {delta_hat!r} must be two finite numbers >= 0 "
                             f"[m/s]")
        a = core.layout.offset("delta_hat")
        x[a:a + 2] = frozen_delta
    free = _frozen_mask(core)
    free = ~free
    if core.has_visual_kalman:              # P to its steady state at the equilibrium
        a = core.layout.offset("vse_P")
        n = core.layout.vse_dim ** 2
        for _ in range(int(settle_frames)):
            _, nxt = core.step(x, meas)
            change = np.max(np.abs(nxt[a:a + n] - x[a:a + n]))
            x[a:a + n] = nxt[a:a + n]
            if change <= 1e-14 * np.max(np.abs(x[a:a + n])):
                break
        else:
            raise ValueError(f"the Kalman VSE's P did not settle in {settle_frames} frames")
    out, nxt = core.step(x, meas)
    residual = float(max(np.max(np.abs(out[:2])), np.max(np.abs((nxt - x)[free]))))
    if not residual <= 1e-9:
        raise ValueError(f"{controller}: s = s_d with a still target is not an equilibrium "
                         f"of the sampled controller (residual {residual:.3g})")
    return SampledOperatingPoint(core, x, meas, free, residual, frozen_delta)


def discrete_controller(op: SampledOperatingPoint, eps: float = LINEARIZATION_EPS
                        ) -> ct.StateSpace:
    """The sampled controller linearized at ``op`` by central differences of its step.

    Returns
    -------
    ct.StateSpace
        ``dt = period``; inputs ``x, y, Z, w1, w2, tau1, tau2`` (deviations, SI), outputs
        ``u1, u2``, states the kept controller states (their names).
    """
    core, x0, m0, free = op.core, op.state, op.meas, op.free
    idx = np.flatnonzero(free)
    n, nm = idx.size, len(_MEAS)

    def f(x, m):
        out, nxt = core.step(x, m)
        return nxt[idx], out[:2]

    A, C = np.empty((n, n)), np.empty((2, n))
    B, D = np.empty((n, nm)), np.empty((2, nm))
    for j, i in enumerate(idx):
        xp, xm = x0.copy(), x0.copy()
        xp[i] += eps
        xm[i] -= eps
        (fp, gp), (fm, gm) = f(xp, m0), f(xm, m0)
        A[:, j], C[:, j] = (fp - fm) / (2 * eps), (gp - gm) / (2 * eps)
    for j in range(nm):
        mp, mm = m0.copy(), m0.copy()
        mp[j] += eps
        mm[j] -= eps
        (fp, gp), (fm, gm) = f(x0, mp), f(x0, mm)
        B[:, j], D[:, j] = (fp - fm) / (2 * eps), (gp - gm) / (2 * eps)
    names = [core.state_names[i] for i in idx]
    return ct.ss(A, B, C, D, core.options.period, name="controller", inputs=list(_MEAS),
                 outputs=["u1", "u2"], states=names)


def discrete_plant(scenario: Scenario, eps: float = LINEARIZATION_EPS) -> ct.StateSpace:
    """The plant at s = s_d, ϖ = τ = 0, u = 0 with zero-order-held voltages over the
    camera period (:func:`control.linearize` of the plant block, then
    :func:`control.sample_system` with ``"zoh"``).

    Returns
    -------
    ct.StateSpace
        ``dt = scenario.dt``; inputs ``u1, u2``; outputs the true image point ``x_true,
        y_true`` [m], ``w1, w2, tau1, tau2`` and the true image error ``e1_x_px, e1_y_px``
        [px] (deviations).
    """
    p = scenario.params
    plant = make_plant(p, fov_check=False)
    x0 = np.concatenate([scenario.sd, np.zeros(4)])
    lin = ct.linearize(plant, x0, np.zeros(plant.ninputs), eps=eps)
    ins = [plant.input_labels.index(s) for s in ("u1", "u2")]
    rows = [plant.output_labels.index(s) for s in ("x", "y", "w1", "w2", "tau1", "tau2")]
    C = np.asarray(lin.C)[rows]
    C = np.vstack([C, C[:2] / p.camera.pixel_pitch])
    D = np.zeros((C.shape[0], 2))
    cont = ct.ss(lin.A, np.asarray(lin.B)[:, ins], C, D)
    disc = ct.sample_system(cont, scenario.dt, method="zoh")
    return ct.ss(disc.A, disc.B, disc.C, disc.D, scenario.dt, name="plant",
                 inputs=["u1", "u2"],
                 outputs=["x_true", "y_true", "w1", "w2", "tau1", "tau2", "e1_x_px",
                          "e1_y_px"],
                 states=list(plant.state_labels))


def latency_block(latency_frames: float, dt: float) -> ct.StateSpace:
    """The camera's latency as the sampled loop forms it: the point of ``W =
    floor(latency)`` frames before, and for a fraction ``f`` the blend ``(1-f)·p[k-W] +
    f·p[k-W-1]``. Inputs ``x_true, y_true``, outputs ``x_cam, y_cam``."""
    L = float(latency_frames)
    if not (np.isfinite(L) and L >= 0):
        raise ValueError(f"latency_frames = {latency_frames!r} must be finite and >= 0")
    whole = int(math.floor(L + 1e-9))
    frac = L - whole
    if frac < 1e-9:
        frac = 0.0
    depth = whole + (1 if frac > 0 else 0)       # frames of history held
    n = 2 * depth
    A, B = np.zeros((n, n)), np.zeros((n, 2))
    C, D = np.zeros((2, n)), np.zeros((2, 2))
    if depth:
        B[0:2] = np.eye(2)                       # slot j holds p[k - 1 - j]
        for j in range(1, depth):
            A[2 * j:2 * j + 2, 2 * j - 2:2 * j] = np.eye(2)

    def put(age, weight):                        # p[k - age] into the output
        if age == 0:
            D[:] += weight * np.eye(2)
        else:
            C[:, 2 * (age - 1):2 * age] += weight * np.eye(2)

    put(whole, 1.0 - frac)
    if frac > 0:
        put(whole + 1, frac)
    states = [f"p{a}_lag{j + 1}" for j in range(depth) for a in ("x", "y")]
    return ct.ss(A, B, C, D, dt, name="latency", inputs=["x_true", "y_true"],
                 outputs=["x_cam", "y_cam"], states=states)


def camera_block(scenario: Scenario) -> ct.StateSpace:
    """The point the controller is given: the (delayed) true point plus the pixel noise
    ``n_x, n_y`` [px] in metres, and the depth of the noisy row (``Z = λh/y``, linearized
    at s_d). Inputs ``x_cam, y_cam, n_x, n_y``, outputs ``x, y, Z``."""
    cam = scenario.params.camera
    pitch = cam.pixel_pitch
    y0 = float(scenario.sd[1])
    dZ = -cam.focal_length * cam.height / y0 ** 2
    D = np.array([[1.0, 0.0, pitch, 0.0],
                  [0.0, 1.0, 0.0, pitch],
                  [0.0, dZ, 0.0, dZ * pitch]])
    return ct.ss(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((3, 0)), D, scenario.dt,
                 name="camera", inputs=["x_cam", "y_cam", "n_x", "n_y"],
                 outputs=["x", "y", "Z"])


def noise_loop(plant: ct.StateSpace, controller: ct.StateSpace, camera: ct.StateSpace,
               latency_frames: float = 0.0) -> ct.StateSpace:
    """The discrete closed loop from the pixel noise ``n_x, n_y`` [px] to the true image
    error ``e1_x_px, e1_y_px`` [px], the voltages ``u1, u2`` [V] and the measurements
    ``x, y, Z, w1, w2, tau1, tau2`` (:func:`control.interconnect` by signal name)."""
    dt = plant.dt
    blocks = [plant, latency_block(latency_frames, dt), camera, controller]
    outs = ["e1_x_px", "e1_y_px", "u1", "u2", *list(_MEAS)]
    return ct.interconnect(blocks, inplist=["n_x", "n_y"], inputs=["n_x", "n_y"],
                           outlist=outs, outputs=outs, dt=dt, check_unused=False)


def spectral_radius(sys: ct.StateSpace) -> float:
    """Largest eigenvalue modulus of ``sys.A`` (< 1: a stable discrete system)."""
    A = np.asarray(sys.A)
    return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0


def rms_gains(loop: ct.StateSpace) -> tuple[np.ndarray, np.ndarray]:
    """The stationary state covariance for unit white noise on each input (``X`` of
    ``A X Aᵀ - X + B Bᵀ = 0``, :func:`control.dlyap`) and each output's RMS gain
    ``sqrt((C X Cᵀ + D Dᵀ)_ii)``.

    Raises
    ------
    ValueError
        If the loop is not stable (no stationary covariance).
    """
    rho = spectral_radius(loop)
    if not rho < 1.0:
        raise ValueError(f"the linearized loop is unstable (spectral radius {rho:.6g} >= 1): "
                         f"the noise has no stationary RMS")
    A, B, C, D = (np.asarray(m, dtype=float) for m in (loop.A, loop.B, loop.C, loop.D))
    X = ct.dlyap(A, B @ B.T)
    X = 0.5 * (X + X.T)
    cov = C @ X @ C.T + D @ D.T
    return X, np.sqrt(np.maximum(np.diag(cov), 0.0))


def path_matrices(loop: ct.StateSpace, controller: ct.StateSpace) -> dict:
    """The voltage's paths as maps of ``[loop state; noise]``: ``{path: K}``, ``K`` of
    shape (2, nstates + 2), one per block of the controller state (its name), then
    ``"image (direct)"`` and ``"wheels (direct)"``. Their sum is the rows ``[C, D]`` of
    ``u1, u2`` in ``loop``."""
    out_row = {s: i for i, s in enumerate(loop.output_labels)}
    C, D = np.asarray(loop.C), np.asarray(loop.D)
    Cc, Dc = np.asarray(controller.C), np.asarray(controller.D)
    nx, nn = C.shape[1], D.shape[1]
    labels = list(loop.state_labels)
    paths: dict = {}
    for j, name in enumerate(controller.state_labels):
        K = paths.setdefault(_block_of(controller, name), np.zeros((2, nx + nn)))
        K[:, labels.index(f"{controller.name}_{name}")] += Cc[:, j]
    for path, sigs in (("image (direct)", ("x", "y", "Z")),
                       ("wheels (direct)", ("w1", "w2", "tau1", "tau2"))):
        K = np.zeros((2, nx + nn))
        for s in sigs:
            r = out_row[s]
            K += np.outer(Dc[:, controller.input_labels.index(s)], np.concatenate([C[r], D[r]]))
        paths[path] = K
    return paths


def voltage_paths(loop: ct.StateSpace, controller: ct.StateSpace, X: np.ndarray) -> dict:
    """The RMS gain [V/px] of each path of the voltage (:func:`path_matrices`, module
    notes): ``{path: (g_u1, g_u2)}``; ``X`` the state covariance of :func:`rms_gains`
    (the noise at a frame is independent of the state at that frame)."""
    nx = X.shape[0]
    nn = np.asarray(loop.D).shape[1]
    Sigma = np.zeros((nx + nn, nx + nn))
    Sigma[:nx, :nx], Sigma[nx:, nx:] = X, np.eye(nn)
    return {p: tuple(float(v) for v in np.sqrt(np.maximum(np.diag(K @ Sigma @ K.T), 0.0)))
            for p, K in path_matrices(loop, controller).items()}


def _block_of(controller: ct.StateSpace, state: str) -> str:
    core = getattr(controller, "core", None)
    if core is not None:
        for block in core.layout.blocks:
            if state in block.names:
                return block.name
    return state.rstrip("0123456789")


@dataclass(frozen=True)
class NoiseGains:
    """The linear noise path of one controller at one operating point.

    Attributes
    ----------
    controller : str
    rms_gain_e1_px : (float, float)
        RMS of the true image error per px of noise on each axis [px/px], x and y.
    rms_gain_u_V : (float, float)
        RMS of each voltage per px of noise [V/px].
    paths_V : dict
        :func:`voltage_paths` [V/px].
    latency_margin_ms : float
        The largest camera latency the loop stays stable with, not told to the controller
        [ms] (:func:`noise_latency_margin`); inf beyond the scan.
    spectral_radius : float
        Of the closed loop (< 1: stable).
    delta_hat : tuple or None
        The frozen δ̂ [m/s].
    n_states : int
        States of the discrete closed loop.
    """

    controller: str
    rms_gain_e1_px: tuple
    rms_gain_u_V: tuple
    paths_V: dict
    latency_margin_ms: float
    spectral_radius: float
    delta_hat: tuple | None
    n_states: int

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["paths_V"] = {k: list(v) for k, v in self.paths_V.items()}
        return d


def noise_latency_margin(plant, controller, camera, *, max_frames: float = 30.0,
                         tol_frames: float = 1e-3) -> float:
    """The largest camera latency [ms] (whole frames and a fraction, as the loop forms it;
    the controller not told) for which the discrete loop stays stable: a scan, then
    bisection of the first stable-to-unstable step. inf if stable up to ``max_frames``,
    nan if unstable without latency."""
    dt = plant.dt

    def stable(tau):
        return spectral_radius(noise_loop(plant, controller, camera, tau / dt)) < 1.0

    if not stable(0.0):
        return math.nan
    return _first_unstable_delay_ms(stable, max_frames * dt, tol_frames * dt, n_scan=25)


def noise_gains(scenario: Scenario, controller: str, options: ControllerOptions | None = None,
                *, delta_hat=None, latency_frames: float = 0.0, margin: bool = True
                ) -> NoiseGains:
    """The RMS noise gains, their split by path and the latency margin of one controller
    (module notes).

    Parameters
    ----------
    scenario : Scenario
        Its plant, s_d and period; its target and disturbances are not used (a still
        target at s_d).
    controller : str
    options : ControllerOptions, optional
        Default ``scenario.controller_options``.
    delta_hat : array_like (2,), optional
        The frozen δ̂ [m/s] (:func:`sampled_operating_point`).
    latency_frames : float
        The camera's latency in the loop [frames].
    margin : bool
        Compute the latency margin (a few dozen eigenvalue evaluations).
    """
    op = sampled_operating_point(scenario, controller, options, delta_hat=delta_hat)
    ctrl = discrete_controller(op)
    ctrl.core = op.core
    plant, camera = discrete_plant(scenario), camera_block(scenario)
    loop = noise_loop(plant, ctrl, camera, latency_frames)
    X, g = rms_gains(loop)
    lab = list(loop.output_labels)
    pick = lambda *s: tuple(float(g[lab.index(n)]) for n in s)   # noqa: E731
    lm = noise_latency_margin(plant, ctrl, camera) if margin else math.nan
    return NoiseGains(controller, pick("e1_x_px", "e1_y_px"), pick("u1", "u2"),
                      voltage_paths(loop, ctrl, X), lm, spectral_radius(loop),
                      None if op.delta_hat is None else tuple(float(v) for v in op.delta_hat),
                      int(loop.nstates))


def simulated_noise_rms(scenario: Scenario, controller: str,
                        options: ControllerOptions | None = None, *, noise_px: float = 0.05,
                        seeds=range(10), t_from: float = 20.0) -> dict:
    """The RMS the sampled loop measures: ``scenario`` (a still target at s_d) with white
    Gaussian pixel noise of ``noise_px``, one run per seed (the compiled batch engine),
    RMS over every frame at ``t >= t_from`` of every run.

    Returns
    -------
    dict
        ``e1_px`` (x, y) [px], ``u_V`` (u1, u2) [V], ``delta_hat`` (the mean δ̂ over the
        window [m/s], None without a bound estimator), ``lost`` (runs that failed),
        ``runs``, ``saturated`` (the fraction of the window's frames at which a voltage
        is at the limit; 0 without one), ``e1_px_range`` and ``u_V_range`` (the smallest and
        largest RMS of a run, per axis or motor) and ``round_off_chaotic`` (a saturated run
        is: its numbers are ranges, not exact values).
    """
    from ..sim.batch import simulate_batch

    cam = scenario.camera_conditions
    runs = [scenario.replace(camera_conditions=dataclasses.replace(
        cam, noise_px=float(noise_px), seed=int(s))) for s in seeds]
    batch = simulate_batch(runs, controller, options=options, keep="traces")
    ok = batch.status == "ok"
    if not np.any(ok):
        nan2 = ((math.nan, math.nan),) * 2
        return dict(e1_px=(math.nan, math.nan), u_V=(math.nan, math.nan), delta_hat=None,
                    lost=int(ok.size), runs=int(ok.size), saturated=math.nan,
                    e1_px_range=nan2, u_V_range=nan2, round_off_chaotic=True)
    w = batch.t >= t_from
    pitch = scenario.params.camera.pixel_pitch
    e = (batch.states[w][:, ok, 0:2] - np.asarray(scenario.sd)) / pitch
    names = list(batch.output_names)
    u = batch.outputs[w][:, ok][:, :, [names.index("u1"), names.index("u2")]]
    rms = lambda a: tuple(float(v) for v in np.sqrt(np.mean(a ** 2, axis=(0, 1))))  # noqa
    limit = scenario.options_for_run(options).voltage_limit
    saturated = 0.0
    if limit is not None:          # frames at which a voltage sits at the limit
        saturated = float(np.mean(np.max(np.abs(u), axis=2) >= (1.0 - 1e-9) * limit))
    delta = None
    if "delta_hat1" in names:
        d = batch.outputs[w][:, ok][:, :, [names.index("delta_hat1"), names.index("delta_hat2")]]
        delta = tuple(float(v) for v in d.mean(axis=(0, 1)))
    per_run = lambda a: np.sqrt(np.mean(a ** 2, axis=0))      # noqa: E731  (runs, 2)
    span = lambda a: tuple((float(lo), float(hi)) for lo, hi in   # noqa: E731
                           zip(per_run(a).min(axis=0), per_run(a).max(axis=0)))
    return dict(e1_px=rms(e), u_V=rms(u), delta_hat=delta, lost=int((~ok).sum()),
                runs=int(ok.size), saturated=saturated, e1_px_range=span(e), u_V_range=span(u),
                round_off_chaotic=bool(saturated > 0.0))


#: The controllers of the noise-path study, and whether each is told the camera's noise.
NOISE_PATH_CONTROLLERS = (("robust-eso", True), ("kalman-vse", True), ("adaptive-eso", False),
                          ("backstepping", False))
#: The ESO bandwidths ρ1 = ρ2 of the noise-gain sweep [rad/s].
ESO_BANDWIDTHS = (10.0, 22.5, 45.0, 90.0, 180.0)
#: Factors on the camera rule's visual-observer bandwidths (both axes) of the sweep.
VISUAL_BANDWIDTH_FACTORS = (0.25, 0.5, 1.0, 2.0, 4.0)


def noise_scenario(t_final: float = 60.0, voltage_limit: float | None = 12.0) -> Scenario:
    """The operating point of the noise path as a scenario: the ``robot`` scenario's robot,
    motors and 100 Hz camera, a still target at s = s_d = (0, 25) px from the start, no
    disturbances, the voltage limit (None: none), field-of-view check on."""
    from ..params import paper_parameters
    from ..scenario import still_scenario

    return still_scenario(params=paper_parameters(), dt=0.01, sd_px=(0.0, 25.0),
                          s0_px=(0.0, 25.0), t_final=float(t_final), steady_state_from=None,
                          controller_options=ControllerOptions(voltage_limit=voltage_limit))


def _told(scenario, noise_px, told):
    opts = scenario.options_for_run(None)
    return dataclasses.replace(opts, camera_noise_px=float(noise_px)) if told else opts


def noise_path_study(noise_px: float = 0.05, seeds=range(10), t_final: float = 60.0,
                     t_from: float = 20.0, *, sweeps: bool = True) -> dict:
    """The linear noise path of each controller (:func:`noise_gains`) against the sampled
    loop's RMS (:func:`simulated_noise_rms`), at ±12 V and without a limit, and the gains
    against the observer bandwidths.

    Each controller is linearized at the δ̂ its runs settle at (their mean over the window,
    with and without the limit); robust-eso and kalman-vse are told the camera's noise.

    Returns
    -------
    dict
        ``rows``: per controller the :class:`NoiseGains` at the δ̂ of the ±12 V runs
        (``gains``) and of the runs without a limit (``gains_unlimited``), ``sim`` (±12 V),
        ``sim_unlimited`` and ``told``; ``sweeps``: ``{sweep: {"rule": x, "curves": {controller: (x, e1
        gains, u1 gains)}, "title", "rule_label"}}`` (``sweeps=False``: empty).
    """
    from ..laws import camera_rule

    seeds = list(seeds)
    limited, free = noise_scenario(t_final), noise_scenario(t_final, None)
    rows = {}
    for name, told in NOISE_PATH_CONTROLLERS:
        opts = _told(limited, noise_px, told)
        sim = simulated_noise_rms(limited, name, opts, noise_px=noise_px, seeds=seeds,
                                  t_from=t_from)
        sim_free = simulated_noise_rms(free, name, dataclasses.replace(opts, voltage_limit=None),
                                       noise_px=noise_px, seeds=seeds, t_from=t_from)
        gains = noise_gains(limited, name, opts, delta_hat=sim["delta_hat"])
        gains_free = gains
        if sim_free["delta_hat"] != sim["delta_hat"]:
            gains_free = noise_gains(free, name, dataclasses.replace(opts, voltage_limit=None),
                                     delta_hat=sim_free["delta_hat"], margin=False)
        rows[name] = dict(gains=gains, gains_unlimited=gains_free, sim=sim,
                          sim_unlimited=sim_free, told=told)
    out = dict(noise_px=float(noise_px), seeds=len(seeds), t_final=float(t_final),
               t_from=float(t_from), rows=rows, sweeps={})
    if not sweeps:
        return out

    def point(sc, name, opts, delta):
        try:
            g = noise_gains(sc, name, opts, delta_hat=delta, margin=False)
        except ValueError:                      # unstable: no stationary RMS
            return (math.nan, math.nan), math.nan
        return g.rms_gain_e1_px, g.rms_gain_u_V[0]

    rule = camera_rule.visual_bandwidth(noise_px)
    delta = rows["robust-eso"]["sim"]["delta_hat"]
    base = _told(limited, noise_px, True)
    xs, e1s, us = [], [], []
    for f in VISUAL_BANDWIDTH_FACTORS:
        bw = (f * rule[0], f * rule[1])
        opts = dataclasses.replace(base, robust=dataclasses.replace(base.robust,
                                                                    visual_bandwidth=bw))
        e1, u = point(limited, "robust-eso", opts, delta)
        xs.append(bw[0])
        e1s.append(e1)
        us.append(u)
    out["sweeps"]["visual observer bandwidth ρ_x [rad/s] (ρ_y in proportion)"] = dict(
        title="robust-eso's visual observer", rule=rule[0],
        rule_label=f"camera rule at σ = {noise_px:g} px", curves={"robust-eso": (xs, e1s, us)})
    curves = {}
    for name in ("robust-eso", "kalman-vse"):
        e1s, us = [], []
        for rho in ESO_BANDWIDTHS:
            p = limited.params
            sc = limited.replace(params=p.replace(gains=dataclasses.replace(p.gains, rho1=rho,
                                                                            rho2=rho)))
            e1, u = point(sc, name, base, rows[name]["sim"]["delta_hat"])
            e1s.append(e1)
            us.append(u)
        curves[name] = (list(ESO_BANDWIDTHS), e1s, us)
    out["sweeps"]["ESO bandwidth ρ1 = ρ2 [rad/s]"] = dict(
        title="the robot and motor ESOs", rule=limited.params.gains.rho1,
        rule_label=f"default ρ = {limited.params.gains.rho1:g} rad/s", curves=curves)
    return out
