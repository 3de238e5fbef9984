"""Linearization of the closed loop at the tracking equilibrium (boundary-layer variant).

The operating point of a scenario with θ = ε = d = 0 is s = s_d, ϖ = τ = 0, all ESO
states zero, command-filter memories at ϖ_d = τ_d = 0 and u = 0 (:func:`operating_point`
builds it and returns the residual of the right-hand side there, which must be zero).

Two things in the law are not differentiable there and are handled as follows:

* the exact ``sgn`` of eq. 18: the linearization uses the boundary layer
  ``tanh(·/ϵ)`` (``GainParams.sgn_boundary_layer``, default 3e-6 m; ϵ = 0 is refused);
* δ̂ integrates ``|Φᵀe1|`` (eq. 19), which has a kink at e1 = 0 and never decreases: it is
  **frozen** at a stated value (a parameter of the linear model, not a state). The
  default is the bound of θ of the scenario (δ̂ = δ, where the adaptation is heading).

The continuous controller block (``period=None``) is used, with its first-order command
filters (time constant ``GainParams.derivative_filter_tc``) for ϖ̇_d and τ̇_d.

Jacobians come from :func:`control.linearize` (forward differences). The states are
small in SI units (y_d = 7e-4 m) so the step is ``eps = 1e-9`` rather than python-control's
1e-6: at 1e-6 the slowest pole is off by 0.3 %, at 1e-9 the eigenvalues agree with 1e-10 to
about 1e-5 relative (:func:`linearization_accuracy`).
"""
from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from ..blocks.controllers import make_closed_loop
from ..blocks.plant import make_camera, make_motor, make_plant, make_robot
from ..laws.controller import (
    CONTROLLER_INPUTS,
    CONTROLLER_OUTPUTS,
    ControllerCore,
    ControllerOptions,
)
from ..model.camera import depth_of_row
from ..params import Parameters
from ..scenario import Scenario, still_scenario

__all__ = [
    "LINEARIZATION_EPS",
    "frozen_delta_controller",
    "controller_equilibrium",
    "LoopOperatingPoint",
    "operating_point",
    "linearize_closed_loop",
    "solve_operating_point",
    "linearization_accuracy",
    "closed_loop_poles",
    "slowest_pole",
    "lyapunov_rate",
    "linear_blocks",
]

#: Finite-difference step of :func:`control.linearize` for this plant (SI states ~1e-3).
LINEARIZATION_EPS = 1e-9


def frozen_delta_controller(name: str, p: Parameters, delta_hat=(0.0, 0.0),
                            options: ControllerOptions | None = None, *,
                            block_name: str = "controller") -> ct.NonlinearIOSystem:
    """Continuous controller block with δ̂ frozen (a parameter, not a state).

    Parameters
    ----------
    name : {"adaptive-eso", "robust-eso", "backstepping"}
    p : Parameters
        The controller's model and gains. ``p.gains.sgn_boundary_layer`` must be > 0 for
        the controllers with a bound estimator (the exact sgn of eq. 18 has no
        linearization).
    delta_hat : array_like (2,)
        Frozen bound estimate δ̂ [m/s] (eq. 19 switched off). Ignored by "backstepping".
    options : ControllerOptions, optional
        Must be continuous (``period=None``).

    Returns
    -------
    ct.NonlinearIOSystem
        Signals as :func:`~ibvt_ctrl.blocks.controllers.make_controller`; states
        ``core.state_names`` without ``delta_hat1, delta_hat2``.
    """
    options = options or ControllerOptions()
    if options.period is not None:
        raise ValueError(f"options.period = {options.period!r}: the linearization uses the "
                         f"continuous controller (period=None)")
    core = ControllerCore(name, p, options)
    if core.has_bound_estimator and p.gains.sgn_boundary_layer <= 0.0:
        raise ValueError(f"sgn_boundary_layer = {p.gains.sgn_boundary_layer!r} m: the exact "
                         f"sgn of eq. 18 is not differentiable; use a boundary layer > 0")
    frozen = np.asarray(delta_hat, dtype=float)     # the frozen δ̂
    if frozen.shape != (2,) or not np.all(np.isfinite(frozen)) or np.any(frozen < 0):
        raise ValueError(f"delta_hat = {delta_hat!r} must be two finite numbers >= 0 [m/s]")
    n_delta = 2 if core.has_bound_estimator else 0     # the δ̂ states, first in core.state_names
    if n_delta and core.layout.offset("delta_hat") != 0:
        raise ValueError("the frozen-δ̂ controller needs δ̂ first in the state layout "
                         "(laws/layout.STATE_BLOCKS)")
    n_out = len(CONTROLLER_OUTPUTS)

    def full(xr):
        return np.concatenate([frozen, xr]) if n_delta else np.asarray(xr, dtype=float)

    def updfcn(t, xr, meas, params):
        return core.derivative(full(xr), meas)[n_delta:]

    def outfcn(t, xr, meas, params):
        if not core.measurement_is_valid(meas):  # interconnect's all-zero first pass
            return np.zeros(n_out)
        x = full(xr)
        return core.outputs(x, core.evaluate(x, meas))

    sys = ct.nlsys(updfcn, outfcn, name=block_name, states=list(core.state_names[n_delta:]),
                   inputs=list(CONTROLLER_INPUTS), outputs=list(CONTROLLER_OUTPUTS))
    sys.core = core
    sys.delta_hat = frozen
    return sys


