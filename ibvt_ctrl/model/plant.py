"""The whole plant of eqs. 12–14 as one right-hand side (for the fast engines)."""
from __future__ import annotations

import numpy as np

from ..errors import DivergenceError
from ..params import Parameters
from .camera import camera_rhs
from .motor import motor_rhs
from .robot import robot_rhs, wheel_to_body

__all__ = ["plant_rhs"]


def plant_rhs(xp, u, exo, p: Parameters):
    """``d/dt [x, y, w1, w2, tau1, tau2]`` (eqs. 12–14, with η = J̄ϖ of eq. 4).

    Parameters
    ----------
    xp : array_like (..., 6)
        Plant state [m, m, rad/s, rad/s, N·m, N·m].
    u : array_like (..., 2)
        Motor voltages [V].
    exo : array_like (..., 6)
        ``[theta1, theta2, eps1, eps2, d1, d2]`` (:data:`~ibvt_ctrl.scenario.EXOGENOUS_SIGNALS`).
    p : Parameters

    Returns
    -------
    ndarray (..., 6)
    """
    xp = np.asarray(xp, dtype=float)
    exo = np.asarray(exo, dtype=float)
    u = np.asarray(u, dtype=float)
    if not np.isfinite(xp.sum() + u.sum() + exo.sum()):
        raise DivergenceError("plant state or input is not finite",
                              state=np.concatenate([np.ravel(xp), np.ravel(u)]),
                              signal="x, y, w1, w2, tau1, tau2, u1, u2")
    s, w, tau = xp[..., 0:2], xp[..., 2:4], xp[..., 4:6]
    eta = wheel_to_body(w, p.robot)
    return np.concatenate([camera_rhs(s, eta, exo[..., 0:2], p.camera, check=False),
                           robot_rhs(w, tau, exo[..., 2:4], p.robot, check=False),
                           motor_rhs(tau, w, u, exo[..., 4:6], p.motor, check=False)], axis=-1)
