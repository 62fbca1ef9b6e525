"""A copy of a nav dataset for state-reading baselines that see FlowDiT's reference window as cameras.

    python -m actionnav.datasets.baseline_view --src data/g1_sim --dst data/g1_sim_window --window 2,4,6,8

FlowDiT reads the reference frames t+0, t+2, ..., t+8 (its `reference_offsets`) of every step. A
camera-reading policy (LeRobot's `diffusion`, `multi_task_dit`) sees what FlowDiT sees when those frames
are cameras: `observation.images.reference_plus{k}` holds the reference column k steps ahead (the
episode's last frame past its end), the state is zero (see `datasets.zero_state`), the rest is the
source's. Evaluate such a policy with `--env.reference_window=[2,4,6,8] --env.expose_pose=false` and an
alignment (`--env.reference_alignment=thumbnail`: the same pixels-only tracker FlowDiT's closed loop uses).

The videos are decoded and encoded again (new cameras cannot be hard-linked), into a temporary folder
renamed into place when complete: an interrupted run leaves nothing that looks finished.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from actionnav import schema

VIDEO_BACKEND = "pyav"


def window_features(window: tuple[int, ...], image_size: int = schema.IMAGE_SIZE) -> dict:
    features = schema.dataset_features(image_size)
    for k in window:
        features[schema.reference_window_image(k)] = dict(features[schema.REFERENCE_IMAGE])
    return features


def _uint8(frame: torch.Tensor) -> np.ndarray:
    """(3, H, W) float 0..1 -> (H, W, 3) uint8."""
    return (frame.clamp(0, 1) * 255).round().to(torch.uint8).permute(1, 2, 0).numpy()


def build_baseline_view(src: Path, dst: Path, window: tuple[int, ...], vcodec: str = "libsvtav1") -> Path:
    """Write the view of `src` with reference cameras `window` frames ahead at `dst` (replacing one there)."""
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets import LeRobotDataset

    src, dst = Path(src).resolve(), Path(dst).resolve()
    if not (src / "meta" / "info.json").is_file():
        raise FileNotFoundError(f"{src} is not a LeRobotDataset (no meta/info.json): pass the dataset's root folder")
    if not window or any(int(k) <= 0 for k in window):
        raise ValueError(f"--window {list(window)}: give positive frame offsets, e.g. 2,4,6,8")
    if dst == src or src in dst.parents:
        raise ValueError(f"--dst {dst} must lie outside --src {src}")
    source = LeRobotDataset(f"local/{src.name}", root=src, video_backend=VIDEO_BACKEND)
    size = int(source.meta.features[schema.LIVE_IMAGE]["shape"][0])
    tmp = dst.parent / f".{dst.name}.partial"
    shutil.rmtree(tmp, ignore_errors=True)
    longest = int(max(source.meta.episodes["length"]))
    view = LeRobotDataset.create(repo_id=f"local/{dst.name}", fps=source.fps, features=window_features(window, size),
                                 root=tmp, robot_type=source.meta.robot_type, use_videos=True,
                                 video_backend=VIDEO_BACKEND, rgb_encoder=RGBEncoderConfig(vcodec=vcodec),
                                 streaming_encoding=True, encoder_queue_maxsize=longest + 1)
    zero = np.zeros(len(schema.STATE_NAMES), dtype=np.float32)
    try:
        for ep in tqdm(range(source.num_episodes), desc="baseline view", unit="ep"):
            lo = int(source.meta.episodes[ep]["dataset_from_index"])
            hi = int(source.meta.episodes[ep]["dataset_to_index"])
            items = [source[i] for i in range(lo, hi)]
            reference = [_uint8(it[schema.REFERENCE_IMAGE]) for it in items]
            for t, it in enumerate(items):
                frame = {schema.LIVE_IMAGE: _uint8(it[schema.LIVE_IMAGE]), schema.REFERENCE_IMAGE: reference[t],
                         schema.STATE: zero, schema.ACTION: it[schema.ACTION].numpy().astype(np.float32),
                         schema.TASK: it[schema.TASK]}
                for k in window:
                    frame[schema.reference_window_image(k)] = reference[min(t + k, len(items) - 1)]
                view.add_frame(frame)
            view.save_episode()
    finally:
        view.finalize()
    sidecar = src / schema.SIDECAR_FILE
    if sidecar.exists():  # splits and per-episode metadata: the episodes keep their numbers
        meta = json.loads(sidecar.read_text())
        meta["baseline_view"] = {"source": str(src), "reference_window": list(window), "state": "zeros"}
        (tmp / schema.SIDECAR_FILE).write_text(json.dumps(meta, indent=1))
    shutil.rmtree(dst, ignore_errors=True)
    tmp.rename(dst)
    return dst


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--src", type=Path, required=True, help="a nav LeRobotDataset")
    ap.add_argument("--dst", type=Path, required=True, help="where the view goes")
    ap.add_argument("--window", default="2,4,6,8", help="reference frames ahead to add as cameras")
    ap.add_argument("--vcodec", default="libsvtav1")
    a = ap.parse_args(argv)
    try:
        window = tuple(int(k) for k in a.window.split(",") if k.strip())
        print(build_baseline_view(a.src, a.dst, window, a.vcodec))
    except (ValueError, FileNotFoundError) as err:
        ap.error(str(err))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
