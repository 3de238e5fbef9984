"""World-frame geometry: robot pose in the plane, a moving target, pinhole projection.

This is the ground truth that the image-space model (eq. 3) is derived from. The motion
plane has world coordinates ``(p_x, p_z)`` [m]; the robot heading ψ [rad] turns about the
downward y axis, so ψ̇ = ω and ψ > 0 is a right turn (docs/design.md §1.2). At ψ = 0 the camera's
z axis is the world z axis and its x axis the world x axis:

    z_c = (sin ψ, cos ψ),   x_c = (cos ψ, -sin ψ)

A target at world position q has camera coordinates ``X = (q - p)·x_c``, ``Z = (q - p)·z_c``
and ``Y = h``; its image is ``x = λX/Z``, ``y = λh/Z`` (eq. 1). Its velocity in the camera
frame is ``θ = [q̇·z_c, q̇·x_c] = [ν_t cosφ, ν_t sinφ]`` (eq. 2).
"""
from __future__ import annotations

import numpy as np

from ..errors import TargetLostError
from ..kernels import kernel, stack
from ..params import CameraParams

__all__ = [
    "camera_axes",
    "world_to_camera",
    "camera_to_world",
    "project",
    "target_velocity_in_camera",
    "pose_rhs",
    "target_velocity_components",
    "pose_rates",
]


@kernel
def target_velocity_components(q_dot_x, q_dot_z, psi):
    """``θ = [q̇·z_c, q̇·x_c]`` (eq. 2) in components (a kernel), with
    ``z_c = (sin ψ, cos ψ)`` and ``x_c = (cos ψ, -sin ψ)``."""
    c = np.cos(psi)
    s = np.sin(psi)
    return q_dot_x * s + q_dot_z * c, q_dot_x * c + q_dot_z * (-s)


@kernel
def pose_rates(psi, v, omega):
    """``[ṗ_x, ṗ_z, ψ̇] = [ν sinψ, ν cosψ, ω]`` (no slip) in components (a kernel)."""
    return v * np.sin(psi), v * np.cos(psi), omega


def camera_axes(psi):
    """Camera x and z axes in world coordinates; each of shape ``np.shape(psi) + (2,)``."""
    psi = np.asarray(psi, dtype=float)
    c, s = np.cos(psi), np.sin(psi)
    return np.stack([c, -s], -1), np.stack([s, c], -1)


def world_to_camera(p, psi, q):
    """Target coordinates ``(X, Z)`` [m] in the camera frame.

    Parameters
    ----------
    p : array_like, shape (..., 2)
        Robot (optical centre) position in the world [m].
    psi : array_like, shape (...)
        Robot heading [rad].
    q : array_like, shape (..., 2)
        Target position in the world [m].

    Returns
    -------
    ndarray, shape (..., 2)
        ``[X, Z]``.
    """
    x_c, z_c = camera_axes(psi)
    rel = np.asarray(q, dtype=float) - np.asarray(p, dtype=float)
    return np.stack([np.sum(rel * x_c, -1), np.sum(rel * z_c, -1)], -1)


def camera_to_world(XZ, p, psi):
    """World position of a point with camera coordinates ``(X, Z)`` (inverse of
    :func:`world_to_camera`)."""
    x_c, z_c = camera_axes(psi)
    XZ = np.asarray(XZ, dtype=float)
    return np.asarray(p, dtype=float) + XZ[..., :1] * x_c + XZ[..., 1:] * z_c


def project(XZ, camera: CameraParams):
    """Pinhole projection (eq. 1) of ``(X, Y=h, Z)`` onto the image: ``s = [λX/Z, λh/Z]``.

    Raises
    ------
    TargetLostError
        ``Z <= 0``: the target is at or behind the camera's image plane.
    """
    XZ = np.asarray(XZ, dtype=float)
    Z = XZ[..., 1]
    if np.any(Z <= 0.0):
        raise TargetLostError(f"Z <= 0 (target behind the camera); min Z = {np.min(Z):.6g} m",
                              state=XZ, signal="Z")
    lam = camera.focal_length
    return np.stack([lam * XZ[..., 0] / Z, lam * camera.height / Z], -1)


def target_velocity_in_camera(q_dot, psi):
    """``θ = [q̇·z_c, q̇·x_c]`` [m/s]: the target's world velocity in camera axes (eq. 2)."""
    q_dot = np.asarray(q_dot, dtype=float)
    return stack(*target_velocity_components(q_dot[..., 0], q_dot[..., 1],
                                             np.asarray(psi, dtype=float)))


def pose_rhs(psi, eta):
    """Robot pose rates ``[ṗ_x, ṗ_z, ψ̇] = [ν sinψ, ν cosψ, ω]`` (no slip)."""
    eta = np.asarray(eta, dtype=float)
    return stack(*pose_rates(np.asarray(psi, dtype=float), eta[..., 0], eta[..., 1]))
