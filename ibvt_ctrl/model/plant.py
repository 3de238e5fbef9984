"""The whole plant of eqs. 12–14 as one right-hand side (for the fast engines).

:func:`plant_derivative` is the kernel (:mod:`ibvt_ctrl.kernels`) that the numpy
:func:`plant_rhs`, the sampled and batch engines and their compiled versions all run; its
parameters are the flat vector :func:`plant_vector` (layout :data:`PLANT_VECTOR`).
"""
from __future__ import annotations

import numpy as np

from ..errors import DivergenceError
from ..kernels import components, kernel, layout_offsets, stack
from ..params import Parameters
from .camera import check_image_point, depth_of_row, image_velocity
from .motor import torque_rate
from .robot import body_velocity, wheel_acceleration
from .world import pose_rates, target_velocity_components

__all__ = ["PLANT_VECTOR", "PLANT_VECTOR_SIZE", "PLANT_LAM", "PLANT_H", "PLANT_J_BAR",
           "PLANT_C", "PLANT_B", "PLANT_R", "PLANT_K1", "PLANT_K2", "plant_vector",
           "plant_derivative", "world_plant_derivative", "plant_rhs"]

#: Layout of :func:`plant_vector`: ``(name, size)`` of each entry, in order. λ, h [m];
#: J̄ (eq. 5) row-major; the Coriolis coefficient c; B = M̄⁻¹ (eq. 8) row-major; the motor
#: diagonals R [1/s], K1 [N·m·s/rad per s], K2 [N·m/(V·s)] (left, right).
PLANT_VECTOR = (("lam", 1), ("h", 1), ("J_bar", 4), ("c", 1), ("B", 4), ("R", 2), ("K1", 2),
                ("K2", 2))


_OFFSETS, PLANT_VECTOR_SIZE = layout_offsets(PLANT_VECTOR)
# Offsets of the entries of PLANT_VECTOR in the plant vector. Module-level ints, so that
# the compiled kernels have them frozen into their machine code (ibvt_ctrl.kernels).
PLANT_LAM = _OFFSETS["lam"]
PLANT_H = _OFFSETS["h"]
PLANT_J_BAR = _OFFSETS["J_bar"]
PLANT_C = _OFFSETS["c"]
PLANT_B = _OFFSETS["B"]
PLANT_R = _OFFSETS["R"]
PLANT_K1 = _OFFSETS["K1"]
PLANT_K2 = _OFFSETS["K2"]

_VECTOR_KEY = "_ibvt_plant_vector"


def plant_vector(p) -> np.ndarray:
    """The plant parameters of ``p`` as the flat vector of :data:`PLANT_VECTOR`.

    Parameters
    ----------
    p : Parameters
        (or the per-run stacks of the batch engine: then the result is
        ``(PLANT_VECTOR_SIZE, N)``).

    Returns
    -------
    ndarray, shape (PLANT_VECTOR_SIZE,) or (PLANT_VECTOR_SIZE, N)
        Read-only; cached on ``p``.
    """
    cached = getattr(p, "__dict__", {}).get(_VECTOR_KEY)
    if cached is not None:
        return cached
    cam, rob, mot = p.camera, p.robot, p.motor
    J = np.asarray(rob.J_bar_matrix, dtype=float)
    B = np.asarray(rob.B_matrix, dtype=float)
    R, K1, K2 = (np.asarray(a, dtype=float) for a in mot.diagonals)
    entries = {"lam": (cam.focal_length,), "h": (cam.height,),
               "J_bar": (J[..., 0, 0], J[..., 0, 1], J[..., 1, 0], J[..., 1, 1]),
               "c": (rob.coriolis_coeff,),
               "B": (B[..., 0, 0], B[..., 0, 1], B[..., 1, 0], B[..., 1, 1]),
               "R": (R[..., 0], R[..., 1]), "K1": (K1[..., 0], K1[..., 1]),
               "K2": (K2[..., 0], K2[..., 1])}
    parts = []
    for name, size in PLANT_VECTOR:
        assert len(entries[name]) == size, name
        parts.extend(entries[name])
    vec = np.stack(np.broadcast_arrays(*[np.asarray(a, dtype=float) for a in parts]))
    vec.setflags(write=False)
    if hasattr(p, "__dict__"):
        p.__dict__[_VECTOR_KEY] = vec   # frozen dataclasses too: like functools.cached_property
    return vec


