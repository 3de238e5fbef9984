"""The robot, its floor and the target as a MuJoCo model (``docs/mujoco.md``).

:func:`robot_mjcf` writes the MJCF of a scenario's robot from its :class:`Parameters`: the
chassis a free body whose mass, yaw inertia and centre-of-mass offset come from the printed
M̄ and c (:func:`~ibvt_ctrl.model.chassis.chassis_from_wheel_dynamics`), two wheels on hinge
joints (driven only by torques, touching the floor through friction), a frictionless caster,
the camera at height h over the target's plane looking along the heading, and the target a
mocap body: an emissive sphere (what the robot's camera sees; a marker above it, in geom group
2, shows it in the scene views and is hidden from the robot's camera). No equality or velocity constraint holds the wheels: rolling is contact
friction, and slip is possible.

Frames. The project's motion plane ``(p_x, p_z)`` is MuJoCo's ``(X, Y)`` with Z up; the
heading ψ (ψ > 0 a right turn, forward ``(sin ψ, cos ψ)``) is the yaw ``π/2 − ψ`` of the
chassis, whose local x is forward, y left and z up. The wheels' hinge axes are local +y,
so a positive ϖ rolls forward; wheel 1 is the left one (ω = r(ϖ1 − ϖ2)/(2b) > 0 turns
right, eq. 5).
"""
from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass

from ..model.chassis import RigidBodies, chassis_from_wheel_dynamics
from ..params import Parameters

__all__ = ["FloorSpec", "robot_mjcf", "WHEEL_JOINTS", "CASTER_RADIUS", "TARGET_RADIUS",
           "TARGET_HEIGHT", "import_mujoco"]

#: The wheels' hinge joints, left then right (ϖ1, ϖ2).
WHEEL_JOINTS = ("wheel_left", "wheel_right")
#: The caster's radius [m] and the target sphere's [m].
CASTER_RADIUS = 0.02
TARGET_RADIUS = 0.02
#: Height of the target's centre over the floor [m]: it floats, whole in view (on the
#: floor the floor would hide its lower half from the renderer); the camera is h above it.
TARGET_HEIGHT = 0.05


def import_mujoco():
    """``import mujoco``, with ``MUJOCO_GL=egl`` set first where nothing else chose a GL
    back end and there is no display (offscreen rendering reads it at import)."""
    if ("mujoco" not in sys.modules and "MUJOCO_GL" not in os.environ
            and not os.environ.get("DISPLAY")):
        os.environ["MUJOCO_GL"] = "egl"
    import mujoco

    return mujoco


@dataclass(frozen=True)
class FloorSpec:
    """The floor and the physics options.

    Attributes
    ----------
    friction : float
        Sliding friction μ of the wheel–floor contact (MuJoCo combines the two geoms'
        coefficients by their maximum; the floor carries μ, the wheels 0).
    bump_height : float
        Height of a bump across the floor [m] (0: flat): a half-cylinder of that radius
        lying along X at ``Y = bump_y`` (the wheels must roll over it).
    bump_y : float
        Where the bump lies [m].
    timestep : float
        MuJoCo's time step [s].
    wheel_mass : float
        m_w of each wheel [kg] (the chassis takes the rest of the mass M̄ implies).
    """

    friction: float = 2.0
    bump_height: float = 0.0
    bump_y: float = 1.0
    timestep: float = 1e-3
    wheel_mass: float = 1.0

    def __post_init__(self):
        for name in ("friction", "timestep", "wheel_mass"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"FloorSpec.{name} = {v!r} must be > 0")
        if not (math.isfinite(self.bump_height) and 0 <= self.bump_height <= 0.05):
            raise ValueError(f"FloorSpec.bump_height = {self.bump_height!r} must be in "
                             f"[0, 0.05] m")


def _f(v) -> str:
    return repr(float(v))


