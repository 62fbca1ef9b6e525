"""Reference gaps: the reference video differs from the world the robot drives in, as a video model's does.

| gap | the reference is |
|---|---|
| `appearance` | rendered with a look (textures, colours, lights, frame grade) of the `eval` set, which no training episode uses |
| `speed` | the expert driven at 0.7x or 1.4x its cruise speed and yaw rate (capped at the embodiment's limits) |
| `offset` | the route driven from a start 0.3 m and 10 degrees away from the robot's |
| `camera` | taken from a camera 10 cm higher or lower, with 10 degrees more or less vertical field of view |
| `all` | every gap above at once |

Each task draws its own gap from (seed, task id), so an evaluation is repeatable and every task of a suite
gets another variant. The robot's own start, scene and the success rule are unchanged; only the video (and,
for the blind-replay bound, the commands that made it) differ.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, replace

import numpy as np

from actionnav.envs.embodiments import get_embodiment
from actionnav.envs.expert import ExpertParams, run_expert
from actionnav.envs.looks import Look
from actionnav.envs.planning import box_distance
from actionnav.envs.rehearsal import render_route
from actionnav.envs.sim import NavSim
from actionnav.envs.tasks import NavTask

GAP_PARTS: dict[str, tuple[str, ...]] = {
    "none": (),
    "appearance": ("appearance",),
    "speed": ("speed",),
    "offset": ("offset",),
    "camera": ("camera",),
    "all": ("appearance", "speed", "offset", "camera"),
}
GAPS = tuple(GAP_PARTS)
SPEEDS = (0.7, 1.4)
OFFSET_M, OFFSET_DEG = 0.3, 10.0
CAMERA_DZ_M, CAMERA_DFOV_DEG = 0.10, 10.0
LOOKS_PER_SET = 16  # looks a gap draws from (per set; the two sets are disjoint)
START_MARGIN_M = 0.05  # an offset start keeps this much room beyond the robot's radius


def check_gap(name: str) -> str:
    if name not in GAP_PARTS:
        raise ValueError(f"reference_gap={name!r}: choose one of {GAPS}")
    return name


@dataclass(frozen=True)
class ReferenceGap:
    """How one task's reference differs from its world (the identity by default)."""

    name: str = "none"
    look: Look | None = None
    speed: float = 1.0
    offset_bearing_deg: float = 0.0  # direction of the start shift, relative to the robot's heading
    offset_m: float = 0.0
    offset_yaw_deg: float = 0.0
    camera_dz_m: float = 0.0
    camera_dfov_deg: float = 0.0

    @property
    def is_identity(self) -> bool:
        return (self.look is None and self.speed == 1.0 and self.offset_m == 0.0 and self.offset_yaw_deg == 0.0
                and self.camera_dz_m == 0.0 and self.camera_dfov_deg == 0.0)

    def record(self) -> dict[str, float | str]:
        """Flat fields for an episode's metrics line."""
        return {"reference_gap": self.name, "gap_look": -1 if self.look is None else self.look.index,
                "gap_speed": self.speed, "gap_offset_m": self.offset_m, "gap_offset_yaw_deg": self.offset_yaw_deg,
                "gap_camera_dz_m": self.camera_dz_m, "gap_camera_dfov_deg": self.camera_dfov_deg}


def draw_gap(name: str, task: NavTask, seed: int = 0, look_set: str = "eval") -> ReferenceGap:
    """The gap `name` as drawn for `task` (the same task, name and seed always draw the same)."""
    parts = GAP_PARTS[check_gap(name)]
    rng = np.random.default_rng([seed, zlib.crc32(task.task_id.encode())])
    sign = lambda: float(rng.choice([-1.0, 1.0]))  # noqa: E731
    look = Look(int(rng.integers(LOOKS_PER_SET)), look_set) if "appearance" in parts else None
    speed = float(rng.choice(SPEEDS)) if "speed" in parts else 1.0
    bearing = float(rng.uniform(0.0, 360.0)) if "offset" in parts else 0.0
    offset = (OFFSET_M, sign() * OFFSET_DEG) if "offset" in parts else (0.0, 0.0)
    camera = (sign() * CAMERA_DZ_M, sign() * CAMERA_DFOV_DEG) if "camera" in parts else (0.0, 0.0)
    if get_embodiment(task.embodiment).camera_height + camera[0] < 0.1:
        camera = (abs(camera[0]), camera[1])  # never a camera under the floor
    return ReferenceGap(name, look, speed, bearing, *offset, *camera)


