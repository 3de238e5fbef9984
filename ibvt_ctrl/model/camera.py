"""Camera–target visual interaction model (eqs. 1–3, 7, 12).

Pure numpy functions. Every array argument may carry leading batch axes: ``s`` has shape
``(..., 2)`` and the matrices returned have shape ``(..., 2, 2)``.

Coordinates (docs/design.md §1): x right, y down, z along the optical axis; image coordinates
``s = [x, y]`` in metres on the sensor; the target point lies a constant height ``h`` below
the optical centre, so ``Y = h`` and ``Z = λ h / y``.

The matrices are eq. 3 with its two misprints corrected (docs/model.md, "Misprints
corrected"):

    Φ = [[-x/Z, λ/Z], [-y/Z, 0]]
    T = [[ x/Z, -(λ² + x²)/λ], [ y/Z, -x y/λ]],      det T = λ y / Z
"""
from __future__ import annotations

import numpy as np

from ..errors import DivergenceError, SingularInteractionError, TargetLostError
from ..kernels import kernel, stack

# depth_of_row (Z = λh/y) is defined with the parameters, below this layer, so that
# CameraParams.depth needs no import of the model (docs/layers.md); re-exported here.
from ..params import CameraParams, RobotParams, depth_of_row

__all__ = [
    "check_image_point",
    "depth",
    "interaction_matrices",
    "image_jacobian",
    "camera_rhs",
    "in_field_of_view",
    "interaction_entries",
    "jacobian_entries",
    "image_velocity",
    "depth_of_row",
]


@kernel
def interaction_entries(x, y, Z, lam):
    """Entries of Φ and T (eq. 3, corrected as in docs/model.md) at the image point
    ``(x, y)`` [m] of depth ``Z`` [m], focal length ``lam`` [m] (a kernel).

    Returns
    -------
    tuple
        ``(Φ11, Φ12, Φ21, T11, T12, T21, T22)``; ``Φ22 = 0``.
    """
    x_Z = x / Z
    y_Z = y / Z
    return (-x_Z, lam / Z, -y_Z, x_Z, -(lam * lam + x * x) / lam, y_Z, -x * y / lam)


@kernel
def jacobian_entries(x, y, Z, lam, J_bar):
    """Entries of Φ and of J = T J̄ (eqs. 3, 7) at the image point ``(x, y)`` [m] of depth
    ``Z`` [m] (a kernel); ``J_bar`` row-major.

    Returns
    -------
    tuple
        ``(Φ11, Φ12, Φ21, J11, J12, J21, J22)``; ``Φ22 = 0``.
    """
    p11, p12, p21, t11, t12, t21, t22 = interaction_entries(x, y, Z, lam)
    return (p11, p12, p21, t11 * J_bar[0] + t12 * J_bar[2], t11 * J_bar[1] + t12 * J_bar[3],
            t21 * J_bar[0] + t22 * J_bar[2], t21 * J_bar[1] + t22 * J_bar[3])


@kernel
def image_velocity(x, y, Z, lam, v, omega, theta1, theta2):
    """``ṡ = Φθ + Tη`` (eq. 3) [m/s] in components (a kernel): η = (v, ω), θ = (θ1, θ2).

    Returns
    -------
    tuple
        ``(ẋ, ẏ)``.
    """
    p11, p12, p21, t11, t12, t21, t22 = interaction_entries(x, y, Z, lam)
    return (p11 * theta1 + p12 * theta2 + t11 * v + t12 * omega,
            p21 * theta1 + t21 * v + t22 * omega)


def check_image_point(s, camera: CameraParams, fov: bool = False) -> None:
    """Raise if the image point ``s`` [m] is not one the model can use.

    Parameters
    ----------
    s : array_like, shape (..., 2)
        Image coordinates [m].
    camera : CameraParams
    fov : bool
        Also require the point to lie inside the image (|x|, |y| <= half extent).

    Raises
    ------
    DivergenceError
        ``s`` is not finite.
    SingularInteractionError
        ``y <= 0``: the target is at or above the horizon, ``Z = λh/y`` is not positive
        and J = T J̄ is singular.
    TargetLostError
        ``fov`` is true and the point is outside the image.
    """
    s = np.asarray(s, dtype=float)
    if not np.isfinite(s.sum()):  # one reduction: NaN and inf propagate into the sum
        raise DivergenceError("image point s is not finite", state=s, signal="x, y")
    y = s[..., 1]
    if np.min(y) <= 0.0:
        raise SingularInteractionError(
            f"y <= 0 (target at or above the horizon, Z = λh/y undefined and J singular); "
            f"min y = {np.min(y):.6g} m", state=s, signal="y")
    if fov and not np.all(in_field_of_view(s, camera)):
        half = camera.half_extent / camera.pixel_pitch
        px = camera.to_px(s)
        raise TargetLostError(
            f"target outside the {camera.resolution[0]}×{camera.resolution[1]} image "
            f"(|x| <= {half[0]:g} px, |y| <= {half[1]:g} px); s = "
            f"{np.array2string(np.atleast_2d(px)[0], precision=2)} px",
            state=s, signal="x, y")