def robot_mjcf(params: Parameters, pose0, floor: FloorSpec = FloorSpec(), *,
               offscreen: tuple = (512, 512)) -> tuple[str, RigidBodies]:
    """The MJCF text of ``params``' robot at ``pose0 = (p_x, p_z, ψ)`` on ``floor``, and
    the rigid bodies it was built from."""
    bodies = chassis_from_wheel_dynamics(params.robot, floor.wheel_mass)
    cam = params.camera
    r, b = bodies.wheel_radius, bodies.half_width
    px, pz, psi = (float(v) for v in pose0)
    yaw = math.pi / 2 - psi
    mw, iw, idm = bodies.wheel_mass, bodies.wheel_spin_inertia, bodies.wheel_diameter_inertia
    ic = bodies.chassis_yaw_inertia
    fovy = math.degrees(2 * math.atan(0.5 * cam.resolution[1] * cam.pixel_pitch
                                      / cam.focal_length))
    caster_x = max(0.6, bodies.com_offset + 0.3)
    bump = ""
    if floor.bump_height > 0:
        bump = (f'<geom name="bump" type="cylinder" size="{_f(floor.bump_height)} 20" '
                f'pos="0 {_f(floor.bump_y)} 0" euler="0 90 0" rgba="0.3 0.3 0.3 1"/>')
    # the two wheels (WHEEL_JOINTS, left then right): hinge joints about the lateral axis
    wheels = "\n".join(
        f"""      <body name="{name}" pos="0 {_f(y)} 0">
        <joint name="{name}" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 0" mass="{_f(mw)}" diaginertia="{_f(idm)} {_f(iw)} {_f(idm)}"/>
        <geom name="{name}" type="sphere" size="{_f(r)}" friction="0 0 0"
              rgba="0.2 0.2 0.2 1"/>
      </body>""" for name, y in zip(WHEEL_JOINTS, (b, -b)))
    xml = f"""<mujoco model="ibvt-robot">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="{_f(floor.timestep)}" cone="elliptic" impratio="10"
          integrator="implicitfast"/>
  <visual><global offwidth="{int(offscreen[0])}" offheight="{int(offscreen[1])}"/>
    <headlight ambient="0.05 0.05 0.05" diffuse="0.2 0.2 0.2" specular="0 0 0"/></visual>
  <default><geom solref="0.004 1"/></default>
  <worldbody>
    <light name="sun" directional="true" pos="0 0 6" dir="0.3 0.2 -1" diffuse="0.5 0.5 0.5"
           specular="0 0 0"/>
    <geom name="floor" type="plane" size="0 0 0.1" friction="{_f(floor.friction)} 0.005 0.0001"
          material="floor"/>
    {bump}
    <body name="chassis" pos="{_f(px)} {_f(pz)} {_f(r)}" euler="0 0 {_f(yaw)}">
      <freejoint name="chassis"/>
      <camera name="chase" mode="track" pos="-2.5 -2.5 2.5" xyaxes="1 -1 0 1 1 2"/>
      <inertial pos="{_f(bodies.com_offset)} 0 0.05" mass="{_f(bodies.chassis_mass)}"
                diaginertia="{_f(ic)} {_f(ic)} {_f(ic)}"/>
      <geom name="deck" type="box" size="{_f(caster_x / 2 + 0.05)} {_f(0.8 * b)} 0.01"
            pos="{_f(caster_x / 2)} 0 0.03" contype="0" conaffinity="0" rgba="0.5 0.5 0.6 1"/>
      <geom name="caster" type="sphere" size="{_f(CASTER_RADIUS)}"
            pos="{_f(caster_x)} 0 {_f(CASTER_RADIUS - r)}" condim="1" priority="1" friction="0 0 0"
            rgba="0.7 0.7 0.7 1"/>
      <camera name="camera" pos="0 0 {_f(TARGET_HEIGHT + cam.height - r)}" xyaxes="0 -1 0 0 0 1"
              fovy="{_f(fovy)}"/>
{wheels}
    </body>
    <body name="target" mocap="true" pos="0 3 {_f(TARGET_HEIGHT)}">
      <geom name="target" type="sphere" size="{_f(TARGET_RADIUS)}" contype="0"
            conaffinity="0" rgba="1 1 1 1" material="glow"/>
      <geom name="target_marker" type="cylinder" size="0.015 0.15" pos="0 0 0.2" group="2"
            contype="0" conaffinity="0" rgba="1 0.35 0.1 1"/>
    </body>
  </worldbody>
  <asset>
    <material name="glow" emission="1" rgba="1 1 1 1"/>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.07 0.07 0.08" rgb2="0.11 0.11 0.12"/>
    <material name="floor" texture="grid" texrepeat="1 1" texuniform="true"/>
  </asset>
</mujoco>
"""
    return xml, bodies
