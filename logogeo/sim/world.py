"""The embedded MuJoCo world: a kinematic cylinder robot with an RGB-D camera in a generated scene.

This is the one module of logogeo that imports :mod:`mujoco` (it sets ``MUJOCO_GL=egl`` first, unless
the caller chose another backend).

- The robot is a free-joint body carrying a cylinder geom (``RobotSpec``) and the camera. It is moved
  kinematically: its pose is written into ``qpos``, then ``mj_kinematics`` and ``mj_collision`` run;
  contacts with the scene's solid geoms are collisions. :meth:`World.step` integrates the unicycle
  ``(v, w)`` under the limits and refuses a move that collides (the robot stays put and the step
  reports ``True``): collisions are reported, never passed through.
- The camera sits on a :class:`logogeo.mount.CameraMount` (``T_base_cam``). MuJoCo's camera looks
  down its -z axis with y up; the OpenCV camera frame (x right, y down, z forward) is
  ``R_mj @ diag(1, -1, -1)``.
- :meth:`World.render` makes one pass and reads colour and depth together. Intrinsics are exact:
  ``fy = (H/2)/tan(fovy/2)``, ``fx = fy``, ``cx = (W-1)/2``, ``cy = (H-1)/2``. Depth is metric along
  the optical axis (float32 metres), 0 where nothing is hit. Near and far planes are explicit
  (``znear``/``zfar`` metres; the scene's MJCF sets the statistic extent to 1 so that MuJoCo's
  relative planes are metres). Shadows, reflections and anti-aliasing are off by default.
- The base's wheel odometry (:attr:`World.odometry`) is the cumulative pose of the measured planar
  increments of every :meth:`World.step`, each corrupted by :func:`logogeo.sim.noise.noisy_odometry`
  (the one wheel-noise model; the sequence generator writes the same readings into the sidecar). It
  restarts at ``(0, 0, 0)`` on :meth:`World.reset`; frames carry it as ``RGBDFrame.odometry``.
"""

from __future__ import annotations

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from logogeo.lie.matrix import yaw_quat_wxyz  # noqa: E402
from logogeo.sim.config import FOV_Y_DEG, Limits, NoiseSpec, RobotSpec  # noqa: E402
from logogeo.sim.noise import add_depth_noise, add_rgb_noise, noisy_odometry  # noqa: E402
from logogeo.sim.planning import unicycle  # noqa: E402
from logogeo.sim.scene import Scene  # noqa: E402
from logogeo.sim.sensor import SensorModel, SensorProfile, get_profile  # noqa: E402

__all__ = ["World", "compile_scene", "robot_mjcf", "CV_FROM_MJ"]

CV_FROM_MJ = np.diag([1.0, -1.0, -1.0])
"""``R_mjcam_cvcam``: the OpenCV camera axes expressed in MuJoCo's camera axes (and its own inverse)."""

_ROBOT_GROUP = 3  # geom group of the robot body, hidden from the camera


def robot_mjcf(robot: RobotSpec, fovy_deg: float = FOV_Y_DEG) -> str:
    """MJCF of the robot body (free joint, cylinder, camera ``rgbd``)."""
    r, h = robot.radius, robot.height
    return (
        '    <body name="robot" pos="0 0 0">\n'
        '      <freejoint name="robot"/>\n'
        f'      <geom name="robot" type="cylinder" size="{r:.6g} {h / 2:.6g}" pos="0 0 {h / 2:.6g}"'
        f' contype="1" conaffinity="0" group="{_ROBOT_GROUP}" rgba="0.9 0.3 0.2 1" mass="10"/>\n'
        f'      <camera name="rgbd" pos="0 0 1" fovy="{fovy_deg:.8g}"/>\n'
        "    </body>\n"
    )


