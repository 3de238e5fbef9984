"""The ``"mujoco"`` engine: the controllers closed on a MuJoCo robot (``docs/mujoco.md``).

The physics is MuJoCo's (contacts, friction, the chassis as a 3-D body:
:mod:`.mujoco_robot`); the motors' eq. 14 is integrated beside it, exactly over each MuJoCo
step with the wheel speed held, and applied as the wheels' joint torques; ε of eq. 13 enters
as the generalized force M̄ε on the wheel joints. The engine never calls the eq. 13 kernels.
At each camera frame the image point comes from MuJoCo's camera pose and the target (a mocap
body on the scenario's world path), pixel noise is added (``camera_conditions.noise_px``),
and :class:`~ibvt_ctrl.runtime.RuntimeController` (the sampled engine's step kernel) gives
the voltages, held until the next frame. The result is a :class:`SimulationResult` with the
sampled engine's signals, plus each wheel's slip ``slip1, slip2`` (its rim speed ``rϖ``
minus its centre's forward speed [m/s]).
"""
from __future__ import annotations

import math
import time

import numpy as np

from ..errors import DivergenceError, TargetLostError
from ..laws.options import ControllerOptions
from ..runtime import RuntimeController
from ..scenario import Scenario
from .engines import register_engine
from .mujoco_robot import (
    TARGET_HEIGHT,
    TARGET_RADIUS,
    WHEEL_JOINTS,
    FloorSpec,
    import_mujoco,
    robot_mjcf,
)
from .result import SimulationResult
from .sampling import sampled_signals

__all__ = ["MujocoRobot", "simulate_mujoco", "open_loop_mujoco", "mujoco_available",
           "scene_frames"]


def mujoco_available() -> bool:
    """Whether the ``mujoco`` package imports."""
    try:
        import_mujoco()
    except ImportError:
        return False
    return True


