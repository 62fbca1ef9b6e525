"""Frame cache: every frame of both cameras at the flow CNN's input size, uint8, memory-mapped.

The other half of the training cache (`feature_cache` holds the frozen encoders' outputs): the learned
flow CNN still needs pixels, but only at its own small size. Decoding video and resizing for every
window of every step is what a training step would otherwise spend most of its data time on; with
both caches a step reads its reference window, live frame and frozen features by frame index.

Layout, beside the dataset: `<root>/frame_cache/<key>/{manifest.json, <camera>.npy}`, one (N, 3, f, f)
uint8 array per camera in global frame order, read with `numpy.load(mmap_mode="r")`, so the operating
system's page cache, not the process, holds them. The key hashes the dataset's metadata files, the
frame sizes and the cache format; an entry is built in a temporary folder and renamed into place only
when complete (`feature_cache.write_entry`), so a crash never leaves an entry that would be trusted.

    python -m lerobot_flowdit.frame_cache --root data/g1_sim --size 64
"""

from __future__ import annotations

import argparse
import logging
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor
from tqdm import tqdm

from actionnav import schema
from lerobot_flowdit.encoders import IMAGENET_MEAN, IMAGENET_STD
from lerobot_flowdit.feature_cache import (
    CAMERAS, HashedKey, dataset_fingerprint, episode_window, read_manifest, write_entry,
)

CACHE_DIR = "frame_cache"
CACHE_FORMAT = 1  # bump when the resizing or the file layout changes
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FrameCacheKey(HashedKey):
    folder = CACHE_DIR
    size: int  # the flow CNN's input size (f)
    image_size: int  # the backbone size frames are brought to first, as at inference
    dataset: str
    format: int = CACHE_FORMAT

    @classmethod
    def for_dataset(cls, root: Path, size: int, image_size: int = schema.IMAGE_SIZE) -> FrameCacheKey:
        return cls(size, image_size, dataset_fingerprint(root))


def small_frames(frames: Tensor, size: int, image_size: int = schema.IMAGE_SIZE) -> Tensor:
    """(N, 3, H, W) in [0, 1] -> (N, 3, size, size) uint8, resized the way inference resizes.

    Inference brings a frame to the backbone size (bilinear, antialiased) and area-averages it down to
    the flow size after ImageNet normalisation; normalisation is affine per channel, so area-averaging
    first and normalising on read gives the same pixels up to uint8 rounding (< 0.01 normalised).
    """
    x = frames.float()
    if x.shape[-2:] != (image_size, image_size):
        x = F.interpolate(x, size=(image_size, image_size), mode="bilinear", align_corners=False, antialias=True)
    x = F.interpolate(x, size=(size, size), mode="area")
    return (x * 255.0).round().clamp(0, 255).to(torch.uint8)


@dataclass
class FrameCache:
    """Per-camera (N, 3, f, f) uint8 frames (memory-mapped) and each episode's global frame range."""

    frames: dict[str, np.ndarray]
    episode_from: Tensor
    episode_to: Tensor

    def window(self, index: Tensor, episode: Tensor, offsets: tuple[int, ...]) -> Tensor:
        """Global frame indices (B, K) of the window, clamped to the episode like LeRobot's padding."""
        return episode_window(self.episode_from, self.episode_to, index, episode, offsets)

    def read(self, camera: str, idx: Tensor) -> Tensor:
        """Frames at global indices `idx` (any shape) -> (*idx.shape, 3, f, f), ImageNet-normalised float."""
        flat = idx.reshape(-1).cpu().numpy()
        order = np.argsort(flat, kind="stable")  # sorted reads are sequential on a memory map
        pixels = np.empty((len(flat), *self.frames[camera].shape[1:]), dtype=np.uint8)
        pixels[order] = self.frames[camera][flat[order]]
        x = torch.from_numpy(pixels).to(idx.device).float().div_(255.0)
        mean = x.new_tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
        std = x.new_tensor(IMAGENET_STD).view(1, 3, 1, 1)
        return ((x - mean) / std).reshape(*idx.shape, *x.shape[1:])


def load_frame_cache(root: Path, key: FrameCacheKey) -> FrameCache | None:
    """The complete entry for `key`, or None. Entries without a matching manifest are ignored."""
    if (found := read_manifest(root, key)) is None:
        return None
    entry, manifest = found
    try:
        frames = {cam: np.load(entry / f"{cam}.npy", mmap_mode="r") for cam in manifest["cameras"]}
        bounds = np.load(entry / "episodes.npy")
        if any(f.shape[0] != int(bounds[-1, 1]) for f in frames.values()):
            raise ValueError(f"frame counts {[f.shape[0] for f in frames.values()]} != {int(bounds[-1, 1])}")
    except (OSError, ValueError, IndexError) as err:
        log.warning("frame cache %s is unreadable (%s): building it again", entry, err)
        return None
    return FrameCache(frames, torch.from_numpy(bounds[:, 0].copy()), torch.from_numpy(bounds[:, 1].copy()))


