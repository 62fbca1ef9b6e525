"""SceneSpec + Embodiment -> MJCF XML string (one model per episode).

The robot is a velocity-servoed floating base (slide x/y, [slide z], hinge yaw) with a collision
body of the embodiment's size: motion comes from MuJoCo actuators and contacts stop it at obstacles,
so nothing is ever teleported. Shadows and multisampling are off because the CPU/EGL renderer
is ~20x faster without them at 224x224.
"""

from __future__ import annotations

import math

from actionnav.envs.embodiments import Embodiment
from actionnav.envs.scenes import WALL_HEIGHT, Box, SceneSpec
from actionnav.envs.textures import texture_assets

TIMESTEP = 0.01  # s; 10 physics steps per 10 Hz control step
CAMERA_NAME = "fpv"
ROBOT_GEOM = "robot_collision"
GROUP_VISIBLE, GROUP_ROBOT, GROUP_PROXY = 0, 2, 3
# MuJoCo's clipping planes are relative to the model's extent (~30 m for a room), which put the near plane
# 0.6 m in front of the camera: a wall closer than that was clipped away and the view went black. A fixed
# extent makes them absolute: 4 cm (inside any robot's radius) and 60 m.
EXTENT_M, NEAR_M, FAR_M = 10.0, 0.04, 60.0
LATERAL_GRIP_TAU = 0.02  # s, how stiffly wheels / the drone's attitude loop hold the commanded sideways speed

_ASSETS = """
  <asset>
    <texture name="tex_concrete" type="2d" file="concrete.png"/>
    <texture name="tex_tile" type="2d" builtin="checker" rgb1=".9 .9 .87" rgb2=".8 .83 .83" mark="edge" markrgb=".62 .64 .64" width="256" height="256"/>
    <texture name="tex_plaster" type="2d" file="plaster.png"/>
    <texture name="tex_ceiling" type="2d" file="ceiling.png"/>
    <texture name="tex_wood" type="2d" builtin="checker" rgb1=".6 .45 .28" rgb2=".54 .4 .25" width="64" height="64"/>
    <texture name="tex_cardboard" type="2d" builtin="flat" rgb1=".66 .5 .32" rgb2=".6 .45 .3" mark="random" random="0.05" markrgb=".5 .38 .24" width="64" height="64"/>
    <material name="floor_concrete" texture="tex_concrete" texrepeat="0.6 0.6" texuniform="true" rgba=".68 .68 .66 1" reflectance="0.05"/>
    <material name="floor_tile" texture="tex_tile" texrepeat="2 2" texuniform="true" reflectance="0.1"/>
    <material name="wall_warehouse" texture="tex_plaster" texrepeat="0.5 0.5" texuniform="true" rgba=".92 .92 .9 1"/>
    <material name="wall_hospital" texture="tex_plaster" texrepeat="0.5 0.5" texuniform="true" rgba=".92 .98 .9 1"/>
    <material name="rack_panel" texture="tex_plaster" texrepeat="0.7 0.7" texuniform="true" rgba=".42 .43 .48 1"/>
    <material name="wood" texture="tex_wood" texrepeat="4 4" texuniform="true"/>
    <material name="cardboard" texture="tex_cardboard" texrepeat="2 2" texuniform="true"/>
    <material name="metal" rgba=".82 .84 .88 1" specular="0.6" shininess="0.6"/>
    <material name="ceiling" texture="tex_ceiling" texrepeat="0.4 0.4" texuniform="true" rgba=".96 .96 .96 1"/>
    <material name="proxy" rgba="0 0 0 0"/>
  </asset>
"""


def _f(*values: float) -> str:
    return " ".join(f"{v:.4f}" for v in values)


# MuJoCo maps a 2d texture onto a box by projecting it along the box's z axis, which smears it into
# streaks on vertical faces; walls therefore show their texture on one plane per face, laid 1 mm in front.
# material -> colour of the box under its face planes (seen only on its thin edges)
_TEXTURED_WALLS = {"wall_warehouse": ".8 .8 .78 1", "wall_hospital": ".8 .85 .78 1", "rack_panel": ".35 .36 .4 1"}
# outward normal -> (in-plane x axis, index of the box half size along it)
_FACES = {(1, 0, 0): ((0, 1, 0), 1), (-1, 0, 0): ((0, -1, 0), 1), (0, 1, 0): ((-1, 0, 0), 0), (0, -1, 0): ((1, 0, 0), 0)}


def _wall_faces(b: Box) -> str:
    lines = []
    for normal, (x_axis, k) in _FACES.items():
        pos = [c + n * (h + 0.001) for c, n, h in zip(b.center, normal, b.half, strict=True)]
        lines.append(f'    <geom type="plane" pos="{_f(*pos)}" size="{_f(b.half[k], b.half[2], 1.0)}" '
                     f'xyaxes="{_f(*x_axis, 0, 0, 1)}" material="{b.material}" contype="0" conaffinity="0" '
                     f'group="{GROUP_VISIBLE}"/>')
    return "\n".join(lines)


