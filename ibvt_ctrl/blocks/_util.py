"""Helpers shared by the block factories."""
from __future__ import annotations

import functools

import numpy as np

from ..errors import SimulationError

__all__ = ["with_time", "last_output"]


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


def last_output(fn=None, *, inputs: bool = True):
    """Wrap a block's output function ``fn(t, x, u, params)``, which must not depend on
    ``t`` or ``params``, with a one-entry cache keyed by the state (and, ``inputs``, the
    input) bytes.

    python-control resolves an interconnection's signals by sweeping over its blocks until
    the inputs stop changing (three sweeps per right-hand side for the closed loop), so
    each output function is called three times at the same state; the second and third
    calls are this cache's. Returns a copy of the cached output, so that a caller that
    writes into it changes nothing here. An exception is raised again on every call (it
    is not cached).
    """
    if fn is None:
        return functools.partial(last_output, inputs=inputs)
    memo = {}

    @functools.wraps(fn)
    def cached(t, x, u, params):
        key = (np.asarray(x, dtype=float).tobytes(),
               np.asarray(u, dtype=float).tobytes() if inputs else None)
        if memo.get("key") != key:
            memo.clear()
            memo["value"] = np.array(fn(t, x, u, params), dtype=float)
            memo["key"] = key
        return memo["value"].copy()

    return cached