def _decode_file(path: Path, lo: float, hi: float) -> Iterator[np.ndarray]:
    """RGB frames (H, W, 3) of one video file whose timestamps lie in [lo, hi), in order, one at a time."""
    import av

    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        for frame in container.decode(stream):
            t = float(frame.pts * stream.time_base)
            if t >= hi:
                break
            if t >= lo:
                yield frame.to_ndarray(format="rgb24")


def _episode_frames(path: Path, spans: list[tuple[int, int, int]], lo: float, hi: float
                    ) -> Iterator[tuple[int, list[np.ndarray]]]:
    """Each episode's decoded frames, streamed: `spans` holds (first frame in the file, length, episode).

    A merged dataset keeps thousands of episodes in one file (the 1050-episode G1 build: 80k frames, 12 GB
    decoded), so only one episode's frames are held at a time."""
    todo = sorted(spans)
    at, chunk = 0, []
    for j, frame in enumerate(_decode_file(path, lo, hi)):
        if at == len(todo):
            break
        start, length, ep = todo[at]
        if j < start:
            continue
        chunk.append(frame)
        if len(chunk) == length:
            yield ep, chunk
            at, chunk = at + 1, []
            if at < len(todo) and todo[at][0] <= j:
                raise ValueError(f"{path}: episodes {ep} and {todo[at][2]} overlap in the video; "
                                 "the dataset's metadata is damaged; rebuild or re-convert the dataset")
    if at < len(todo):
        start, length, ep = todo[at]
        raise ValueError(f"{path}: episode {ep} has {length} frames but {len(chunk)} were decoded; "
                         f"the video is damaged; rebuild or re-convert the dataset")


def build_frame_cache(root: Path, repo_id: str, size: int, image_size: int = schema.IMAGE_SIZE) -> FrameCache:
    """Decode every video of the dataset at `root` once, in file order, and store the entry atomically."""
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    from lerobot_flowdit.dataset_checks import check_files

    root = Path(root)
    key = FrameCacheKey.for_dataset(root, size, image_size)
    if (found := load_frame_cache(root, key)) is not None:
        return found
    check_files(root, repo_id)
    meta = LeRobotDatasetMetadata(repo_id, root=root)
    cameras = [c for c in CAMERAS if c in meta.video_keys]
    episodes = meta.episodes
    total, half = meta.total_frames, 0.5 / meta.fps
    bounds = np.stack([np.asarray(episodes["dataset_from_index"]), np.asarray(episodes["dataset_to_index"])], axis=1)

    def write(tmp: Path) -> dict:
        for cam in cameras:
            out = np.lib.format.open_memmap(tmp / f"{cam}.npy", mode="w+", dtype=np.uint8, shape=(total, 3, size, size))
            by_file: dict[Path, list[int]] = defaultdict(list)
            for ep in range(meta.total_episodes):
                by_file[root / meta.get_video_file_path(ep, cam)].append(ep)
            for path, eps in tqdm(by_file.items(), desc=f"frame cache {root.name} {cam}", unit="file"):
                starts = {ep: float(episodes[ep][f"videos/{cam}/from_timestamp"]) for ep in eps}
                ends = [float(episodes[ep][f"videos/{cam}/to_timestamp"]) for ep in eps]
                first = min(starts.values())
                spans = [(int(round((starts[ep] - first) * meta.fps)), int(bounds[ep, 1] - bounds[ep, 0]), ep) for ep in eps]
                for ep, chunk in _episode_frames(path, spans, first - half, max(ends) - half):
                    pixels = torch.from_numpy(np.stack(chunk)).permute(0, 3, 1, 2).float().div_(255.0)
                    out[bounds[ep, 0]:bounds[ep, 1]] = small_frames(pixels, size, image_size).numpy()
            out.flush()
            del out
        np.save(tmp / "episodes.npy", bounds.astype(np.int64))
        return {"key": asdict(key), "cameras": cameras, "frames": total}

    write_entry(key.entry(root), write)
    log.info("frame cache written to %s", key.entry(root))
    cache = load_frame_cache(root, key)
    assert cache is not None
    return cache


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, required=True, help="dataset root (folder with meta/)")
    parser.add_argument("--repo-id", default=None, help="dataset repo id (default: local/<folder name>)")
    parser.add_argument("--size", type=int, default=112, help="the flow CNN's input size (--policy.flow_image_size)")
    parser.add_argument("--image-size", type=int, default=schema.IMAGE_SIZE)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    cache = build_frame_cache(args.root, args.repo_id or f"local/{args.root.name}", args.size, args.image_size)
    print(f"{len(cache.episode_from)} episodes, " + ", ".join(f"{k}: {v.shape}" for k, v in cache.frames.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