class MujocoRobot:
    """A scenario's robot, floor and target in MuJoCo, with the motors beside it.

    Parameters
    ----------
    scenario : Scenario
        A world-frame scenario (``target`` and ``pose0``): the plant parameters, the start
        pose, the target's path and the disturbances ε, d.
    floor : FloorSpec

    Attributes
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
    bodies : RigidBodies
    tau : ndarray (2,)
        The motors' torques [N·m] (eq. 14's state).
    """

    def __init__(self, scenario: Scenario, floor: FloorSpec = FloorSpec()):
        mujoco = import_mujoco()

        if scenario.target is None:
            raise ValueError(f"the mujoco engine needs a world-frame scenario (a target and a "
                             f"start pose); {scenario.name!r} has none")
        self.mj = mujoco
        self.scenario, self.floor = scenario, floor
        p = scenario.params
        xml, self.bodies = robot_mjcf(p, scenario.pose0, floor)
        self.xml = xml
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._dof = np.array([m.jnt_dofadr[m.joint(j).id] for j in WHEEL_JOINTS])
        self._chassis = m.body("chassis").id
        self._wheel_body = np.array([m.body(j).id for j in WHEEL_JOINTS])
        self._cam = m.camera("camera").id
        self._mocap = m.body("target").mocapid[0]
        R, K1, K2 = p.motor.diagonals
        self._R, self._K1, self._K2 = (np.broadcast_to(np.asarray(v, float), (2,)).copy()
                                       for v in (R, K1, K2))
        h = m.opt.timestep
        self._a = np.exp(-self._R * h)                   # exact τ over a step, ϖ held
        self._g = (1.0 - self._a) / self._R
        self._M = np.asarray(p.robot.M_matrix)
        self.tau = np.zeros(2)
        self.reset()

    def reset(self, settle_s: float = 0.3) -> None:
        """The robot at its start pose at rest, settled on its wheels and caster for
        ``settle_s`` (no torque), the motors at zero torque."""
        mj, d = self.mj, self.data
        mj.mj_resetData(self.model, d)
        self.tau = np.asarray(self.scenario.tau0, dtype=float).copy()
        d.mocap_pos[self._mocap] = self._target_xyz(0.0)
        for _ in range(int(round(settle_s / self.model.opt.timestep))):
            mj.mj_step(self.model, d)
        d.qvel[:] = 0.0
        d.time = 0.0
        w0 = np.asarray(self.scenario.w0, dtype=float)
        d.qvel[self._dof] = w0
        mj.mj_forward(self.model, d)

    def _target_xyz(self, t) -> np.ndarray:
        q = np.asarray(self.scenario.target.position(t), dtype=float)
        return np.concatenate([q, np.full(q.shape[:-1] + (1,), TARGET_HEIGHT)], axis=-1)

    # ------------------------------------------------------------------ reading
    def wheel_speeds(self) -> np.ndarray:
        """ϖ [rad/s] (the hinge joints' velocities)."""
        return self.data.qvel[self._dof].copy()

    def pose(self) -> tuple[float, float, float]:
        """``(p_x, p_z, ψ)`` of the axle centre and heading (the project's frames)."""
        d = self.data
        pos = d.xpos[self._chassis]
        R = d.xmat[self._chassis].reshape(3, 3)
        yaw = math.atan2(R[1, 0], R[0, 0])
        psi = math.remainder(math.pi / 2 - yaw, 2 * math.pi)
        return float(pos[0]), float(pos[1]), psi

    def image_point(self) -> tuple[float, float, float]:
        """The target's image point ``(x, y)`` [m] through MuJoCo's camera pose (eq. 1:
        ``x = λX/Z``, ``y = λY/Z``, camera x right, y down, z along the view) and Z [m]."""
        d = self.data
        c = d.cam_xpos[self._cam]
        R = d.cam_xmat[self._cam].reshape(3, 3)       # MuJoCo camera: x right, y up, −z view
        rel = d.mocap_pos[self._mocap] - c
        X, Y, Z = rel @ R[:, 0], -(rel @ R[:, 1]), -(rel @ R[:, 2])
        lam = self.scenario.params.camera.focal_length
        if Z <= 0:                           # (behind the camera: no image point)
            return math.nan, math.nan, float(Z)
        return lam * X / Z, lam * Y / Z, Z

    def slip(self) -> np.ndarray:
        """Each wheel's rim speed rϖ minus its centre's forward speed [m/s]."""
        mj, d = self.mj, self.data
        r = self.bodies.wheel_radius
        out = np.empty(2)
        R = d.xmat[self._chassis].reshape(3, 3)
        vel = np.zeros(6)
        for i, body in enumerate(self._wheel_body):
            mj.mj_objectVelocity(self.model, d, mj.mjtObj.mjOBJ_BODY, int(body), vel, 0)
            out[i] = r * d.qvel[self._dof[i]] - vel[3:6] @ R[:, 0]
        return out

    def renderer(self, camera: str = "camera", size=None):
        """A ``mujoco.Renderer`` of this model (offscreen: ``MUJOCO_GL=egl`` without a
        display); ``size = (width, height)``, default the camera's resolution. Close it
        when done."""
        w, h = size or self.scenario.params.camera.resolution
        return self.mj.Renderer(self.model, int(h), int(w))

    def render(self, renderer, camera: str = "camera") -> np.ndarray:
        """The frame ``camera`` sees now: RGB ``(H, W, 3)`` uint8, row 0 at the top (the
        robot's camera without the scene views' marker, geom group 2)."""
        option = self.mj.MjvOption()
        if camera == "camera":
            option.geomgroup[2] = 0
        renderer.update_scene(self.data, camera=camera, scene_option=option)
        return renderer.render()

    # ------------------------------------------------------------------ stepping
    def advance(self, u, exo, target_xyz) -> None:
        """MuJoCo steps with the voltages ``u`` held: per step the target placed
        (``target_xyz`` (n, 3)), the torques τ + M̄ε applied to the wheels (``exo`` (n, 6)
        of ``[θ1, θ2, ε1, ε2, d1, d2]``), one ``mj_step``, then τ moved exactly over the
        step (eq. 14, ϖ held at the step's start)."""
        mj, m, d = self.mj, self.model, self.data
        dof, M = self._dof, self._M
        K2u = self._K2 * np.asarray(u, dtype=float)
        for j in range(target_xyz.shape[0]):
            d.mocap_pos[self._mocap] = target_xyz[j]
            eps = exo[j, 2:4]
            w = d.qvel[dof]
            d.qfrc_applied[dof] = self.tau + M @ eps
            mj.mj_step(m, d)
            self.tau = self._a * self.tau + self._g * (K2u - self._K1 * w + exo[j, 4:6])


