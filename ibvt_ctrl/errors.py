"""Project exceptions.

Every failure a user can cause or a simulation can run into has its own exception,
so that a caller can tell *which* condition happened, at what time and in which state,
instead of receiving NaN.
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "IbvtError",
    "SimulationError",
    "TargetLostError",
    "SingularInteractionError",
    "DivergenceError",
]


class IbvtError(Exception):
    """Base class of every ibvt-ctrl exception."""


def _fmt_state(state) -> str:
    if state is None:
        return ""
    arr = np.asarray(state, dtype=float)
    return np.array2string(arr, precision=6, separator=", ", max_line_width=200)


class SimulationError(IbvtError):
    """A simulation met a condition under which the model is no longer valid.

    Parameters
    ----------
    condition : str
        Which condition was violated, in words (e.g. ``"y <= 0 (target at or above
        the horizon)"``).
    t : float or None
        Simulation time [s] at which it was detected, if known.
    state : array_like or None
        State vector at that time, if known.
    signal : str or None
        Name of the signal that violated the condition.
    """

    def __init__(self, condition: str, t: float | None = None, state=None,
                 signal: str | None = None):
        self.condition = condition
        self.t = None if t is None else float(t)
        self.state = None if state is None else np.array(state, dtype=float)
        self.signal = signal
        parts = [condition]
        if signal is not None:
            parts.append(f"signal {signal!r}")
        if self.t is not None:
            parts.append(f"at t = {self.t:.6g} s")
        if self.state is not None:
            parts.append(f"state = {_fmt_state(self.state)}")
        super().__init__("; ".join(parts))


class TargetLostError(SimulationError):
    """The target left the camera's image (outside the sensor or behind the camera)."""


class SingularInteractionError(SimulationError):
    """The interaction matrix J = T J̄ is singular (y = 0: target on the horizon)."""


class DivergenceError(SimulationError):
    """A state or signal became non-finite or exceeded a divergence limit."""
