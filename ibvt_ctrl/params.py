"""Parameter sets as frozen dataclasses, with units and validation.

SI units everywhere (docs/design.md §1). Matrices are stored as nested tuples so that the
dataclasses stay hashable and comparable; the ``*_matrix`` properties return numpy arrays.

A matrix field accepts a scalar ``a`` (meaning ``a·I``), a length-2 sequence (a diagonal)
or a 2×2 nested sequence. Anything else, and any non-finite, non-positive, non-symmetric or
non-positive-definite value where one is required, raises :class:`ValueError` naming the
field, the value and the limit.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Sequence

import numpy as np

from .kernels import kernel
from .validation import nonnegative_number, positive_number

__all__ = [
    "depth_of_row",
    "CameraParams",
    "RobotParams",
    "MotorParams",
    "GainParams",
    "Parameters",
    "paper_parameters",
]

Matrix2 = tuple[tuple[float, float], tuple[float, float]]


# --------------------------------------------------------------------------- validation
def _diag2(owner: str, name: str, value) -> tuple[float, float]:
    """Two positive diagonal entries from a scalar or a length-2 sequence."""
    arr = np.asarray(value, dtype=float) if not isinstance(value, str) else None
    if arr is None or arr.ndim > 1 or (arr.ndim == 1 and arr.shape != (2,)):
        raise ValueError(f"{owner}.{name} = {value!r} must be a scalar or a length-2 "
                         f"sequence (the diagonal of a 2×2 matrix)")
    arr = np.broadcast_to(arr, (2,))
    return tuple(positive_number(owner, f"{name}[{i}]", a) for i, a in enumerate(arr))


def _spd2(owner: str, name: str, value) -> Matrix2:
    """A symmetric positive-definite 2×2 matrix from a scalar, diagonal or 2×2 value."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}.{name} = {value!r} is not a numeric matrix") from None
    if arr.ndim == 0:
        arr = arr * np.eye(2)
    elif arr.shape == (2,):
        arr = np.diag(arr)
    elif arr.shape != (2, 2):
        raise ValueError(f"{owner}.{name} has shape {arr.shape}; expected a scalar, "
                         f"a length-2 diagonal or a 2×2 matrix")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner}.{name} = {arr.tolist()} must be finite")
    if not np.allclose(arr, arr.T, rtol=1e-12, atol=0.0):
        raise ValueError(f"{owner}.{name} = {arr.tolist()} must be symmetric")
    eig_min = float(np.linalg.eigvalsh(arr).min())
    if eig_min <= 0.0:
        raise ValueError(f"{owner}.{name} = {arr.tolist()} must be positive definite "
                         f"(smallest eigenvalue {eig_min:.6g} <= 0)")
    return ((float(arr[0, 0]), float(arr[0, 1])), (float(arr[1, 0]), float(arr[1, 1])))


def _readonly(arr: np.ndarray) -> np.ndarray:
    arr.flags.writeable = False
    return arr


# --------------------------------------------------------------------------- camera
@kernel
def depth_of_row(y, lam, h):
    """Depth ``Z = λh/y`` [m] of the target point from its image row ``y`` [m] (docs/design.md
    §1.3; a kernel, elementwise).

    Parameters
    ----------
    y : float or ndarray
        Image row of the target point [m] (positive below the centre).
    lam : float
        λ, focal length [m].
    h : float
        Height of the target point below the optical centre [m].

    Notes
    -----
    The one source of this equation: :meth:`CameraParams.depth`, the model
    (:mod:`ibvt_ctrl.model.camera` re-exports it), the laws and the compiled engines call
    it. It lives here, below the model layer, so that :class:`CameraParams` uses it without
    importing up the layers (``docs/layers.md``).
    """
    return lam * h / y