def _check(t, x, y, Z, cam, fov, state):
    half_x = 0.5 * cam.resolution[0] * cam.pixel_pitch
    half_y = 0.5 * cam.resolution[1] * cam.pixel_pitch
    if np.isfinite(Z) and Z <= 0:
        raise TargetLostError(f"the target is at or behind the camera (Z = {Z:.3g} m, MuJoCo)",
                              t=t, state=state, signal="Z")
    if not (np.isfinite(x) and np.isfinite(y) and np.all(np.isfinite(state))):
        raise DivergenceError("the MuJoCo state is not finite", t=t, state=state,
                              signal="x, y")
    if Z <= 0 or y <= 0 or (fov and (abs(x) > half_x or abs(y) > half_y)):
        s_px = (x / cam.pixel_pitch, y / cam.pixel_pitch)
        raise TargetLostError(f"target left the {cam.resolution[0]}×{cam.resolution[1]} image "
                              f"at s = [{s_px[0]:.1f}, {s_px[1]:.1f}] px (MuJoCo)", t=t,
                              state=state, signal="x, y")


def simulate_mujoco(scenario: Scenario, controller: str, options: ControllerOptions, *,
                    floor: FloorSpec | None = None, backend: str = "auto",
                    rendered: bool = False) -> SimulationResult:
    """Simulate ``controller`` on ``scenario`` with MuJoCo physics (module notes).

    Parameters
    ----------
    scenario : Scenario
        A world-frame scenario (``robot``, ``world-line``); its camera conditions may hold
        Gaussian pixel noise (``noise_px``, ``seed``), nothing else.
    controller : str
    options : ControllerOptions
        The controller's (the period is set to ``scenario.dt``).
    floor : FloorSpec, optional
        Friction, bump, time step (default :class:`FloorSpec`: μ = 2, flat, 1 ms).
    backend : {"auto", "compiled", "numpy"}
        The controller step's (:class:`~ibvt_ctrl.runtime.RuntimeController`).
    rendered : bool
        The image point from MuJoCo's own rendered frame (its brightest channel) through
        the project's detector (:class:`~ibvt_ctrl.vision.Detector`) instead of the
        camera pose: about 0.1 s a frame with software EGL; a frame without a detection
        is a frame without an image.

    Raises
    ------
    TargetLostError, DivergenceError
        When the target leaves the image or the state is not finite: when and which.
    """
    floor = floor or FloorSpec()
    cond = scenario.camera_conditions
    extra = {k for k, v in cond.__dict__.items()
             if k not in ("noise_px", "seed", "noise", "render", "detector")
             and v != type(cond)().__dict__[k]}
    if extra or cond.noise != "gaussian":
        raise ValueError(f"the mujoco engine takes Gaussian pixel noise only "
                         f"(camera_conditions.noise_px, seed); got {sorted(extra) or cond.noise}")
    Ts = scenario.dt
    n_sub = int(round(Ts / floor.timestep))
    if not math.isclose(n_sub * floor.timestep, Ts, rel_tol=1e-9) or n_sub < 1:
        raise ValueError(f"floor.timestep = {floor.timestep!r} s must divide the camera period "
                         f"dt = {Ts!r} s")
    robot = MujocoRobot(scenario, floor)
    rt = RuntimeController.from_scenario(scenario, controller, options, backend=backend)
    cam = scenario.params.camera
    n = int(round(scenario.t_final / Ts))
    t = np.arange(n + 1) * Ts
    rng = np.random.default_rng(cond.seed)
    noise = rng.standard_normal((n + 1, 2)) * cond.noise_px if cond.noise_px > 0 else None
    t_sub = (t[:-1, None] + floor.timestep * np.arange(n_sub)[None, :]).ravel()
    exo = scenario.exogenous(t_sub).reshape(n, n_sub, 6)
    target = robot._target_xyz(t_sub + floor.timestep).reshape(n, n_sub, 3)
    states = np.empty((n + 1, 9))
    outs = np.empty((n + 1, len(rt.output_names)))
    measured = np.empty((n + 1, 3))
    slip = np.empty((n + 1, 2))
    qpos = np.empty((n + 1, robot.model.nq))
    renderer = detector = None
    prior = None
    if rendered:
        from ..vision import Detector

        renderer = robot.renderer()
        detector = Detector(cam, target_radius_m=TARGET_RADIUS)
    start = time.perf_counter()
    for k in range(n + 1):
        robot.data.mocap_pos[robot._mocap] = robot._target_xyz(t[k])
        robot.mj.mj_forward(robot.model, robot.data)
        x, y, Z = robot.image_point()
        w = robot.wheel_speeds()
        pose = robot.pose()
        states[k] = (x, y, w[0], w[1], robot.tau[0], robot.tau[1], *pose)
        _check(t[k], x, y, Z, cam, scenario.fov_check, states[k])
        slip[k] = robot.slip()
        qpos[k] = robot.data.qpos
        px = np.array([x, y]) / cam.pixel_pitch
        if renderer is not None:
            gray = robot.render(renderer).max(axis=2)
            det = detector.detect(np.ascontiguousarray(gray), prior)
            px = np.array(det.point_px) if det.found else None
            prior = tuple(px) if det.found else prior
        if noise is not None and px is not None:
            px = px + noise[k]
        measured[k] = (np.nan, np.nan, 0.0) if px is None else (px[0], px[1], 1.0)
        u = rt.step(t[k], px, w, robot.tau)
        outs[k] = [rt.outputs[nm] for nm in rt.output_names]
        if k < n:
            robot.advance(u, exo[k], target[k])
    wall = time.perf_counter() - start
    if renderer is not None:
        renderer.close()
    signals = sampled_signals(t, states, outs, scenario, rt.output_names, measured)
    signals["slip1"], signals["slip2"] = slip[:, 0], slip[:, 1]
    info = dict(period=Ts, timestep=floor.timestep, friction=floor.friction,
                bump_height=floor.bump_height, backend=rt.backend, bodies=robot.bodies,
                rendered=rendered, frames_undetected=int((measured[:, 2] < 0.5).sum()),
                qpos=qpos, floor=floor)
    return SimulationResult(t=t, signals=signals, scenario=scenario, controller=controller,
                            engine="mujoco", wall_time_s=wall, info=info)


