"""One MuJoCo episode: a scene, an embodiment, velocity commands in, poses/contacts/frames out.

Rendering is headless (EGL) and created lazily on the first `render()`, so a simulator can be
built in one process and stepped/rendered in a forkserver worker, and physics-only users (the
expert planner) never pay for an OpenGL context.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from actionnav.envs.embodiments import Embodiment  # noqa: E402
from actionnav.envs.looks import Look, apply_look, grade_frames  # noqa: E402
from actionnav.envs.mjcf import (  # noqa: E402
    CAMERA_NAME,
    GROUP_PROXY,
    GROUP_ROBOT,
    ROBOT_GEOM,
    TIMESTEP,
    camera_xyaxes,
    scene_model,
)
from actionnav.envs.scenes import SceneSpec  # noqa: E402
from actionnav.schema import FPS, IMAGE_SIZE  # noqa: E402

SUBSTEPS = int(round(1.0 / (FPS * TIMESTEP)))  # physics steps per control step


@dataclass
class StepInfo:
    """What happened during one control step."""

    collided: bool  # any contact of the robot body with the world during this step
    contact_geom: str | None
    body_velocity: np.ndarray  # (3,) measured (forward, lateral-or-climb, yaw rate), physical units


class NavSim:
    """A velocity-commanded robot in a procedural room, simulated with real contacts."""

    def __init__(self, scene: SceneSpec, embodiment: Embodiment, start_pose: tuple[float, float, float, float],
                 image_size: int = IMAGE_SIZE, look: Look | None = None,
                 camera_offset: tuple[float, float] = (0.0, 0.0)) -> None:
        """`look` renders the room with other textures, colours and lights; `camera_offset` is (height in m,
        vertical field of view in degrees) added to the embodiment's camera. Neither changes the physics."""
        self.scene = scene
        self.look = look
        self.embodiment = embodiment
        self.start_pose = tuple(float(v) for v in start_pose)
        self.image_size = image_size
        self.model = scene_model(scene, embodiment)
        if look is not None:
            apply_look(self.model, look)
        self.data = mujoco.MjData(self.model)
        self._is_drone = embodiment.vy_mode == "climb"
        jnt = {n: self.model.joint(n).qposadr[0] for n in ("root_x", "root_y", "root_yaw")}
        self._qx, self._qy, self._qyaw = jnt["root_x"], jnt["root_y"], jnt["root_yaw"]
        self._qz = self.model.joint("root_z").qposadr[0] if self._is_drone else None
        dof = {n: int(self.model.joint(n).dofadr[0]) for n in ("root_x", "root_y", "root_yaw")}
        self._qx_dof, self._qy_dof, self._qyaw_dof = dof["root_x"], dof["root_y"], dof["root_yaw"]
        self._qz_dof = int(self.model.joint("root_z").dofadr[0]) if self._is_drone else -1
        self._robot_geom = self.model.geom(ROBOT_GEOM).id
        self._body = self.model.body("robot").id
        self._cam = self.model.camera(CAMERA_NAME).id
        self.model.cam_pos[self._cam][2] += camera_offset[0]
        self.model.cam_fovy[self._cam] += camera_offset[1]
        self._cam_pos0 = self.model.cam_pos[self._cam].copy()
        self._cam_rot0 = _xyaxes_to_mat(camera_xyaxes(math.radians(embodiment.camera_pitch_deg)))
        self._renderer: mujoco.Renderer | None = None
        self._scene_option = mujoco.MjvOption()
        self._scene_option.geomgroup[GROUP_ROBOT] = 0
        self._scene_option.geomgroup[GROUP_PROXY] = 0
        self.reset()

    # ------------------------------------------------------------------ state

    def reset(self) -> None:
        """Back to the start pose, at rest."""
        mujoco.mj_resetData(self.model, self.data)
        x, y, z, yaw = self.start_pose
        self.data.qpos[self._qx], self.data.qpos[self._qy], self.data.qpos[self._qyaw] = x, y, yaw
        if self._qz is not None:
            self.data.qpos[self._qz] = z
        self._command = np.zeros(3)  # rate-limited physical command actually sent to the servos
        self._gait_phase = 0.0
        self._time_steps = 0
        mujoco.mj_forward(self.model, self.data)
        self._update_camera_rig(np.zeros(3))

    @property
    def pose(self) -> np.ndarray:
        """(4,) [x, y, z, yaw]: base position, camera height above the floor, heading (wrapped)."""
        x, y = self.data.qpos[self._qx], self.data.qpos[self._qy]
        base_z = self.data.qpos[self._qz] if self._qz is not None else 0.0
        yaw = math.atan2(math.sin(self.data.qpos[self._qyaw]), math.cos(self.data.qpos[self._qyaw]))
        cam_z = base_z + self.model.cam_pos[self._cam][2]
        return np.array([x, y, cam_z, yaw], dtype=np.float64)

    def body_velocity(self) -> np.ndarray:
        """(3,) measured body-frame (forward, lateral [climb for the drone], yaw rate)."""
        yaw = self.data.qpos[self._qyaw]
        vxw, vyw = self.data.qvel[self._qx_dof], self.data.qvel[self._qy_dof]
        c, s = math.cos(yaw), math.sin(yaw)
        forward, lateral = c * vxw + s * vyw, -s * vxw + c * vyw
        second = self.data.qvel[self._qz_dof] if self._is_drone else lateral
        return np.array([forward, second, self.data.qvel[self._qyaw_dof]])

    def lateral_velocity(self) -> float:
        """Measured sideways speed of the base (m/s), whatever the embodiment."""
        yaw = self.data.qpos[self._qyaw]
        vxw, vyw = self.data.qvel[self._qx_dof], self.data.qvel[self._qy_dof]
        return float(-math.sin(yaw) * vxw + math.cos(yaw) * vyw)

    # ------------------------------------------------------------------ dynamics

    def step(self, action: np.ndarray) -> StepInfo:
        """Apply one normalised (vx, vy, omega) command for 1/FPS s of physics."""
        emb = self.embodiment
        target = emb.to_physical(action)
        accel = np.array([emb.accel_max, emb.vy_accel_max, emb.omega_accel_max]) * TIMESTEP
        collided, contact_geom = False, None
        for _ in range(SUBSTEPS):
            # Acceleration limits shape the command the servos see (the servos add their own lag).
            self._command += np.clip(target - self._command, -accel, accel)
            fwd, second, omega = self._command
            ctrl = [fwd, 0.0 if self._is_drone else second]
            if self._is_drone:
                ctrl.append(second)
            ctrl.append(omega)
            self.data.ctrl[:] = ctrl
            mujoco.mj_step(self.model, self.data)
            hit = self._robot_contact()
            if hit is not None and not collided:
                collided, contact_geom = True, hit
        vel = self.body_velocity()
        self._update_camera_rig(vel)
        self._time_steps += 1
        return StepInfo(collided=collided, contact_geom=contact_geom, body_velocity=vel)

    def _robot_contact(self) -> str | None:
        for i in range(self.data.ncon):
            c = self.data.contact[i]
            if c.geom1 == self._robot_geom or c.geom2 == self._robot_geom:
                other = c.geom2 if c.geom1 == self._robot_geom else c.geom1
                return self.model.geom(other).name or f"geom{other}"
        return None

    def _update_camera_rig(self, vel: np.ndarray) -> None:
        """Gait bob/sway (humanoid) and banking/pitch (drone) move the camera in the body frame."""
        emb = self.embodiment
        offset = np.zeros(3)
        roll = pitch = 0.0
        if emb.step_length > 0:
            speed = math.hypot(vel[0], vel[1]) + 0.25 * abs(vel[2])  # stepping in place while turning
            self._gait_phase += math.pi * speed / (FPS * emb.step_length)  # one step = half a cycle
            amp = min(1.0, speed / 0.3)
            offset[2] = -emb.bob_amplitude * amp * abs(math.sin(self._gait_phase))
            offset[1] = emb.sway_amplitude * amp * math.sin(self._gait_phase)
            roll = math.radians(emb.roll_sway_deg) * amp * math.sin(self._gait_phase)
        if emb.bank_gain > 0:
            lim = math.radians(emb.max_tilt_deg)
            roll = float(np.clip(-emb.bank_gain * vel[0] * vel[2], -lim, lim))  # left turn -> left side down
            pitch = float(np.clip(emb.pitch_gain * vel[0], -lim, lim))  # nose down in forward flight
        self.model.cam_pos[self._cam] = self._cam_pos0 + offset
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, (_rot_y(pitch) @ _rot_x(roll) @ self._cam_rot0).reshape(-1))
        self.model.cam_quat[self._cam] = quat

    # ------------------------------------------------------------------ rendering

    def render(self) -> np.ndarray:
        """(H, W, 3) uint8 first-person frame."""
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.image_size, self.image_size)
        # Camera poses from the current qpos and camera rig; kinematics only, so rendering never
        # changes the dynamics (a rendered replay matches the physics-only expert run exactly).
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        self._renderer.update_scene(self.data, camera=self._cam, scene_option=self._scene_option)
        frame = self._renderer.render().copy()
        return frame if self.look is None else grade_frames(frame, self.look)

    def render_depth(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Depth of the current first-person view: ((H, W) metres along the view axis, camera position (3,),
        camera axes (3, 3) as world-frame columns (right, up, backward), vertical field of view in degrees)."""
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.image_size, self.image_size)
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        self._renderer.update_scene(self.data, camera=self._cam, scene_option=self._scene_option)
        self._renderer.enable_depth_rendering()
        try:
            depth = self._renderer.render().copy()
        finally:
            self._renderer.disable_depth_rendering()
        pos = self.data.cam_xpos[self._cam].copy()
        axes = self.data.cam_xmat[self._cam].reshape(3, 3).copy()
        return depth, pos, axes, float(self.model.cam_fovy[self._cam])

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _xyaxes_to_mat(xy: tuple[float, ...]) -> np.ndarray:
    x, y = np.array(xy[:3]), np.array(xy[3:])
    x, y = x / np.linalg.norm(x), y / np.linalg.norm(y)
    return np.stack([x, y, np.cross(x, y)], axis=1)


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