@kernel
def _J_bar(prm):
    """J̄ (eq. 5) row-major, from the plant vector ``prm`` (a kernel)."""
    return (prm[PLANT_J_BAR], prm[PLANT_J_BAR + 1], prm[PLANT_J_BAR + 2],
            prm[PLANT_J_BAR + 3])


@kernel
def _B(prm):
    """B = M̄⁻¹ (eq. 8) row-major, from the plant vector ``prm`` (a kernel)."""
    return prm[PLANT_B], prm[PLANT_B + 1], prm[PLANT_B + 2], prm[PLANT_B + 3]


@kernel
def plant_derivative(xp, u, exo, prm):
    """``d/dt [x, y, ϖ1, ϖ2, τ1, τ2]`` (eqs. 12–14 with η = J̄ϖ, eq. 4) in components
    (a kernel; component-first arguments, :mod:`ibvt_ctrl.kernels`).

    Parameters
    ----------
    xp : sequence of 6 components
        Plant state [m, m, rad/s, rad/s, N·m, N·m].
    u : sequence of 2 components
        Motor voltages [V].
    exo : sequence of 6 components
        ``[θ1, θ2, ε1, ε2, d1, d2]`` [m/s, rad/s², N·m/s].
    prm : sequence of PLANT_VECTOR_SIZE components
        :func:`plant_vector` (layout :data:`PLANT_VECTOR`).

    Returns
    -------
    tuple of 6 components
    """
    lam = prm[PLANT_LAM]
    Z = depth_of_row(xp[1], lam, prm[PLANT_H])
    v, omega = body_velocity(xp[2], xp[3], _J_bar(prm))
    x_dot, y_dot = image_velocity(xp[0], xp[1], Z, lam, v, omega, exo[0], exo[1])
    w1_dot, w2_dot = wheel_acceleration(xp[2], xp[3], xp[4], xp[5], exo[2], exo[3],
                                        prm[PLANT_C], _B(prm))
    tau1_dot = torque_rate(xp[4], xp[2], u[0], exo[4], prm[PLANT_R], prm[PLANT_K1],
                           prm[PLANT_K2])
    tau2_dot = torque_rate(xp[5], xp[3], u[1], exo[5], prm[PLANT_R + 1], prm[PLANT_K1 + 1],
                           prm[PLANT_K2 + 1])
    return x_dot, y_dot, w1_dot, w2_dot, tau1_dot, tau2_dot


@kernel
def world_plant_derivative(x, u, exo, q_dot, prm):
    """``d/dt [plant state, p_x, p_z, ψ]`` of a world-frame scenario (a kernel): θ from
    the target's world velocity ``q_dot`` seen along the heading ψ = ``x[8]`` (eq. 2),
    then eqs. 12–14 (``exo[0:2]`` is ignored) and the pose kinematics.

    Returns
    -------
    tuple of 9 components
    """
    theta1, theta2 = target_velocity_components(q_dot[0], q_dot[1], x[8])
    d = plant_derivative(x, u, (theta1, theta2, exo[2], exo[3], exo[4], exo[5]), prm)
    v, omega = body_velocity(x[2], x[3], _J_bar(prm))
    px_dot, pz_dot, psi_dot = pose_rates(x[8], v, omega)
    return d[0], d[1], d[2], d[3], d[4], d[5], px_dot, pz_dot, psi_dot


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

    Raises
    ------
    DivergenceError
        A state or input is not finite.
    SingularInteractionError
        ``y <= 0`` (the depth ``Z = λh/y`` is not positive).
    """
    xp = np.asarray(xp, dtype=float)
    exo = np.asarray(exo, dtype=float)
    u = np.asarray(u, dtype=float)
    if not np.isfinite(xp.sum() + u.sum() + exo.sum()):
        raise DivergenceError("plant state or input is not finite",
                              state=np.concatenate([np.ravel(xp), np.ravel(u)]),
                              signal="x, y, w1, w2, tau1, tau2, u1, u2")
    check_image_point(xp[..., 0:2], p.camera)
    return stack(*plant_derivative(components(xp), components(u), components(exo),
                                   plant_vector(p)))