@dataclass(frozen=True)
class CameraParams:
    """Pinhole camera on the robot (eq. 1) and the target point's height.

    Parameters
    ----------
    focal_length : float
        λ, distance from optical centre to image plane [m]. Paper: 35 mm.
    pixel_pitch : float
        Size of one (square) pixel on the sensor [m/px]. Not in the paper; default
        36 mm / 512 (a 36 mm square sensor), docs/design.md §4.1.
    resolution : tuple of int
        Image width and height [px]. Paper: 512 × 512. The principal point is the centre.
    height : float
        h, constant vertical distance of the target feature point below the optical
        centre [m], so that ``Y = h`` and ``Z = λ h / y`` (docs/design.md §1.3). Default
        0.10 m (docs/design.md §4.2).
    """

    focal_length: float = 0.035
    pixel_pitch: float = 0.036 / 512
    resolution: tuple[int, int] = (512, 512)
    height: float = 0.10

    def __post_init__(self):
        o = "CameraParams"
        object.__setattr__(self, "focal_length", positive_number(o, "focal_length", self.focal_length))
        object.__setattr__(self, "pixel_pitch", positive_number(o, "pixel_pitch", self.pixel_pitch))
        object.__setattr__(self, "height", positive_number(o, "height", self.height))
        res = self.resolution
        if (not isinstance(res, Sequence) or len(res) != 2
                or any(isinstance(n, bool) or not float(n).is_integer() or n <= 0 for n in res)):
            raise ValueError(f"{o}.resolution = {res!r} must be two positive integers "
                             f"(width, height) [px]")
        object.__setattr__(self, "resolution", (int(res[0]), int(res[1])))

    @property
    def focal_length_px(self) -> float:
        """λ expressed in pixels [px]."""
        return self.focal_length / self.pixel_pitch

    @property
    def half_extent(self) -> np.ndarray:
        """Half width and half height of the sensor [m]: the image is |x|, |y| <= these."""
        return 0.5 * np.asarray(self.resolution, dtype=float) * self.pixel_pitch

    def to_px(self, s_m):
        """Image coordinates from metres on the sensor to pixels (centre origin)."""
        return np.asarray(s_m, dtype=float) / self.pixel_pitch

    def from_px(self, s_px):
        """Image coordinates from pixels (centre origin) to metres on the sensor."""
        return np.asarray(s_px, dtype=float) * self.pixel_pitch

    def depth(self, y):
        """Depth ``Z = λ h / y`` of the target point [m] from its image row ``y`` [m]
        (:func:`depth_of_row`)."""
        return depth_of_row(np.asarray(y, dtype=float), self.focal_length, self.height)


# --------------------------------------------------------------------------- robot
@dataclass(frozen=True)
class RobotParams:
    """Differential-drive robot (eqs. 4–6, 13).

    Parameters
    ----------
    M_bar : 2×2 matrix
        M̄, symmetric positive-definite inertia matrix in wheel coordinates [kg·m²].
    coriolis_coeff : float
        c in C̄ = [[0, c(ω1-ω2)], [-c(ω1-ω2), 0]] [kg·m²]. Paper: 1.125e-3.
    wheel_radius : float
        r [m]. Not in the paper; 0.05 m (docs/design.md §4.3).
    half_width : float
        b, half the distance between the wheels [m]. Not in the paper; 0.5 m.
    """

    M_bar: Matrix2 = ((0.0746, -0.0296), (-0.0296, 0.0746))
    coriolis_coeff: float = 1.125e-3
    wheel_radius: float = 0.05
    half_width: float = 0.5

    def __post_init__(self):
        o = "RobotParams"
        object.__setattr__(self, "M_bar", _spd2(o, "M_bar", self.M_bar))
        object.__setattr__(self, "coriolis_coeff",
                           nonnegative_number(o, "coriolis_coeff", self.coriolis_coeff))
        object.__setattr__(self, "wheel_radius", positive_number(o, "wheel_radius", self.wheel_radius))
        object.__setattr__(self, "half_width", positive_number(o, "half_width", self.half_width))

    @cached_property
    def M_matrix(self) -> np.ndarray:
        """M̄ [kg·m²] (read-only array)."""
        return _readonly(np.array(self.M_bar))

    @cached_property
    def B_matrix(self) -> np.ndarray:
        """B = M̄⁻¹ [1/(kg·m²)] (eq. 8; read-only array)."""
        return _readonly(np.linalg.inv(np.array(self.M_bar)))

    @cached_property
    def J_bar_matrix(self) -> np.ndarray:
        """J̄ = r/2 [[1, 1], [1/b, -1/b]], wheel speeds to (ν, ω) (eq. 5; read-only)."""
        r, b = self.wheel_radius, self.half_width
        return _readonly(0.5 * r * np.array([[1.0, 1.0], [1.0 / b, -1.0 / b]]))