def scene_frames(result: SimulationResult, n_frames: int = 40, size=(320, 240),
                 camera: str = "chase") -> list:
    """Frames of a MuJoCo run's scene: MuJoCo's ``camera`` (``"chase"``: above and behind,
    following the robot; ``"camera"``: the robot's own) at ``n_frames`` times spread over
    the run, each the run's recorded MuJoCo state (``info["qpos"]``) with the target where
    it was. RGB arrays ``(H, W, 3)`` uint8."""
    if result.engine != "mujoco":
        raise ValueError(f"scene_frames needs a mujoco run; got engine {result.engine!r}")
    robot = MujocoRobot(result.scenario, result.info["floor"])
    renderer = robot.renderer(size=size)
    frames = []
    try:
        for k in np.linspace(0, result.t.size - 1, int(n_frames)).round().astype(int):
            robot.data.qpos[:] = result.info["qpos"][k]
            robot.data.mocap_pos[robot._mocap] = robot._target_xyz(result.t[k])
            robot.mj.mj_forward(robot.model, robot.data)
            frames.append(robot.render(renderer, camera).copy())
    finally:
        renderer.close()
    return frames


def open_loop_mujoco(scenario: Scenario, u, t_final: float, *,
                     floor: FloorSpec | None = None, dt: float = 0.01) -> dict:
    """Constant voltages ``u`` for ``t_final`` on MuJoCo: ``t``, wheel speeds ``w`` (n, 2),
    torques ``tau``, pose ``(p_x, p_z, ψ)`` (n, 3) and ``slip`` (n, 2), every ``dt``."""
    floor = floor or FloorSpec()
    robot = MujocoRobot(scenario, floor)
    n_sub = int(round(dt / floor.timestep))
    n = int(round(t_final / dt))
    t = np.arange(n + 1) * dt
    zeros = np.zeros((n_sub, 6))
    far = np.tile([0.0, 1e3, 0.0], (n_sub, 1))
    w, tau, pose, slip = (np.empty((n + 1, k)) for k in (2, 2, 3, 2))
    for k in range(n + 1):
        robot.mj.mj_forward(robot.model, robot.data)     # (poses and velocities of now)
        w[k], tau[k], pose[k], slip[k] = (robot.wheel_speeds(), robot.tau, robot.pose(),
                                          robot.slip())
        if k < n:
            robot.advance(u, zeros, far)
    return dict(t=t, w=w, tau=tau, pose=pose, slip=slip)


register_engine("mujoco", simulate_mujoco)
