"""Helpers shared by the block factories."""
from __future__ import annotations

import functools

from ..errors import SimulationError

__all__ = ["with_time"]


def with_time(fn):
    """Wrap a block function ``fn(t, x, u, params)`` so that a :class:`SimulationError`
    raised by the model equations carries the time and the block's state."""

    @functools.wraps(fn)
    def wrapped(t, x, u, params):
        try:
            return fn(t, x, u, params)
        except SimulationError as exc:
            if exc.t is not None:
                raise
            raise type(exc)(exc.condition, t=t, state=x, signal=exc.signal) from None

    return wrapped
