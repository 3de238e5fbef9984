"""Stand-alone estimator blocks in plant coordinates (DESIGN.md §4).

They estimate the same disturbances as the ESOs inside ``make_controller("adaptive-eso")``
(which run in the paper's error coordinates, eqs. 25 and 34), from plant signals only, so a
user can wire them to any plant or controller by signal name.
"""
from __future__ import annotations

import control as ct
import numpy as np

from ..laws.eso import motor_eso_rhs, robot_eso_rhs
from ..params import MotorParams, RobotParams

__all__ = ["make_robot_eso", "make_motor_eso"]


def make_robot_eso(robot: RobotParams, rho: float, *, name: str = "robot_eso") -> ct.NonlinearIOSystem:
    """ESO of ε in ϖ̇ = -M̄⁻¹C̄ϖ + M̄⁻¹τ + ε (eq. 13), pole ``rho`` [rad/s] (double).

    States ``w_hat1, w_hat2, eps_hat1, eps_hat2``; inputs ``w1, w2, tau1, tau2``;
    outputs ``eps_hat1, eps_hat2`` [rad/s²].
    """

    def updfcn(t, z, u, params):
        w1, w2, tau1, tau2 = u
        a, b = robot_eso_rhs(z[0:2], z[2:4], np.array([w1, w2]), np.array([tau1, tau2]),
                             robot, rho)
        return np.concatenate([a, b])

    def outfcn(t, z, u, params):
        return np.asarray(z[2:4], dtype=float)

    return ct.nlsys(updfcn, outfcn, name=name,
                    states=["w_hat1", "w_hat2", "eps_hat1", "eps_hat2"],
                    inputs=["w1", "w2", "tau1", "tau2"], outputs=["eps_hat1", "eps_hat2"])


def make_motor_eso(motor: MotorParams, rho: float, *, name: str = "motor_eso") -> ct.NonlinearIOSystem:
    """ESO of d in τ̇ = -Rτ - K1ϖ + K2u + d (eq. 14), pole ``rho`` [rad/s] (double).

    States ``tau_hat1, tau_hat2, d_hat1, d_hat2``; inputs ``tau1, tau2, w1, w2, u1, u2``;
    outputs ``d_hat1, d_hat2`` [N·m/s].
    """

    def updfcn(t, z, u, params):
        tau1, tau2, w1, w2, u1, u2 = u
        a, b = motor_eso_rhs(z[0:2], z[2:4], np.array([tau1, tau2]), np.array([w1, w2]),
                             np.array([u1, u2]), motor, rho)
        return np.concatenate([a, b])

    def outfcn(t, z, u, params):
        return np.asarray(z[2:4], dtype=float)

    return ct.nlsys(updfcn, outfcn, name=name,
                    states=["tau_hat1", "tau_hat2", "d_hat1", "d_hat2"],
                    inputs=["tau1", "tau2", "w1", "w2", "u1", "u2"],
                    outputs=["d_hat1", "d_hat2"])
