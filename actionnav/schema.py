"""Feature names and shapes shared by the nav envs, the dataset builders and FlowDiT.

One place defines the contract so that a dataset written by any builder or converter trains the
policy, and a policy trained on it runs in the env, without renaming.
"""

from __future__ import annotations

from typing import Any

# Dataset / policy keys (LeRobot naming).
LIVE_IMAGE = "observation.images.front"  # live first-person camera frame I_t
REFERENCE_IMAGE = "observation.images.reference"  # time-aligned frame of the reference video V_goal
STATE = "observation.state"  # world pose, see STATE_NAMES
ACTION = "action"
TASK = "task"  # the natural-language instruction L

# Env observation keys (before LeRobot's `preprocess_observation` adds the `observation.` prefix).
ENV_LIVE_CAMERA = "front"  # inside obs["pixels"]
ENV_REFERENCE_CAMERA = "reference"  # inside obs["pixels"]: the reference frame of the current step (clock)
ENV_REFERENCE_WINDOW_PREFIX = "reference_plus"  # inside obs["pixels"]: reference_plus{k}, k frames ahead of "now"
ENV_REFERENCE_VIDEO = "reference_video"  # (T_ref, H, W, 3) uint8, padded with its last frame
ENV_REFERENCE_LENGTH = "reference_length"  # (1,) number of real frames in reference_video
REFERENCE_VIDEO = "observation.reference_video"  # what the policy receives: (B, T_ref, H, W, 3) float 0..255
REFERENCE_LENGTH = "observation.reference_length"  # (B, 1)
ENV_EXPERT_ACTION = "expert_action"  # (3,) the expert's command for this step (with expose_expert_action only)
EXPERT_ACTION = "observation.expert_action"  # what the nav_replay expert policy reads



def reference_window_camera(offset: int) -> str:
    """The env camera (inside obs["pixels"]) of the reference frame `offset` frames ahead of "now"."""
    return f"{ENV_REFERENCE_WINDOW_PREFIX}{int(offset)}"


def reference_window_image(offset: int) -> str:
    """Its dataset / policy key."""
    return f"observation.images.{reference_window_camera(offset)}"


# Actions are normalised velocity commands in [-1, 1]: the fraction of the embodiment's own limit
# (metres per second for x/y, radians per second for theta, see actionnav.envs.embodiments).
ACTION_NAMES = ["x.vel", "y.vel", "theta.vel"]
STATE_NAMES = ["x", "y", "z", "yaw"]  # metres, metres, metres, radians (world frame)

IMAGE_SIZE = 224
FPS = 10  # control rate: one reference frame and one command per step

# Side-car metadata written next to meta/info.json: split, embodiment, scene seeds, task ids.
SIDECAR_FILE = "meta/action_agent.json"


def dataset_features(image_size: int = IMAGE_SIZE, use_videos: bool = True) -> dict[str, dict[str, Any]]:
    """LeRobotDataset `features` for navigation episodes (the same for every builder/converter)."""
    image = {
        "dtype": "video" if use_videos else "image",
        "shape": (image_size, image_size, 3),
        "names": ["height", "width", "channels"],
    }
    return {
        LIVE_IMAGE: dict(image),
        REFERENCE_IMAGE: dict(image),
        STATE: {"dtype": "float32", "shape": (len(STATE_NAMES),), "names": list(STATE_NAMES)},
        ACTION: {"dtype": "float32", "shape": (len(ACTION_NAMES),), "names": list(ACTION_NAMES)},
    }