# --------------------------------------------------------------------------- motor
@dataclass(frozen=True)
class MotorParams:
    """DC wheel motors in torque form (eq. 14): τ̇ = -Rτ - K1ϖ + K2u + d.

    The matrices are diagonal (one motor per wheel); each field holds the two diagonal
    entries (left, right) and accepts a scalar for equal motors.

    Parameters
    ----------
    R : float or (float, float)
        R = L_m⁻¹R_m [1/s]. Paper: 135.25.
    K1 : float or (float, float)
        K1 = L_m⁻¹N²K_tK_e [N·m/rad]. Paper: 30.942.
    K2 : float or (float, float)
        K2 = L_m⁻¹N K_t [N·m/(V·s)]. Paper: 85.95.
    """

    R: tuple[float, float] = (135.25, 135.25)
    K1: tuple[float, float] = (30.942, 30.942)
    K2: tuple[float, float] = (85.95, 85.95)

    def __post_init__(self):
        o = "MotorParams"
        for name in ("R", "K1", "K2"):
            object.__setattr__(self, name, _diag2(o, name, getattr(self, name)))

    @classmethod
    def from_physical(cls, L_m, R_m, K_t, K_e, N) -> "MotorParams":
        """Lumped parameters from physical motor data (eqs. 9–11).

        Parameters
        ----------
        L_m : float or (float, float)
            Armature inductance [H].
        R_m : float or (float, float)
            Armature resistance [Ω].
        K_t : float or (float, float)
            Torque constant [N·m/A].
        K_e : float or (float, float)
            Back-EMF constant [V·s/rad].
        N : float or (float, float)
            Gear ratio (motor turns per wheel turn) [-].

        Returns
        -------
        MotorParams
            With R = R_m/L_m, K1 = N²K_tK_e/L_m, K2 = N K_t/L_m.
        """
        o = "MotorParams.from_physical"
        L, Rm, Kt, Ke, n = (np.array(_diag2(o, k, v)) for k, v in
                            (("L_m", L_m), ("R_m", R_m), ("K_t", K_t), ("K_e", K_e), ("N", N)))
        return cls(R=tuple(Rm / L), K1=tuple(n**2 * Kt * Ke / L), K2=tuple(n * Kt / L))

    @cached_property
    def diagonals(self) -> tuple:
        """``(R, K1, K2)`` diagonals as read-only arrays of shape (2,)."""
        return tuple(_readonly(np.array(v)) for v in (self.R, self.K1, self.K2))

    @cached_property
    def R_matrix(self) -> np.ndarray:
        """R [1/s] as a diagonal matrix (read-only)."""
        return _readonly(np.diag(self.R))

    @cached_property
    def K1_matrix(self) -> np.ndarray:
        """K1 [N·m/rad] as a diagonal matrix (read-only)."""
        return _readonly(np.diag(self.K1))

    @cached_property
    def K2_matrix(self) -> np.ndarray:
        """K2 [N·m/(V·s)] as a diagonal matrix (read-only)."""
        return _readonly(np.diag(self.K2))


