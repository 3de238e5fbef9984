"""The rigid bodies behind the wheel-coordinate dynamics of eq. 13 (``docs/mujoco.md``).

A differential-drive robot with its wheels' axle centre A at the camera, its chassis centre
of mass a distance d ahead of A, total mass m (chassis m_c and two wheels m_w), yaw inertia
I about A, and wheel spin inertia I_w, rolling without slip, has in wheel coordinates
ϖ = [ϖ_left, ϖ_right] (``docs/mujoco.md`` derives it from the body equations
m ν̇ = F + m_c d ω², I ω̇ = T − m_c d ν ω, with η = J̄ϖ and τ = J̄ᵀ[F, T]):

    M̄ = J̄ᵀ diag(m, I) J̄ + I_w·1 = r²/(4b²) [[m b² + I, m b² − I], [m b² − I, m b² + I]] + I_w·1
    C̄ϖ = c (ϖ1 − ϖ2) [ϖ2, −ϖ1],  c = r³ m_c d / (4b²)

so the printed M̄ and c, with r and b, fix m, I and m_c d once the wheels are chosen.
:func:`chassis_from_wheel_dynamics` solves for the bodies, :func:`wheel_dynamics_of`
goes back (the tests run the round trip).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..params import RobotParams

__all__ = ["RigidBodies", "chassis_from_wheel_dynamics", "wheel_dynamics_of"]


@dataclass(frozen=True)
class RigidBodies:
    """The bodies of a differential-drive robot.

    Attributes
    ----------
    wheel_mass : float
        m_w, each wheel [kg] (a uniform disc of radius r: spin inertia m_w r²/2, inertia
        about a diameter m_w r²/4).
    chassis_mass : float
        m_c [kg] (everything but the wheels: the caster and the camera are in it).
    com_offset : float
        d, the chassis centre of mass ahead of the axle centre [m].
    chassis_yaw_inertia : float
        I_c, about the vertical axis through the chassis centre of mass [kg·m²].
    wheel_radius, half_width : float
        r, b [m].
    """

    wheel_mass: float
    chassis_mass: float
    com_offset: float
    chassis_yaw_inertia: float
    wheel_radius: float
    half_width: float

    @property
    def wheel_spin_inertia(self) -> float:
        """I_w = m_w r²/2 [kg·m²]."""
        return 0.5 * self.wheel_mass * self.wheel_radius ** 2

    @property
    def wheel_diameter_inertia(self) -> float:
        """m_w r²/4 [kg·m²]: a wheel's inertia about a diameter (it yaws with the robot)."""
        return 0.25 * self.wheel_mass * self.wheel_radius ** 2

    @property
    def total_mass(self) -> float:
        """m = m_c + 2 m_w [kg]."""
        return self.chassis_mass + 2.0 * self.wheel_mass

    @property
    def yaw_inertia(self) -> float:
        """I about the axle centre: I_c + m_c d² + 2(m_w b² + m_w r²/4) [kg·m²]."""
        return (self.chassis_yaw_inertia + self.chassis_mass * self.com_offset ** 2
                + 2.0 * (self.wheel_mass * self.half_width ** 2 + self.wheel_diameter_inertia))


def wheel_dynamics_of(bodies: RigidBodies) -> tuple[np.ndarray, float]:
    """M̄ [kg·m²] and c [kg·m²] of eq. 13 for ``bodies`` (module notes)."""
    r, b = bodies.wheel_radius, bodies.half_width
    m, inertia, iw = bodies.total_mass, bodies.yaw_inertia, bodies.wheel_spin_inertia
    k = r * r / (4.0 * b * b)
    M = np.array([[k * (m * b * b + inertia) + iw, k * (m * b * b - inertia)],
                  [k * (m * b * b - inertia), k * (m * b * b + inertia) + iw]])
    c = r ** 3 * bodies.chassis_mass * bodies.com_offset / (4.0 * b * b)
    return M, float(c)


def chassis_from_wheel_dynamics(robot: RobotParams, wheel_mass: float = 1.0) -> RigidBodies:
    """The bodies whose eq. 13 is ``robot``'s M̄ and c, for wheels of ``wheel_mass``.

    Raises
    ------
    ValueError
        If M̄ is not of this form (M̄11 ≠ M̄22), or the wheels leave no positive chassis
        mass or yaw inertia.
    """
    M = robot.M_matrix
    r, b, c = robot.wheel_radius, robot.half_width, robot.coriolis_coeff
    if not np.isclose(M[0, 0], M[1, 1], rtol=1e-12, atol=0.0):
        raise ValueError(f"M̄ = {M.tolist()!r}: a symmetric robot has M̄11 = M̄22")
    if not (np.isfinite(wheel_mass) and wheel_mass > 0):
        raise ValueError(f"wheel_mass = {wheel_mass!r} must be > 0 [kg]")
    iw = 0.5 * wheel_mass * r * r
    m = 2.0 * (M[0, 0] + M[0, 1] - iw) / (r * r)
    inertia = 2.0 * b * b * (M[0, 0] - M[0, 1] - iw) / (r * r)
    m_c = m - 2.0 * wheel_mass
    if not m_c > 0:
        raise ValueError(f"wheels of {wheel_mass!r} kg leave no chassis mass (m = {m:.4g} kg)")
    d = 4.0 * b * b * c / (r ** 3 * m_c)
    i_c = inertia - m_c * d * d - 2.0 * (wheel_mass * b * b + 0.25 * wheel_mass * r * r)
    if not i_c > 0:
        raise ValueError(f"wheels of {wheel_mass!r} kg and d = {d:.4g} m leave no chassis yaw "
                         f"inertia (I = {inertia:.4g} kg·m²)")
    return RigidBodies(float(wheel_mass), float(m_c), float(d), float(i_c), float(r), float(b))