def reference_start(task: NavTask, gap: ReferenceGap) -> tuple[float, float, float, float]:
    """The start the reference is driven from: `offset_m` away in the first free direction at or after the
    drawn bearing (45-degree steps), heading turned by `offset_yaw_deg`."""
    x, y, z, yaw = task.start_pose
    if gap.offset_m == 0.0 and gap.offset_yaw_deg == 0.0:
        return task.start_pose
    scene, radius = task.scene(), get_embodiment(task.embodiment).radius
    for k in range(8):
        b = yaw + math.radians(gap.offset_bearing_deg + 45.0 * k)
        xy = np.array([x + gap.offset_m * math.cos(b), y + gap.offset_m * math.sin(b)])
        if float(box_distance(scene, xy)) > radius + START_MARGIN_M:
            break
    else:
        xy = np.array([x, y])  # boxed in: turn only
    return float(xy[0]), float(xy[1]), z, yaw + math.radians(gap.offset_yaw_deg)


@dataclass
class GapReference:
    """A reference rendered under a gap."""

    frames: np.ndarray  # (N+1, H, W, 3) uint8
    commands: np.ndarray  # (N, 3) normalised, what drove it (for the blind-replay bound)
    poses: np.ndarray  # (N+1, 4) world poses of the reference camera's robot
    start_pose: tuple[float, float, float, float]
    success: bool  # the reference's own route reached the goal


def render_reference(task: NavTask, gap: ReferenceGap, image_size: int | None = None) -> GapReference:
    """Drive the expert under `gap` (its start, speed) and render it (its look, camera)."""
    start = reference_start(task, gap)
    emb = get_embodiment(task.embodiment)
    ref_task = replace(task, start_pose=start)
    kwargs = {} if image_size is None else {"image_size": image_size}
    sim = NavSim(task.scene(), emb, start, look=gap.look, camera_offset=(gap.camera_dz_m, gap.camera_dfov_deg), **kwargs)
    try:
        rollout = run_expert(ref_task, ExpertParams(speed_scale=gap.speed, turn_scale=gap.speed), sim=sim)
        render = render_route(ref_task, rollout.commands, sim=sim)
    finally:
        sim.close()
    return GapReference(render.frames, rollout.commands, render.poses, start, rollout.success)


# Training augmentation (actionnav.datasets.build_sim --gap-fraction): looks of the `train` set only, and start
# and camera shifts drawn from ranges around the evaluation's values. Speed is not among them: a dataset stores
# the reference frame aligned to each live step, so its reference window always runs at the robot's pace.
TRAINING_GAP_PARTS = ("appearance", "offset", "camera")


def draw_training_gap(rng: np.random.Generator, looks: int = 10_000) -> ReferenceGap:
    """A training-time gap: each of TRAINING_GAP_PARTS on with probability 1/2 (at least one)."""
    on = rng.random(len(TRAINING_GAP_PARTS)) < 0.5
    if not on.any():
        on[int(rng.integers(len(on)))] = True
    parts = [p for p, o in zip(TRAINING_GAP_PARTS, on, strict=True) if o]
    look = Look(int(rng.integers(looks)), "train") if "appearance" in parts else None
    offset = (float(rng.uniform(0, 360)), float(rng.uniform(0.1, 0.4)), float(rng.uniform(-12, 12))) \
        if "offset" in parts else (0.0, 0.0, 0.0)
    camera = (float(rng.uniform(-0.12, 0.12)), float(rng.uniform(-12, 12))) if "camera" in parts else (0.0, 0.0)
    return ReferenceGap("train:" + "+".join(parts), look, 1.0, *offset, *camera)