def in_field_of_view(s, camera: CameraParams):
    """True where the image point ``s`` [m] lies inside the image (boundary included)."""
    s = np.asarray(s, dtype=float)
    return np.all(np.abs(s) <= camera.half_extent, axis=-1)


def depth(s, camera: CameraParams):
    """Depth ``Z = λ h / y`` [m] of the target point (docs/design.md §1.3); shape ``(...)``."""
    return depth_of_row(np.asarray(s, dtype=float)[..., 1], camera.focal_length, camera.height)


def interaction_matrices(s, camera: CameraParams, Z=None):
    """Φ and T of eq. 3 (corrected, docs/model.md) at image point ``s`` [m].

    Parameters
    ----------
    s : array_like, shape (..., 2)
    camera : CameraParams
    Z : array_like, shape (...), optional
        Depth [m] measured by the camera; default ``λh/y`` (docs/design.md §1.3).

    Returns
    -------
    Phi : ndarray, shape (..., 2, 2)
        Target-motion matrix, ``ṡ = Φθ + Tη`` (dimensionless).
    T : ndarray, shape (..., 2, 2)
        Interaction matrix; columns in m/s per (m/s) and m/s per (rad/s).
    """
    s = np.asarray(s, dtype=float)
    check_image_point(s, camera)
    lam = camera.focal_length
    x, y = s[..., 0], s[..., 1]
    Z = depth_of_row(y, lam, camera.height) if Z is None else np.asarray(Z, dtype=float)
    p11, p12, p21, t11, t12, t21, t22 = interaction_entries(x, y, Z, lam)
    Phi = stack(p11, p12, p21, 0.0)
    T = stack(t11, t12, t21, t22)
    return Phi.reshape(Phi.shape[:-1] + (2, 2)), T.reshape(T.shape[:-1] + (2, 2))


def image_jacobian(s, camera: CameraParams, robot: RobotParams, Z=None):
    """Φ and J = T J̄ (eq. 7): ``ṡ = Φθ + Jϖ``; shapes ``(..., 2, 2)``. ``Z`` as in
    :func:`interaction_matrices`."""
    Phi, T = interaction_matrices(s, camera, Z)
    return Phi, T @ robot.J_bar_matrix


def camera_rhs(s, eta, theta, camera: CameraParams, *, check: bool = True):
    """Image-point velocity ``ṡ = Φθ + Tη`` (eq. 3) [m/s].

    Parameters
    ----------
    s : array_like, shape (..., 2)
        Image coordinates [m].
    eta : array_like, shape (..., 2)
        Robot velocities ``[ν, ω]`` [m/s, rad/s].
    theta : array_like, shape (..., 2)
        Target velocity ``[ν_t cosφ, ν_t sinφ]`` in the camera frame [m/s].
    camera : CameraParams
    check : bool
        Check that η and θ are finite (a caller that has checked them passes False;
        ``y <= 0`` and a non-finite ``s`` are always checked).

    Returns
    -------
    ndarray, shape (..., 2)
    """
    s = np.asarray(s, dtype=float)
    check_image_point(s, camera)
    eta = np.asarray(eta, dtype=float)
    theta = np.asarray(theta, dtype=float)
    if check and not np.isfinite(eta.sum() + theta.sum()):
        raise DivergenceError("camera input η or θ is not finite",
                              state=np.concatenate([np.ravel(eta), np.ravel(theta)]),
                              signal="v, omega, theta1, theta2")
    lam = camera.focal_length
    x, y = s[..., 0], s[..., 1]
    return stack(*image_velocity(x, y, depth_of_row(y, lam, camera.height), lam, eta[..., 0],
                                 eta[..., 1], theta[..., 0], theta[..., 1]))
