"""Controller blocks and closed loops (python-control ``nlsys``, ``docs/design.md`` §5.2)."""
from __future__ import annotations

import control as ct
import numpy as np

from ..laws.controller import CONTROLLER_INPUTS, ControllerCore, ControllerOptions
from ..params import Parameters
from ._util import last_output

__all__ = ["make_controller", "make_closed_loop", "flat_closed_loop", "CLOSED_LOOP_INPUTS"]

CLOSED_LOOP_INPUTS = ("theta1", "theta2", "eps1", "eps2", "d1", "d2", "x_d", "y_d")


def make_controller(name: str, p: Parameters, options: ControllerOptions | None = None, *,
                    delta_bound=None, block_name: str = "controller") -> ct.NonlinearIOSystem:
    """A controller as a python-control block.

    Parameters
    ----------
    name : {"adaptive-eso", "backstepping", "kalman-vse"}
        See :mod:`ibvt_ctrl.laws.controller` (``"kalman-vse"`` is sampled only).
    p : Parameters
        The controller's model of the plant and its gains.
    options : ControllerOptions, optional
        ``period=None`` (default) gives a continuous-time block; a period gives a
        discrete-time block with ``dt = period``.
    delta_bound : array_like (2,), optional
        True bound δ of θ, only for the diagnostic output ``V`` (eq. 42).
    block_name : str

    Returns
    -------
    ct.NonlinearIOSystem
        Inputs ``x, y, Z, w1, w2, tau1, tau2, x_d, y_d``; outputs ``u1, u2`` and the
        diagnostics ``e1_x_px, e1_y_px, e2_*, e3_*, delta_hat*, eps_hat*, d_hat*, V,
        u_cmd*``; states ``core.state_names``. The block carries its
        :class:`~ibvt_ctrl.laws.controller.ControllerCore` as ``.core``.

    Notes
    -----
    python-control's ``interconnect`` first evaluates every block's output with the
    internal inputs at zero; for a measurement with ``y <= 0`` the output function
    therefore returns zeros instead of raising. The plant's camera block is the one that
    raises for such a state.
    """
    core = ControllerCore(name, p, options, delta_bound=delta_bound)
    n_out = len(core.output_names)

    if core.sampled:
        # One frame of the sampled controller is one call of the step kernel (the loop's
        # own): its outputs and next state, cached for the update function.
        cache = {}

        def frame(xc, meas):
            key = (np.asarray(xc, dtype=float).tobytes(), np.asarray(meas, dtype=float).tobytes())
            if cache.get("key") != key:
                cache["key"], cache["value"] = key, core.step(xc, meas)
            return cache["value"]

        @last_output
        def outfcn(t, xc, meas, params):
            if not core.measurement_is_valid(meas):
                return np.zeros(n_out)
            return frame(xc, meas)[0]

        def updfcn(t, xc, meas, params):
            return frame(xc, meas)[1]
        dt = core.options.period
    else:
        @last_output
        def outfcn(t, xc, meas, params):
            if not core.measurement_is_valid(meas):
                return np.zeros(n_out)
            return core.outputs(xc, core.evaluate_cached(xc, meas))

        def updfcn(t, xc, meas, params):
            return core.derivative(xc, meas, core.evaluate_cached(xc, meas))
        dt = 0

    sys = ct.nlsys(updfcn, outfcn, name=block_name, states=list(core.state_names),
                   inputs=list(CONTROLLER_INPUTS), outputs=list(core.output_names), dt=dt)
    sys.core = core
    return sys


def make_closed_loop(plant: ct.InputOutputSystem, ctrl: ct.InputOutputSystem, *,
                     name: str = "closed_loop") -> ct.InterconnectedSystem:
    """Plant and controller connected by signal name (``check_unused=True``).

    Inputs: those of ``theta1, theta2, eps1, eps2, d1, d2, x_d, y_d`` that the blocks take
    (a world plant supplies θ itself); outputs the plant's, then the controller's. Swapping the controller is one argument; any block with the controller
    signal names fits.
    """
    inputs = [n for n in CLOSED_LOOP_INPUTS
              if n in plant.input_labels or n in ctrl.input_labels]
    outputs = list(plant.output_labels) + [n for n in ctrl.output_labels
                                           if n not in plant.output_labels]
    return ct.interconnect([plant, ctrl], name=name, inplist=inputs, inputs=inputs,
                           outlist=outputs, outputs=outputs, check_unused=True)


def _leaf_blocks(sys: ct.InputOutputSystem) -> list:
    if isinstance(sys, ct.InterconnectedSystem):
        return [b for sub in sys.syslist for b in _leaf_blocks(sub)]
    return [sys]


def flat_closed_loop(plant: ct.InputOutputSystem, ctrl: ct.InputOutputSystem, *,
                     name: str = "closed_loop") -> ct.InterconnectedSystem:
    """:func:`make_closed_loop` with the plant's own blocks connected to the controller
    directly: the same signals, states (names and order), inputs and outputs, on one level.

    python-control resolves an interconnection's static signals by a fixed-point sweep
    over its subsystems, and a nested interconnection repeats that sweep inside every call
    of the outer one. One level costs about half the block calls per right-hand side
    (docs/performance.md); the simulation engine uses this form, the analyses and users
    the nested one, whose plant stays a block of its own.
    """
    nested = make_closed_loop(plant, ctrl, name=name)
    blocks = _leaf_blocks(plant) + [ctrl]
    return ct.interconnect(blocks, name=name, inplist=list(nested.input_labels),
                           inputs=list(nested.input_labels), outlist=list(nested.output_labels),
                           outputs=list(nested.output_labels), states=list(nested.state_labels),
                           check_unused=True)