def _box_xml(b: Box) -> str:
    if b.material == "proxy":
        return (f'    <geom name="{b.name}" type="box" pos="{_f(*b.center)}" size="{_f(*b.half)}" '
                f'group="{GROUP_PROXY}" material="proxy" contype="1" conaffinity="1"/>')
    col = 'contype="1" conaffinity="1"' if b.solid else 'contype="0" conaffinity="0"'
    if b.material in _TEXTURED_WALLS:
        box = (f'    <geom name="{b.name}" type="box" pos="{_f(*b.center)}" size="{_f(*b.half)}" '
               f'rgba="{_TEXTURED_WALLS[b.material]}" {col} group="{GROUP_VISIBLE}"/>')
        return box + "\n" + _wall_faces(b)
    mat = f'material="{b.material}"' if b.material else f'rgba="{_f(*b.rgba)}"'
    return f'    <geom name="{b.name}" type="box" pos="{_f(*b.center)}" size="{_f(*b.half)}" {mat} {col} group="{GROUP_VISIBLE}"/>'


def camera_xyaxes(pitch_rad: float) -> tuple[float, ...]:
    """Camera frame for a robot facing +x, pitched by `pitch_rad` (negative: down)."""
    return (0.0, -1.0, 0.0, -math.sin(pitch_rad), 0.0, math.cos(pitch_rad))


def _robot_xml(emb: Embodiment) -> tuple[str, str]:
    """Floating base with velocity servos; visual body parts sit in a group hidden from the FPV camera.

    The base starts at the origin; the simulator sets the start pose through qpos at reset.
    """
    m, r, tau = emb.mass, emb.radius, emb.servo_tau
    is_drone = emb.vy_mode == "climb"
    if is_drone:
        col_h = emb.body_height
        inertial_pos = "0 0 0"
        collision = f'<geom name="{ROBOT_GEOM}" type="cylinder" size="{_f(r, col_h / 2)}" group="{GROUP_PROXY}" rgba="0 0 0 0" contype="1" conaffinity="1" friction="0.2 0.005 0.0001"/>'
        cam_z = 0.0
        visual = (
            f'<geom type="box" size="0.09 0.09 0.035" rgba=".15 .15 .17 1" group="{GROUP_ROBOT}" contype="0" conaffinity="0"/>'
            + "".join(
                f'<geom type="cylinder" pos="{_f(0.14 * sx, 0.14 * sy, 0.04)}" size="0.075 0.005" rgba=".8 .2 .2 .6" group="{GROUP_ROBOT}" contype="0" conaffinity="0"/>'
                for sx, sy in ((1, 1), (1, -1), (-1, 1), (-1, -1))
            )
        )
    else:
        col_h = emb.body_height - 0.05
        inertial_pos = _f(0, 0, 0.05 + col_h / 2)
        collision = (f'<geom name="{ROBOT_GEOM}" type="cylinder" pos="{_f(0, 0, 0.05 + col_h / 2)}" size="{_f(r, col_h / 2)}" '
                     f'group="{GROUP_PROXY}" rgba="0 0 0 0" contype="1" conaffinity="1" friction="0.2 0.005 0.0001"/>')
        cam_z = emb.camera_height
        if emb.step_length > 0:  # humanoid: legs, torso, head
            visual = (
                f'<geom type="capsule" fromto="0 0.1 0.08 0 0.1 0.7" size="0.06" rgba=".25 .25 .28 1" group="{GROUP_ROBOT}" contype="0" conaffinity="0"/>'
                f'<geom type="capsule" fromto="0 -0.1 0.08 0 -0.1 0.7" size="0.06" rgba=".25 .25 .28 1" group="{GROUP_ROBOT}" contype="0" conaffinity="0"/>'
                f'<geom type="box" pos="0 0 0.88" size="0.1 0.17 0.2" rgba=".7 .72 .75 1" group="{GROUP_ROBOT}" contype="0" conaffinity="0"/>'
                f'<geom type="sphere" pos="0 0 1.2" size="0.1" rgba=".2 .2 .22 1" group="{GROUP_ROBOT}" contype="0" conaffinity="0"/>'
            )
        else:  # wheeled base
            visual = (
                f'<geom type="cylinder" pos="0 0 0.18" size="{_f(r, 0.12)}" rgba=".2 .3 .5 1" group="{GROUP_ROBOT}" contype="0" conaffinity="0"/>'
                f'<geom type="cylinder" pos="0 0.2 0.08" euler="90 0 0" size="0.08 0.03" rgba=".1 .1 .1 1" group="{GROUP_ROBOT}" contype="0" conaffinity="0"/>'
                f'<geom type="cylinder" pos="0 -0.2 0.08" euler="90 0 0" size="0.08 0.03" rgba=".1 .1 .1 1" group="{GROUP_ROBOT}" contype="0" conaffinity="0"/>'
            )
    # Inertia of a solid cylinder: kv = mass / tau (linear) and Izz / tau (yaw) give time constant tau.
    izz = 0.5 * m * r * r
    ixx = m * (3 * r * r + col_h * col_h) / 12
    kv_fwd, kv_yaw = m / tau, izz / tau
    # Sideways: the G1 strafes with the same lag; the wheels' grip (and the drone's attitude loop)
    # hold lateral velocity at the command much more stiffly.
    kv_lat = m / tau if emb.vy_mode == "lateral" else m / LATERAL_GRIP_TAU
    z_joint = '<joint name="root_z" type="slide" axis="0 0 1"/>' if is_drone else ""
    # Body-frame velocity servos: site transmission makes each actuator's velocity the base's own
    # forward / lateral / vertical / yaw rate, like a real base controller.
    z_act = f'<velocity name="act_z" site="base" gear="0 0 1 0 0 0" kv="{kv_fwd:.4f}"/>' if is_drone else ""
    gravcomp = ' gravcomp="1"' if is_drone else ""
    body = f"""
    <body name="robot" pos="0 0 0"{gravcomp}>
      <joint name="root_x" type="slide" axis="1 0 0"/>
      <joint name="root_y" type="slide" axis="0 1 0"/>
      {z_joint}
      <joint name="root_yaw" type="hinge" axis="0 0 1"/>
      <inertial pos="{inertial_pos}" mass="{m:.4f}" diaginertia="{_f(ixx, ixx, izz)}"/>
      <site name="base" pos="0 0 0" size="0.01" group="{GROUP_PROXY}"/>
      {collision}
      {visual}
      <camera name="{CAMERA_NAME}" pos="{_f(0.12, 0, cam_z)}" xyaxes="{_f(*camera_xyaxes(math.radians(emb.camera_pitch_deg)))}" fovy="{emb.fovy_deg:.2f}"/>
    </body>"""
    actuators = f"""
  <actuator>
    <velocity name="act_x" site="base" gear="1 0 0 0 0 0" kv="{kv_fwd:.4f}"/>
    <velocity name="act_y" site="base" gear="0 1 0 0 0 0" kv="{kv_lat:.4f}"/>
    {z_act}
    <velocity name="act_yaw" site="base" gear="0 0 0 0 0 1" kv="{kv_yaw:.4f}"/>
  </actuator>"""
    return body, actuators