@dataclass(frozen=True)
class LoopOperatingPoint:
    """The tracking equilibrium of the closed loop.

    Attributes
    ----------
    loop : ct.InterconnectedSystem
        Plant + frozen-δ̂ controller (inputs θ, ε, d, x_d, y_d).
    states, inputs : ndarray
        Equilibrium state and input vectors of ``loop`` (SI).
    residual : float
        ``max |f(states, inputs)|`` (should be 0: it is an equilibrium).
    delta_hat : ndarray (2,)
        The frozen δ̂ [m/s].
    controller : str
    """

    loop: ct.InterconnectedSystem
    states: np.ndarray
    inputs: np.ndarray
    residual: float
    delta_hat: np.ndarray
    controller: str


def controller_equilibrium(core: ControllerCore, sd) -> np.ndarray:
    """The controller state at the tracking equilibrium s = s_d, ϖ = τ = 0, without the
    frozen δ̂: ESO states and memories zero, robust-eso's ŝ and s_r at s_d, η̂ = 0."""
    sd = np.asarray(sd, dtype=float)
    x = core.layout.join({"s_hat": sd if core.has_visual_observer else None,
                          "s_ref": sd if core.has_reference else None}, ())
    if not core.has_bound_estimator:
        return x
    a = core.layout.offset("delta_hat")         # the frozen δ̂ is not a state here
    return np.delete(x, [a, a + 1])


def _default_delta(scenario: Scenario) -> np.ndarray:
    if scenario.theta is None:
        raise ValueError("a world-frame scenario has no θ bound; pass delta_hat")
    return np.asarray(scenario.theta.bound(), dtype=float)


def operating_point(scenario: Scenario | None = None, controller: str = "adaptive-eso", *,
                    delta_hat=None, options: ControllerOptions | None = None
                    ) -> LoopOperatingPoint:
    """Build the closed loop and its equilibrium s = s_d, ϖ = τ = 0, θ = ε = d = 0, u = 0.

    Parameters
    ----------
    scenario : Scenario, optional
        Supplies the true plant (``params``), the controller's model
        (``controller_params``) and s_d. Default :func:`~ibvt_ctrl.scenario.still_scenario`.
    controller : {"adaptive-eso", "backstepping"}
    delta_hat : array_like (2,), optional
        Frozen δ̂ [m/s]; default the bound of the paper's θ (``scenario.theta.bound()``,
        [0.5, 3.6] m/s), even though the still scenario's θ is zero: that is the value δ̂
        reaches in the paper run.
    options : ControllerOptions, optional (continuous)

    Returns
    -------
    LoopOperatingPoint
    """
    from ..scenario import paper_scenario

    scenario = scenario or still_scenario()
    if delta_hat is None:
        delta_hat = _default_delta(paper_scenario())
    ctrl = frozen_delta_controller(controller, scenario.controller_params, delta_hat, options)
    plant = make_plant(scenario.params, fov_check=False)
    loop = make_closed_loop(plant, ctrl)
    xp0 = np.concatenate([scenario.sd, np.zeros(4)])
    # Controller memories at ϖ_d = τ_d = 0 and ESO states at e2 = e3 = 0 with zero
    # disturbance estimates (robust-eso: ŝ = s_r = s_d).
    x0 = np.concatenate([xp0, controller_equilibrium(ctrl.core, scenario.sd)])
    u0 = np.zeros(loop.ninputs)
    u0[loop.input_labels.index("x_d")] = scenario.sd[0]
    u0[loop.input_labels.index("y_d")] = scenario.sd[1]
    res = float(np.max(np.abs(loop._rhs(0.0, x0, u0))))
    return LoopOperatingPoint(loop, x0, u0, res, np.asarray(delta_hat, float), controller)


