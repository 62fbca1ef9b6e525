"""Per-embodiment limits and body geometry behind the shared normalised (vx, vy, omega) action.

The policy always emits fractions of a limit in [-1, 1]^3; this module is the single place that says
what 1.0 means for each robot, so datasets from different embodiments share one action space.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

G1 = "g1"
WHEELED = "wheeled"
DRONE = "drone"


@dataclass(frozen=True)
class Embodiment:
    """Velocity limits, dynamics and camera rig of one robot.

    `vy_mode` says what the second action channel drives: "lateral" (holonomic strafe), "none"
    (differential drive: ignored) or "climb" (quadrotor vertical speed, see docs/simulation.md).
    """

    name: str
    vx_max: float  # m/s, forward (body frame)
    vy_max: float  # m/s, lateral or vertical, depending on vy_mode
    omega_max: float  # rad/s, yaw rate
    accel_max: float  # m/s^2, planar acceleration limit of the commanded velocity
    vy_accel_max: float  # m/s^2 for the second channel
    omega_accel_max: float  # rad/s^2
    vy_mode: str  # "lateral" | "none" | "climb"
    reverse_allowed: bool  # may vx be negative
    radius: float  # m, collision cylinder/sphere radius
    body_height: float  # m, top of the collision body (ground robots)
    camera_height: float  # m above the floor (nominal, ground robots); hover height for the drone
    camera_pitch_deg: float  # negative looks down
    fovy_deg: float
    servo_tau: float  # s, time constant of the velocity servos (kv = mass / tau): the body's lag
    mass: float  # kg
    # Visual motion of the camera rig (gait for the humanoid, banking for the drone).
    step_length: float = 0.0  # m per step (gait phase advances with distance walked)
    bob_amplitude: float = 0.0  # m vertical head bob, at twice the step frequency
    sway_amplitude: float = 0.0  # m lateral head sway, at the step frequency
    roll_sway_deg: float = 0.0
    bank_gain: float = 0.0  # rad of roll per (m/s * rad/s) of centripetal demand
    pitch_gain: float = 0.0  # rad of nose-down pitch per m/s of forward speed
    max_tilt_deg: float = 0.0
    z_min: float = 0.0  # drone altitude bounds used by the planner/tasks
    z_max: float = 0.0

    @property
    def limits(self) -> np.ndarray:
        """(3,) physical value of a normalised command of 1.0 on each channel."""
        return np.array([self.vx_max, self.vy_max, self.omega_max], dtype=np.float64)

    def to_physical(self, action: np.ndarray) -> np.ndarray:
        """Normalised action -> physical (vx, vy, omega); clips, zeroes non-finite, applies channel rules."""
        a = np.asarray(action, dtype=np.float64).reshape(3)
        a = np.where(np.isfinite(a), a, 0.0)
        a = np.clip(a, -1.0, 1.0)
        if not self.reverse_allowed:
            a[0] = max(a[0], 0.0)
        if self.vy_mode == "none":
            a[1] = 0.0
        return a * self.limits

    def to_normalised(self, physical: np.ndarray) -> np.ndarray:
        """Physical (vx, vy, omega) -> normalised action in [-1, 1]^3."""
        limits = self.limits
        a = np.divide(np.asarray(physical, dtype=np.float64).reshape(3), limits, out=np.zeros(3), where=limits > 0)
        if self.vy_mode == "none":
            a[1] = 0.0
        return np.clip(a, -1.0, 1.0)


# Unitree G1: 1.32 m tall, ~0.45 m shoulder width, head camera ~1.2 m. Walking speed is limited to a
# conservative 1.0 m/s forward, 0.5 m/s sideways and 1.0 rad/s yaw (the locomotion policy's range).
# Each record lists: the action channels; velocity limits (m/s, m/s, rad/s); their accelerations; the body;
# the camera rig; then the rig's visual motion (gait or banking).
G1_EMBODIMENT = Embodiment(
    name=G1, vy_mode="lateral", reverse_allowed=True,
    vx_max=1.0, vy_max=0.5, omega_max=1.0,
    accel_max=1.5, vy_accel_max=1.0, omega_accel_max=3.0,
    radius=0.25, body_height=1.32, mass=35.0, servo_tau=0.12,
    camera_height=1.2, camera_pitch_deg=-12.0, fovy_deg=75.0,
    step_length=0.45, bob_amplitude=0.025, sway_amplitude=0.03, roll_sway_deg=1.5,
)

# Small indoor differential-drive base (TurtleBot-class scaled up): no lateral motion, gentle accelerations.
WHEELED_EMBODIMENT = Embodiment(
    name=WHEELED, vy_mode="none", reverse_allowed=True,
    vx_max=0.8, vy_max=0.0, omega_max=1.5,  # vy is ignored for a differential drive
    accel_max=0.8, vy_accel_max=0.0, omega_accel_max=3.0,
    radius=0.25, body_height=0.45, mass=20.0, servo_tau=0.15,
    camera_height=0.4, camera_pitch_deg=-3.0, fovy_deg=75.0,
)

# Indoor quadrotor: forward + yaw in the plane, the second channel is the climb rate; banks into turns.
DRONE_EMBODIMENT = Embodiment(
    name=DRONE, vy_mode="climb", reverse_allowed=True,
    vx_max=1.5, vy_max=0.6, omega_max=1.2,  # vy: m/s climb (+) / descent (-)
    accel_max=2.0, vy_accel_max=1.2, omega_accel_max=4.0,
    radius=0.22, body_height=0.12, mass=1.5, servo_tau=0.2,
    camera_height=1.2, camera_pitch_deg=-8.0, fovy_deg=85.0,
    bank_gain=0.35, pitch_gain=0.06, max_tilt_deg=25.0, z_min=0.5, z_max=2.4,
)

EMBODIMENTS: dict[str, Embodiment] = {e.name: e for e in (G1_EMBODIMENT, WHEELED_EMBODIMENT, DRONE_EMBODIMENT)}


def get_embodiment(name: str) -> Embodiment:
    """Look an embodiment up by name ("g1", "wheeled", "drone")."""
    try:
        return EMBODIMENTS[name]
    except KeyError as err:
        raise ValueError(f"Unknown embodiment {name!r}; known: {sorted(EMBODIMENTS)}") from err