def compile_scene(scene: Scene, robot: RobotSpec | None = RobotSpec(), fovy_deg: float = FOV_Y_DEG) -> mujoco.MjModel:
    """Compile the scene's MJCF (with the robot body unless ``robot`` is None) into an ``MjModel``."""
    xml = scene.mjcf
    if robot is not None:
        xml = xml.replace("    <!-- robot -->\n", robot_mjcf(robot, fovy_deg))
    return mujoco.MjModel.from_xml_string(xml)


class World:
    """A scene, a robot, a mounted camera, an off-screen renderer.

    Args:
        scene: the generated scene (:func:`logogeo.sim.make_scene`).
        mount: the camera mount (``logogeo.mount.CameraMount``); default height 0.6 m, pitch 10 degrees.
        camera: the intrinsics (``logogeo.camera.PinholeCamera``) with square pixels and a centred principal
            point; default ``PinholeCamera.from_fov(width, height, radians(FOV_Y_DEG))``.
        robot: the robot cylinder.
        limits: unicycle limits applied by :meth:`step`.
        width, height: image size used when ``camera`` is None.
        znear, zfar: clipping planes, metres.
        shadows, antialias: rendering options (off by default).
        noise: legacy sensor noise applied by :meth:`render` (None: exact images); see ``sensor``.
        sensor: the sensor profile (:class:`logogeo.sim.sensor.SensorProfile` or a name, ``"kinect-v1"``,
            ``"clean"``) applied by :meth:`render`: shake, calibration error (the world renders with
            :attr:`render_camera` while :attr:`camera` stays nominal), motion effects, depth and RGB noise.
            Its ``wheel`` is the default ``odometry_noise``. None: exact images.
        seed: seed of the noise generator.
        odometry_noise: the wheel-odometry noise of :attr:`odometry` (default: ``noise``, else
            ``NoiseSpec()``: wheel odometry is always noisy, as in the generated sequences). Its
            generator :attr:`odometry_rng` is seeded with ``seed`` (reseed it per episode).
        render: create the off-screen renderer (False: collision queries only).
    """

    def __init__(
        self,
        scene: Scene,
        mount: object | None = None,
        camera: object | None = None,
        *,
        robot: RobotSpec = RobotSpec(),
        limits: Limits = Limits(),
        width: int = 160,
        height: int = 120,
        znear: float = 0.05,
        zfar: float = 30.0,
        shadows: bool = False,
        antialias: bool = False,
        noise: NoiseSpec | None = None,
        seed: int = 0,
        render: bool = True,
        odometry_noise: NoiseSpec | None = None,
        sensor: SensorProfile | str | None = None,
    ) -> None:
        from logogeo.camera import PinholeCamera
        from logogeo.mount import CameraMount

        if camera is None:
            camera = PinholeCamera.from_fov(width, height, math.radians(FOV_Y_DEG))
        if abs(camera.fx - camera.fy) > 1e-6 * camera.fy:
            raise ValueError(f"MuJoCo renders square pixels only: fx={camera.fx} != fy={camera.fy}")
        if abs(camera.cx - (camera.width - 1) / 2) > 1e-6 or abs(camera.cy - (camera.height - 1) / 2) > 1e-6:
            raise ValueError("MuJoCo renders with a centred principal point: cx=(W-1)/2, cy=(H-1)/2")
        self.scene = scene
        self.camera = camera
        self.robot = robot
        self.limits = limits
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        self.sensor = None if sensor is None else get_profile(sensor)
        self._sensor = None if self.sensor is None else SensorModel(self.sensor, camera, limits.rate)
        self.render_camera = camera if self._sensor is None else self._sensor.render_camera
        self.odometry_noise = odometry_noise or (self.sensor.wheel if self.sensor else None) or noise or NoiseSpec()
        self.odometry_rng = np.random.default_rng([int(seed), 1])  # a stream apart from the images'
        self._odometry = np.zeros(3)
        self.znear, self.zfar = float(znear), float(zfar)
        fovy = 2.0 * math.degrees(math.atan((camera.height / 2.0) / self.render_camera.fy))
        self.model = compile_scene(scene, robot, fovy)
        m = self.model
        m.vis.map.znear = self.znear / m.stat.extent
        m.vis.map.zfar = self.zfar / m.stat.extent
        m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), camera.width)
        m.vis.global_.offheight = max(int(m.vis.global_.offheight), camera.height)
        m.vis.quality.offsamples = 4 if antialias else 0
        self.data = mujoco.MjData(m)
        self._qdata = mujoco.MjData(m)  # scratch data for collision queries
        self._cam_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "rgbd")
        self._robot_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "robot")
        self._pose = np.zeros(3)
        self.collisions = 0
        self.mount = mount if mount is not None else CameraMount(height=0.6, pitch=math.radians(10.0))
        self.set_mount(self.mount)
        self._gl = None
        self._ctx = None
        if render:
            self._init_renderer(shadows)
        self.set_pose(np.zeros(3))

    # ------------------------------------------------------------------ renderer
    def _init_renderer(self, shadows: bool) -> None:
        backend = os.environ.get("MUJOCO_GL", "egl").lower()
        if backend == "egl":  # explicit: mujoco may have been imported before MUJOCO_GL was set
            from mujoco.egl import GLContext
        elif backend == "osmesa":
            from mujoco.osmesa import GLContext
        else:
            from mujoco.gl_context import GLContext

        m = self.model
        w, h = self.camera.width, self.camera.height
        self._gl = GLContext(int(m.vis.global_.offwidth), int(m.vis.global_.offheight))
        self._gl.make_current()
        self._ctx = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_100.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._ctx)
        self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scn = mujoco.MjvScene(m, maxgeom=max(2 * m.ngeom + 10, 100))
        self._opt = mujoco.MjvOption()
        self._opt.geomgroup[_ROBOT_GROUP] = 0
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._cam.fixedcamid = self._cam_id
        self._pert = mujoco.MjvPerturb()
        flags = self._scn.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        flags[mujoco.mjtRndFlag.mjRND_FOG] = False
        flags[mujoco.mjtRndFlag.mjRND_HAZE] = False
        self._rect = mujoco.MjrRect(0, 0, w, h)
        self._rgb = np.empty((h, w, 3), dtype=np.uint8)
        self._zbuf = np.empty((h, w), dtype=np.float32)
        n, f = self.znear, self.zfar
        self._dz = (n, f)

    def close(self) -> None:
        """Free the rendering context (the world stays usable for collision queries)."""
        if self._ctx is not None and self._gl is not None:
            self._gl.make_current()
            self._ctx.free()
            self._gl.free()
        self._ctx = None
        self._gl = None

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # pragma: no cover - interpreter shutdown
            pass

    # ------------------------------------------------------------------ mount and pose
    def set_mount(self, mount: object) -> None:
        """Put the camera on a new mount (``CameraMount``): writes ``cam_pos``/``cam_quat`` of the model."""
        self.mount = mount
        M = np.asarray(mount.matrix_base_cam, dtype=np.float64)  # type: ignore[attr-defined]
        R_base_mj = M[:3, :3] @ CV_FROM_MJ
        q = np.empty(4)
        mujoco.mju_mat2Quat(q, R_base_mj.reshape(-1))
        self.model.cam_pos[self._cam_id] = M[:3, 3]
        self.model.cam_quat[self._cam_id] = q
        if hasattr(self, "_ctx"):
            self._update_kinematics(self.data)

    def _write_pose(self, data: mujoco.MjData, pose: np.ndarray) -> None:
        data.qpos[0:3] = (pose[0], pose[1], 0.0)
        data.qpos[3:7] = yaw_quat_wxyz(pose[2])

    def _update_kinematics(self, data: mujoco.MjData) -> None:
        mujoco.mj_kinematics(self.model, data)
        mujoco.mj_camlight(self.model, data)

    def set_pose(self, pose: np.ndarray) -> bool:
        """Teleport the robot to the SE2 pose ``(x, y, theta)`` (array or ``logogeo.lie.SE2``); returns whether it
        collides there."""
        pose = _as_xytheta(pose)
        self._pose = pose.copy()
        self._write_pose(self.data, pose)
        self._update_kinematics(self.data)
        mujoco.mj_collision(self.model, self.data)
        return bool(self._contacts(self.data))

    def reset(self, pose: np.ndarray) -> bool:
        """Start an episode at ``pose`` (resets the collision counter and the wheel odometry); returns whether
        it collides there."""
        self.collisions = 0
        self._odometry = np.zeros(3)
        if self._sensor is not None:
            self._sensor.reset()
        return self.set_pose(pose)

    @property
    def odometry(self) -> np.ndarray:
        """The base's wheel-odometry pose ``(x, y, theta)`` since :meth:`reset` (a copy; see the module docstring)."""
        return self._odometry.copy()

    def _advance_odometry(self, before: np.ndarray, after: np.ndarray) -> None:
        from logogeo.lie.matrix import xytheta_between, xytheta_compose

        true = xytheta_between(before, after)[None]
        # one step at a time: the model's systematic errors are the same per step as over a whole path
        measured = noisy_odometry(true, self.odometry_rng, self.odometry_noise)[0]
        self._odometry = np.asarray(xytheta_compose(self._odometry, measured), dtype=np.float64)

    @property
    def pose(self) -> np.ndarray:
        """Current chassis pose ``(x, y, theta)`` (a copy)."""
        return self._pose.copy()

    @property
    def T_world_base(self) -> object:
        """Current chassis pose as ``logogeo.lie.SE3`` (z = 0, yaw only)."""
        from logogeo.lie import SE2, SE3

        return SE3.from_planar(SE2.from_xytheta(*self._pose))

    @property
    def T_world_cam(self) -> object:
        """Current camera pose (OpenCV camera frame) as ``logogeo.lie.SE3``: ``T_world_base @ T_base_cam``."""
        return self.mount.camera_from_base(self.T_world_base)  # type: ignore[attr-defined]

    def T_world_cam_mujoco(self) -> np.ndarray:
        """The camera pose (OpenCV frame) as MuJoCo computed it, 4x4 (a cross-check of :attr:`T_world_cam`)."""
        M = np.eye(4)
        M[:3, :3] = self.data.cam_xmat[self._cam_id].reshape(3, 3) @ CV_FROM_MJ
        M[:3, 3] = self.data.cam_xpos[self._cam_id]
        return M

    # ------------------------------------------------------------------ collision
    def _contacts(self, data: mujoco.MjData) -> int:
        n = 0
        for k in range(data.ncon):
            c = data.contact[k]
            if (c.geom1 == self._robot_geom or c.geom2 == self._robot_geom) and c.dist < 0.0:
                n += 1
        return n

    def collides(self, pose: np.ndarray) -> bool:
        """Whether the robot at SE2 pose ``(x, y, theta)`` overlaps a solid geom (the world state is untouched)."""
        d = self._qdata
        pose = _as_xytheta(pose)
        self._write_pose(d, pose)
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_collision(self.model, d)
        return bool(self._contacts(d))

    def clearance(self, pose: np.ndarray, distmax: float = 1.0) -> float:
        """Distance (metres) from the robot cylinder at ``pose`` to the nearest solid geom (``mj_geomDistance``),
        capped at ``distmax``."""
        d = self._qdata
        self._write_pose(d, _as_xytheta(pose))
        mujoco.mj_kinematics(self.model, d)
        best = distmax
        xy = d.geom_xpos[self._robot_geom, :2]
        m = self.model
        for g in range(m.ngeom):
            if g == self._robot_geom or m.geom_conaffinity[g] == 0:
                continue
            if np.linalg.norm(d.geom_xpos[g, :2] - xy) - m.geom_rbound[g] - self.robot.radius > best:
                continue
            best = min(best, mujoco.mj_geomDistance(m, d, self._robot_geom, g, best, None))
        return float(best)

    def step(self, v: float, w: float, dt: float | None = None) -> bool:
        """Move with unicycle controls ``(v, w)`` for ``dt`` seconds (default ``1 / limits.rate``).

        ``v`` is clipped to ``[0, v_max]`` and ``w`` to ``[-w_max, w_max]``; the arc is integrated exactly and
        checked for collision every 2.5 cm. On a collision the robot stays where it was, the counter
        :attr:`collisions` grows and ``True`` is returned.
        """
        dt = 1.0 / self.limits.rate if dt is None else float(dt)
        v = float(np.clip(v, 0.0, self.limits.v_max))
        w = float(np.clip(w, -self.limits.w_max, self.limits.w_max))
        n = max(1, int(math.ceil(abs(v) * dt / 0.025)))
        pose = self._pose
        for k in range(1, n + 1):
            q = unicycle(pose, v, w, dt * k / n)
            if self.collides(q):
                self.collisions += 1
                self._advance_odometry(pose, pose)  # the refused move: the base stayed put
                return True
        self.set_pose(unicycle(pose, v, w, dt))
        self._advance_odometry(pose, self._pose)
        return False

    # ------------------------------------------------------------------ rendering
    def render(self) -> tuple[np.ndarray, np.ndarray]:
        """Render the current view: ``(rgb (H, W, 3) uint8, depth (H, W) float32 metres, 0 = no hit)``.

        One pass; colour and depth are read together. Sensor noise is added when the world has a
        :class:`NoiseSpec`.
        """
        if self._ctx is None:
            raise RuntimeError("this World was made with render=False (or closed)")
        self._gl.make_current()  # type: ignore[union-attr]
        m = self.model
        R_shake = None if self._sensor is None else self._sensor.shake(self.rng)
        if R_shake is not None:  # the mount vibrates: render the shaken camera, then put the rigid one back
            M = np.asarray(self.mount.matrix_base_cam, dtype=np.float64)  # type: ignore[attr-defined]
            q = np.empty(4)
            mujoco.mju_mat2Quat(q, (M[:3, :3] @ R_shake @ CV_FROM_MJ).reshape(-1))
            self.model.cam_quat[self._cam_id] = q
            self._update_kinematics(self.data)
        mujoco.mjv_updateScene(m, self.data, self._opt, self._pert, self._cam, mujoco.mjtCatBit.mjCAT_ALL.value,
                               self._scn)
        mujoco.mjr_render(self._rect, self._scn, self._ctx)
        mujoco.mjr_readPixels(self._rgb, self._zbuf, self._rect, self._ctx)
        rgb = self._rgb[::-1].copy()
        raw = self._zbuf[::-1].astype(np.float64)
        n, f = self._dz
        # reversed Z (mjDEPTH_ZEROFAR): raw = n (f - z) / (z (f - n)), so z = f n / (raw (f - n) + n)
        depth = (f * n) / (raw * (f - n) + n)
        depth[raw <= 0.0] = 0.0
        depth = depth.astype(np.float32)
        if self._sensor is not None:
            T_true = self.T_world_cam_mujoco()
            if R_shake is not None:
                self.set_mount(self.mount)
            rgb, depth = self._sensor.apply(rgb, depth, T_true, self.rng)
        if self.noise is not None:
            depth = add_depth_noise(depth, self.rng, self.noise)
            rgb = add_rgb_noise(rgb, self.rng, self.noise)
        return rgb, depth


def _as_xytheta(pose: object) -> np.ndarray:
    if hasattr(pose, "xytheta"):
        pose = pose.xytheta  # type: ignore[attr-defined]
    p = np.asarray(pose, dtype=np.float64).reshape(3)
    return p
