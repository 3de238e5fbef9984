"""Classical fourth-order Runge–Kutta, the plant integrator of the sampled-data engines.

Kernels (:mod:`ibvt_ctrl.kernels`), elementwise: the numpy loops of the sampled and batch
engines call them on whole state arrays, the compiled loop (:mod:`.compiled`) on each
component. One step of ``ẋ = f(x)`` with the input held:

    k1 = f(x),  k2 = f(x + h/2 k1),  k3 = f(x + h/2 k2),  k4 = f(x + h k3),
    x⁺ = x + h/6 (k1 + 2 k2 + 2 k3 + k4)
"""
from __future__ import annotations

from ..kernels import kernel

__all__ = ["rk4_stage_point", "rk4_update"]


@kernel
def rk4_stage_point(x, k, a):
    """The point ``x + a k`` a stage is evaluated at (``a`` = h/2 or h)."""
    return x + a * k


@kernel
def rk4_update(x, k1, k2, k3, k4, h):
    """``x + h/6 (k1 + 2 k2 + 2 k3 + k4)``."""
    return x + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
