"""Reference (goal) videos for the env: from a Stage I goal-video LeRobotDataset or the expert rehearsal.

A goal-video dataset holds one episode per task; its side-car JSON (schema.SIDECAR_FILE) lists
{"episode_index", "task_id"} per episode. Frames are decoded straight from the episode's slice of the
MP4 with PyAV (explicit backend: torchcodec needs FFmpeg shared libraries that may be missing).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from actionnav.schema import REFERENCE_IMAGE, SIDECAR_FILE


def read_sidecar(root: str | Path) -> dict:
    path = Path(root) / SIDECAR_FILE
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing: a reference dataset must map episodes to task ids")
    return json.loads(path.read_text())


def episode_for_task(root: str | Path, task_id: str) -> int:
    """Episode index of `task_id` in the dataset at `root` (its side-car's mapping)."""
    for ep in read_sidecar(root)["episodes"]:
        if ep["task_id"] == task_id:
            return int(ep["episode_index"])
    raise KeyError(f"task {task_id!r} has no episode in the reference dataset {root}")


def load_episode_frames(root: str | Path, episode_index: int, key: str = REFERENCE_IMAGE) -> np.ndarray:
    """(T, H, W, 3) uint8 frames of one episode's video `key`."""
    import av
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    root = Path(root)
    meta = LeRobotDatasetMetadata("local/reference", root=root)
    ep = meta.episodes[episode_index]
    t0, t1 = float(ep[f"videos/{key}/from_timestamp"]), float(ep[f"videos/{key}/to_timestamp"])
    n_expected = int(ep["length"])
    half = 0.5 / meta.fps
    frames: list[np.ndarray] = []
    with av.open(str(root / meta.get_video_file_path(episode_index, key))) as container:
        stream = container.streams.video[0]
        for frame in container.decode(stream):
            t = float(frame.pts * stream.time_base)
            if t < t0 - half:
                continue
            if t >= t1 - half or len(frames) >= n_expected:
                break
            frames.append(frame.to_ndarray(format="rgb24"))
    if not frames:
        raise ValueError(f"no frames decoded for episode {episode_index} of {root}")
    return np.stack(frames)


def resize_frames(frames: np.ndarray, size: int) -> np.ndarray:
    """(T, H, W, 3) -> (T, size, size, 3) uint8; reference videos from Stage I need not match the camera.

    Each frame goes through the converters' one frame rule (`as_rgb_uint8`: dtype, range, grey / RGBA), so
    a float video in [0, 1] is not cast to black and a channel-first one is refused, naming the fix.
    """
    import cv2

    from actionnav.datasets.convert_common import as_rgb_uint8

    if len(frames) == 0:
        raise ValueError("the reference video has no frames: give at least one (T, H, W, 3) frame")
    rgb = [as_rgb_uint8(f, f"reference frame {i}") for i, f in enumerate(frames)]
    if rgb[0].shape[:2] == (size, size):
        return np.stack(rgb)
    return np.stack([cv2.resize(f, (size, size), interpolation=cv2.INTER_AREA) for f in rgb])


def pad_video(frames: np.ndarray, length: int) -> tuple[np.ndarray, int]:
    """Fixed-length (length, H, W, 3) video: truncated, or padded by repeating the last frame."""
    n = min(len(frames), length)
    out = np.empty((length, *frames.shape[1:]), dtype=np.uint8)
    out[:n] = frames[:n]
    out[n:] = frames[n - 1]
    return out, n