# --------------------------------------------------------------------------- gains
@dataclass(frozen=True)
class GainParams:
    """Design parameters of the controllers (eqs. 17–41).

    Parameters
    ----------
    Gamma1, Gamma2, Gamma3 : 2×2 matrix
        Γ1 [1/s], Γ2 [1/s], Γ3 [1/s], symmetric positive definite. Paper: diag(4, 4).
    rho1, rho2 : float
        Desired (double) poles of the two ESOs (eqs. 25, 34) [rad/s]. Paper: 45.
    sigma : float
        σ of the damping terms -e/(4σ) (eqs. 29, 37) [s]. Paper: 0.3.
    W : 2×2 matrix
        Adaptation gain matrix of the bound estimator (eq. 19), δ̂̇ = W⁻¹|Φᵀe1| [s²]
        (δ̂ in m/s, Φ dimensionless, e1 in m). Not in the paper; in SI units it must be
        small for δ̂ to reach the bounds of θ within seconds (docs/design.md §4.5). Default
        3e-5 I: on the paper scenario δ̂ passes the true bounds (0.5, 2.6 m/s after the
        e^{-t} transient) within 2 s (``ibvt-ctrl report paper``).
    derivative_filter_tc : float
        Time constant T_f of the first-order command filters that produce ϖ̇_d and τ̇_d
        in continuous time [s]. Not in the paper; default 0.01 s.
    sgn_boundary_layer : float
        Width ϵ of the boundary layer tanh(·/ϵ) replacing sgn(·) in eq. 18, in the units
        of Φ_iᵀe1 [m]. 0 means the exact sgn of the paper. Near s_d (Z ≈ 5 m) the layer
        acts as a gain (λ/Z)²δ̂/ϵ on e1x, about 40 /s at the default 3e-6 m: the widest
        layer that keeps a 10 ms sampled loop chatter-free is also what sets the
        steady-state error (``ibvt-ctrl report paper``, period sweep).
    """

    Gamma1: Matrix2 = ((4.0, 0.0), (0.0, 4.0))
    Gamma2: Matrix2 = ((4.0, 0.0), (0.0, 4.0))
    Gamma3: Matrix2 = ((4.0, 0.0), (0.0, 4.0))
    rho1: float = 45.0
    rho2: float = 45.0
    sigma: float = 0.3
    W: Matrix2 = ((3e-5, 0.0), (0.0, 3e-5))
    derivative_filter_tc: float = 0.01
    sgn_boundary_layer: float = 3e-6

    def __post_init__(self):
        o = "GainParams"
        for name in ("Gamma1", "Gamma2", "Gamma3", "W"):
            object.__setattr__(self, name, _spd2(o, name, getattr(self, name)))
        for name in ("rho1", "rho2", "sigma", "derivative_filter_tc"):
            object.__setattr__(self, name, positive_number(o, name, getattr(self, name)))
        object.__setattr__(self, "sgn_boundary_layer",
                           nonnegative_number(o, "sgn_boundary_layer", self.sgn_boundary_layer))

    @cached_property
    def _matrices(self) -> dict:
        return {n: _readonly(np.array(getattr(self, n))) for n in ("Gamma1", "Gamma2", "Gamma3", "W")}

    def matrix(self, name: str) -> np.ndarray:
        """One of the matrix gains (``"Gamma1"``, ``"Gamma2"``, ``"Gamma3"``, ``"W"``),
        as a read-only array."""
        try:
            return self._matrices[name]
        except KeyError:
            raise ValueError(f"GainParams.matrix: name = {name!r} is not one of "
                             f"'Gamma1', 'Gamma2', 'Gamma3', 'W'") from None


# --------------------------------------------------------------------------- the set
@dataclass(frozen=True)
class Parameters:
    """Everything the plant and the controllers need.

    The controller's model of the plant is a second :class:`Parameters` object where a
    study wants a mismatch; by default the controller uses the same one.
    """

    camera: CameraParams = field(default_factory=CameraParams)
    robot: RobotParams = field(default_factory=RobotParams)
    motor: MotorParams = field(default_factory=MotorParams)
    gains: GainParams = field(default_factory=GainParams)

    def __post_init__(self):
        for name, cls in (("camera", CameraParams), ("robot", RobotParams),
                          ("motor", MotorParams), ("gains", GainParams)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"Parameters.{name} = {getattr(self, name)!r} must be a "
                                 f"{cls.__name__}")

    def replace(self, **changes) -> "Parameters":
        """A copy with some of ``camera``, ``robot``, ``motor``, ``gains`` replaced."""
        return replace(self, **changes)


def paper_parameters() -> Parameters:
    """The parameter set of the paper's §IV, with docs/design.md §4's choices where it is silent.

    Returns
    -------
    Parameters
        M̄, C̄ coefficient, R, K1, K2, λ, resolution, Γ1-3, ρ1-2 and σ as printed in §IV;
        pixel pitch 36 mm/512, h = 0.10 m, r = 0.05 m, b = 0.5 m, W, T_f and the boundary
        layer as documented in :class:`GainParams`.
    """
    return Parameters()