def solve_operating_point(op: LoopOperatingPoint, rel: float = 0.05, seed: int = 0) -> dict:
    """Cross-check of the constructed equilibrium with :func:`control.find_operating_point`
    started from a perturbed guess (each state moved by ``rel``·(|x| + 1e-4), seeded), with
    all inputs fixed at ``op.inputs``. scipy's solver is not robust on these badly scaled SI
    states: from some guesses it stops at residuals of 1e-5 to 1e-3, so read ``residual``.

    Returns
    -------
    dict
        ``success``, ``distance`` (max |x_found - op.states|) and ``residual``
        (max |ẋ| at the point found).
    """
    import warnings

    rng = np.random.default_rng(seed)
    guess = op.states + rel * (np.abs(op.states) + 1e-4) * rng.standard_normal(op.states.size)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "number of constraints does not match": all inputs fixed
        res = ct.find_operating_point(op.loop, guess, op.inputs, iu=range(op.loop.ninputs),
                                      return_result=True)
    return {"success": bool(res.result.success),
            "distance": float(np.max(np.abs(res.states - op.states))),
            "residual": float(np.max(np.abs(op.loop._rhs(0.0, res.states, op.inputs))))}


def linearize_closed_loop(op: LoopOperatingPoint, eps: float = LINEARIZATION_EPS,
                          check: float = 1e-12) -> ct.StateSpace:
    """``ct.linearize`` of the closed loop at ``op`` (named signals copied).

    Raises
    ------
    ValueError
        If ``op.residual`` exceeds ``check``: the point is not an equilibrium.
    """
    if not op.residual <= check:
        raise ValueError(f"operating point residual {op.residual:.3g} exceeds {check:g}: "
                         f"not an equilibrium")
    return ct.linearize(op.loop, op.states, op.inputs, eps=eps, copy_names=True)


def linearization_accuracy(op: LoopOperatingPoint, eps=(1e-8, LINEARIZATION_EPS)) -> float:
    """Largest relative change of the sorted closed-loop eigenvalues between two
    finite-difference steps: an estimate of the linearization's numerical accuracy."""
    a, b = (np.sort_complex(np.linalg.eigvals(linearize_closed_loop(op, e).A)) for e in eps)
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-12)))


def closed_loop_poles(op: LoopOperatingPoint, eps: float = LINEARIZATION_EPS) -> np.ndarray:
    """Eigenvalues of the linearized closed loop [1/s], sorted by real part (slowest
    first)."""
    ev = np.linalg.eigvals(linearize_closed_loop(op, eps).A)
    return ev[np.argsort(-ev.real)]


def slowest_pole(poles) -> complex:
    """The pole with the largest real part (the slowest decay if all are stable)."""
    poles = np.asarray(poles)
    return complex(poles[np.argmax(poles.real)])


def lyapunov_rate(gains) -> float:
    """ζ = 2 λmin(Γ), Γ = diag(Γ1, Γ2, Γ3) (eq. 46) [1/s]: V decays at ζ, so the errors
    (√V) decay at ζ/2 = λmin(Γ)."""
    lam = min(float(np.linalg.eigvalsh(gains.matrix(n)).min())
              for n in ("Gamma1", "Gamma2", "Gamma3"))
    return 2.0 * lam


def linear_blocks(scenario: Scenario | None = None, controller: str = "adaptive-eso", *,
                  delta_hat=None, options: ControllerOptions | None = None,
                  eps: float = LINEARIZATION_EPS) -> dict:
    """The camera, robot, motor and controller blocks linearized separately at the
    operating point of :func:`operating_point`, as named ``ct.StateSpace`` systems.

    Connecting them by name gives back the linearized closed loop; cutting a signal
    gives a loop transfer (:mod:`ibvt_ctrl.analysis.margins`).

    Returns
    -------
    dict
        ``{"camera", "robot", "motor", "controller"}`` -> ``ct.StateSpace`` with the
        signal names of docs/design.md §5, and ``"residual"`` -> float (largest state
        derivative of any block at its operating point).
    """
    from ..scenario import paper_scenario

    scenario = scenario or still_scenario()
    if delta_hat is None:
        delta_hat = _default_delta(paper_scenario())
    p = scenario.params
    cam, rob, mot = make_camera(p.camera, fov_check=False), make_robot(p.robot), make_motor(p.motor)
    ctrl = frozen_delta_controller(controller, scenario.controller_params, delta_hat, options)
    sd = scenario.sd
    meas0 = np.concatenate([sd, [depth_of_row(sd[1], p.camera.focal_length, p.camera.height)],
                            np.zeros(4), sd])
    points = {"camera": (cam, sd, np.zeros(4)), "robot": (rob, np.zeros(2), np.zeros(4)),
              "motor": (mot, np.zeros(2), np.zeros(6)),
              "controller": (ctrl, controller_equilibrium(ctrl.core, sd), meas0)}
    out = {}
    res = 0.0
    for key, (sys, x0, u0) in points.items():
        res = max(res, float(np.max(np.abs(sys._rhs(0.0, x0, u0)))))
        lin = ct.linearize(sys, x0, u0, eps=eps)
        out[key] = ct.ss(lin.A, lin.B, lin.C, lin.D, name=key,
                         inputs=list(sys.input_labels), outputs=list(sys.output_labels),
                         states=list(sys.state_labels))
    out["residual"] = res
    return out