def scene_model(scene: SceneSpec, emb: Embodiment):
    """The compiled `mujoco.MjModel` of a scene with a robot (the MJCF plus its texture assets)."""
    import mujoco

    return mujoco.MjModel.from_xml_string(scene_mjcf(scene, emb), texture_assets())


def scene_mjcf(scene: SceneSpec, emb: Embodiment) -> str:
    """Whole MJCF document: room, lights and the robot (placed at its start pose by the simulator)."""
    xmin, xmax, ymin, ymax = scene.bounds
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    hx, hy = (xmax - xmin) / 2 + 1.0, (ymax - ymin) / 2 + 1.0
    lights = "\n".join(
        f'    <light pos="{_f(*p)}" dir="0 0 -1" directional="false" castshadow="false" diffuse=".55 .55 .52" specular=".1 .1 .1" attenuation="1 0.03 0.002"/>'
        for p in scene.lights
    )
    boxes = "\n".join(_box_xml(b) for b in scene.boxes)
    robot, actuators = _robot_xml(emb)
    return f"""<mujoco model="actionnav_{scene.kind}_{scene.seed}_{emb.name}">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="{TIMESTEP}" integrator="implicitfast" gravity="0 0 -9.81"/>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient=".32 .32 .32" diffuse=".35 .35 .35" specular="0 0 0"/>
    <global offwidth="224" offheight="224"/>
    <map znear="{NEAR_M / EXTENT_M:.4f}" zfar="{FAR_M / EXTENT_M:.1f}"/>
  </visual>
  <statistic extent="{EXTENT_M}"/>
{_ASSETS}
  <worldbody>
    <geom name="floor" type="plane" pos="{_f(cx, cy, 0)}" size="{_f(hx, hy, 0.1)}" material="{scene.floor_material}" contype="1" conaffinity="1" group="{GROUP_VISIBLE}"/>
    <geom name="ceiling" type="box" pos="{_f(cx, cy, WALL_HEIGHT + 0.05)}" size="{_f(hx, hy, 0.05)}" material="ceiling" contype="1" conaffinity="1" group="{GROUP_VISIBLE}"/>
{lights}
{boxes}
{robot}
  </worldbody>
{actuators}
</mujoco>
"""
