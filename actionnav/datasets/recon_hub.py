"""`lerobot/berkeley_gnm_recon` (a local copy of the Hub dataset) -> our schema.

    python -m actionnav.datasets.recon_hub --src LOCAL_COPY --out DIR

The Hub dataset is the Open X-Embodiment port of RECON: 3 fps, 120x160 frames, generic `motor_*`
names. A v2.1 copy is first converted with LeRobot's own `convert_dataset_v21_to_v30` (on a copy, the
source is never touched); then every episode is mapped to (vx, 0, omega) and resampled. Which numbers
mean what is an assumption about that port (see docs/datasets.md), so it is checked on the data before
anything is written and the run stops with a clear message when the layout differs.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from actionnav.datasets.convert_common import (
    ResampleSpec, SourceResult, VelocityLimits, add_common_args, build_episode, convert_sources,
    print_summary,
)
from actionnav.datasets.convert_recon import JACKAL_LIMITS
from actionnav.datasets.writer import (
    VIDEO_BACKEND,
    ConversionOptions,
    ResumableDatasetWriter,
    state_dir_for,
)

logger = logging.getLogger(__name__)

HUB_REPO_ID = "lerobot/berkeley_gnm_recon"
DEFAULT_INSTRUCTION = "Drive forward through the environment and avoid obstacles."
MIN_HEADING_AGREEMENT = 0.6  # share of moving steps whose direction matches the assumed yaw


class LayoutError(ValueError):
    """The dataset does not look like the layout this mapping assumes."""


@dataclass(frozen=True)
class HubLayout:
    image_key: str
    state_key: str
    x_index: int
    y_index: int
    yaw_index: int
    action_key: str
    mode: str  # "state": velocities from consecutive poses; "action-delta": per-step (dx, dy[, dyaw])


def ensure_v30(src: Path, work: Path, repo_id: str) -> Path:
    """Root of a v3.0 copy of `src`: `src` itself, or a converted copy under `work` (cached)."""
    info_path = src / "meta" / "info.json"
    if not info_path.exists():
        raise LayoutError(f"{src} is not a LeRobotDataset (no meta/info.json)")
    version = json.loads(info_path.read_text()).get("codebase_version")
    if version == "v3.0":
        return src
    if version != "v2.1":
        raise LayoutError(f"{src} has codebase_version {version!r}; only v2.1 (converted here) and v3.0 are handled")
    copy = work / "source_v30"
    done = copy / "meta" / "info.json"
    if done.exists() and json.loads(done.read_text()).get("codebase_version") == "v3.0":
        return copy
    from lerobot.scripts.convert_dataset_v21_to_v30 import (
        convert_dataset,  # LeRobot's own converter
    )

    shutil.rmtree(copy, ignore_errors=True)
    shutil.rmtree(copy.parent / f"{copy.name}_old", ignore_errors=True)
    shutil.copytree(src, copy)
    convert_dataset(repo_id=repo_id, root=copy, push_to_hub=False, force_conversion=True)
    shutil.rmtree(copy.parent / f"{copy.name}_old", ignore_errors=True)  # its moved-aside v2.1 copy
    return copy


def inspect_layout(meta, image_key: str | None, state_indices: tuple[int, int, int], mode: str) -> HubLayout:
    """Check the feature layout against our assumptions; raise LayoutError naming what differs."""
    cameras = list(meta.camera_keys)
    if image_key is None:
        if len(cameras) != 1:
            raise LayoutError(f"expected exactly one camera, found {cameras}; pass --image-key")
        image_key = cameras[0]
    elif image_key not in cameras:
        raise LayoutError(f"--image-key {image_key} not among cameras {cameras}")
    feats = meta.features
    state_key, action_key = "observation.state", "action"
    for key in (state_key, action_key):
        if key not in feats:
            raise LayoutError(f"feature '{key}' missing; features are {sorted(feats)}")
    state_dim = int(np.prod(feats[state_key]["shape"]))
    if max(state_indices) >= state_dim:
        raise LayoutError(f"{state_key} has {state_dim} values, cannot read indices {state_indices} as x, y, yaw")
    action_dim = int(np.prod(feats[action_key]["shape"]))
    if mode == "action-delta" and action_dim < 2:
        raise LayoutError(f"--action-mode action-delta needs >= 2 action values, {action_key} has {action_dim}")
    return HubLayout(image_key, state_key, *state_indices, action_key, mode)


def heading_agreement(xy: np.ndarray, yaw: np.ndarray) -> tuple[float, int]:
    """Share of moving steps whose displacement points along +/-45 deg of the recorded yaw."""
    d = np.diff(xy, axis=0)
    moving = np.linalg.norm(d, axis=1) > 1e-3
    if not moving.any():
        return 1.0, 0
    direction = np.arctan2(d[moving, 1], d[moving, 0])
    agree = np.cos(direction - yaw[:-1][moving]) > np.cos(np.pi / 4)
    return float(agree.mean()), int(moving.sum())


def verify_poses(episodes: list[tuple[np.ndarray, np.ndarray]], layout: HubLayout) -> None:
    """The state must be a world pose: yaw an angle, and the robot driving the way it faces."""
    xy = [e[0] for e in episodes]
    yaw = [e[1] for e in episodes]
    all_yaw = np.concatenate(yaw)
    if np.abs(all_yaw).max() > np.pi + 0.05:
        raise LayoutError(
            f"observation.state[{layout.yaw_index}] reaches {np.abs(all_yaw).max():.2f}, not a yaw in [-pi, pi]; "
            "the layout differs from [x, y, yaw] (set --state-indices)"
        )
    scores = [heading_agreement(a, b) for a, b in zip(xy, yaw, strict=True)]
    moving = sum(n for _, n in scores)
    share = sum(s * n for s, n in scores) / moving if moving else 1.0
    if share < MIN_HEADING_AGREEMENT:
        raise LayoutError(
            f"only {share:.0%} of {moving} moving steps go the way observation.state[{layout.yaw_index}] points; "
            f"it is not the world yaw of observation.state[{layout.x_index}, {layout.y_index}] "
            "(set --state-indices or --action-mode action-delta)"
        )


def _episode_arrays(ds, ep: int, layout: HubLayout) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    row = ds.meta.episodes[ep]
    start, stop = int(row["dataset_from_index"]), int(row["dataset_to_index"])
    part = ds.hf_dataset.select(range(start, stop)).with_format("numpy")
    state = np.asarray(part[layout.state_key], dtype=np.float64).reshape(stop - start, -1)
    action = np.asarray(part[layout.action_key], dtype=np.float64).reshape(stop - start, -1)
    return state, action, np.arange(start, stop), stop - start


def convert_episode(ds, ep: int, layout: HubLayout, spec: ResampleSpec, limits: VelocityLimits,
                    instruction: str | None) -> SourceResult:
    result = SourceResult(source=f"episode_{ep:06d}")
    try:
        state, action, rows, n = _episode_arrays(ds, ep, layout)
        if n < 2:
            result.error = f"only {n} frame(s)"
            return result
        fps = float(ds.meta.fps)
        t = np.arange(n) / fps
        xy = state[:, [layout.x_index, layout.y_index]]
        yaw = state[:, layout.yaw_index]
        pose = np.stack([xy[:, 0], xy[:, 1], np.zeros(n), yaw], axis=1)
        velocities = None  # "state": from the resampled poses, like RECON without commands
        if layout.mode == "action-delta":
            dyaw = action[:, 2] if action.shape[1] > 2 else np.append(np.diff(np.unwrap(yaw)), 0.0)
            velocities = np.stack([action[:, 0] * fps, np.zeros(n), dyaw * fps], axis=1)
        first = ds[int(rows[0])]
        task = instruction or str(first.get("task") or "").strip() or DEFAULT_INSTRUCTION

        def load(i: int) -> np.ndarray:
            img = ds[int(rows[i])][layout.image_key]  # (3, H, W) float in [0, 1]
            return (img.permute(1, 2, 0).numpy() * 255.0).round().clip(0, 255).astype(np.uint8)

        episode, clipped = build_episode(t, pose, velocities, load, spec, limits, task, lateral=False,
                                         info={"hub_episode_index": ep, "mode": layout.mode})
        if episode is None:
            result.notes.append(f"shorter than {spec.min_frames} frames at {spec.fps} fps, dropped")
        else:
            result.episodes.append(episode)
            result.clipped_actions = clipped
    except Exception as e:  # noqa: BLE001 - one bad episode must not stop the batch
        result.episodes, result.error = [], f"{type(e).__name__}: {e}"
    return result


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--src", required=True, help=f"local copy of {HUB_REPO_ID} (v2.1 or v3.0)")
    p.add_argument("--src-repo-id", default=HUB_REPO_ID)
    add_common_args(p, default_repo_id="local/recon_hub")
    p.add_argument("--image-key", default=None, help="camera feature (default: the only one)")
    p.add_argument("--state-indices", default="0,1,2", help="indices of x, y, yaw in observation.state")
    p.add_argument("--action-mode", choices=["state", "action-delta"], default="state")
    p.add_argument("--instruction", default=None, help="override the dataset's task strings")
    p.add_argument("--vx-max", type=float, default=JACKAL_LIMITS.vx_max)
    p.add_argument("--omega-max", type=float, default=JACKAL_LIMITS.omega_max)
    p.add_argument("--check-episodes", type=int, default=20, help="episodes used to verify the layout")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    os.environ.setdefault("SVT_LOG", "1")
    from lerobot.datasets import LeRobotDataset

    out = Path(args.out)
    work = state_dir_for(out)
    work.mkdir(parents=True, exist_ok=True)
    root = ensure_v30(Path(args.src), work, args.src_repo_id)
    ds = LeRobotDataset(args.src_repo_id, root=root, video_backend=VIDEO_BACKEND)
    indices = tuple(int(i) for i in args.state_indices.split(","))
    if len(indices) != 3:
        raise SystemExit("--state-indices needs three comma-separated integers (x, y, yaw)")
    layout = inspect_layout(ds.meta, args.image_key, indices, args.action_mode)  # type: ignore[arg-type]
    sample = [_episode_arrays(ds, e, layout)[0] for e in range(min(args.check_episodes, ds.meta.total_episodes))]
    verify_poses([(s[:, [layout.x_index, layout.y_index]], s[:, layout.yaw_index]) for s in sample], layout)

    limits = VelocityLimits(args.vx_max, 0.0, args.omega_max)
    spec = ResampleSpec(fps=args.fps, resize=args.resize, min_frames=args.min_frames)
    options = ConversionOptions(
        converter="recon-hub", repo_id=args.repo_id, fps=args.fps, robot_type="jackal", embodiment="jackal",
        limits=limits, vcodec=args.vcodec, split=args.split, checkpoint_every=args.checkpoint_every,
        extra={"source_dataset": args.src_repo_id, "source_fps": ds.meta.fps, "layout": layout.__dict__,
               "resize": args.resize},
    )
    episodes = list(range(ds.meta.total_episodes))[: args.limit]
    with ResumableDatasetWriter(out, options) as writer:
        convert_sources(writer, episodes, lambda e: f"episode_{e:06d}",
                        lambda e: convert_episode(ds, e, layout, spec, limits, args.instruction), 0, "recon-hub",
                        "episode")
    return print_summary(writer)


if __name__ == "__main__":
    sys.exit(main())
