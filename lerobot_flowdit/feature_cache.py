"""Frozen-feature cache: DINOv2 features of every frame and CLIP features of every task, stored once.

The encoders are frozen, so their outputs on a dataset never change; computing them once and reading
them back during training removes most of the cost of a training step on CPUs and small GPUs.

Layout, beside the dataset: `<root>/feature_cache/<key>/{manifest.json, features.safetensors}`. The key
hashes the backbone identities, the preprocessing and the dataset's metadata files, so a change of
any of them selects a different entry. An entry is built in a temporary folder and renamed into place
only when complete, so a crash never leaves a half-written entry that would be trusted.

    python -m lerobot_flowdit.feature_cache --root data/g1_sim --vision-backbone ... --text-encoder ...
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import os
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file
from torch import Tensor
from tqdm import tqdm

from actionnav import schema

CACHE_DIR = "feature_cache"
CACHE_FORMAT = 1  # bump when the preprocessing or the file layout changes
CAMERAS = (schema.REFERENCE_IMAGE, schema.LIVE_IMAGE)
log = logging.getLogger(__name__)


def _digest_files(paths: list[Path]) -> str:
    h = hashlib.sha256()
    for path in sorted(paths):
        h.update(str(path.name).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def dataset_fingerprint(root: Path) -> str:
    """Hash of the dataset's metadata (info, tasks, episodes): any re-recording or edit changes it."""
    meta = root / "meta"
    files = [meta / "info.json", *meta.glob("tasks*.parquet"), *(meta / "episodes").rglob("*.parquet")]
    return _digest_files([f for f in files if f.is_file()])


def model_identity(name: str) -> str:
    """A Hub name stands for itself; a local folder is identified by its config and weight files."""
    path = Path(name)
    if not path.is_dir():
        return name
    files = [p for p in path.iterdir() if p.suffix in {".json", ".safetensors", ".bin"}]
    return f"{path.resolve()}:{_digest_files(files)[:16]}"


class HashedKey:
    """Mixin for a cache's frozen key dataclass: its entry folder, under the dataset's `folder`, is named by a
    hash of every field."""

    folder = CACHE_DIR

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:20]

    def entry(self, root: Path) -> Path:
        return root / self.folder / self.digest()


@dataclass(frozen=True)
class CacheKey(HashedKey):
    vision_backbone: str
    text_encoder: str
    image_size: int
    dataset: str
    format: int = CACHE_FORMAT

    @classmethod
    def for_dataset(cls, root: Path, vision_backbone: str, text_encoder: str, image_size: int) -> CacheKey:
        return cls(model_identity(vision_backbone), model_identity(text_encoder), image_size,
                   dataset_fingerprint(root))


def episode_window(episode_from: Tensor, episode_to: Tensor, index: Tensor, episode: Tensor,
                   offsets: tuple[int, ...]) -> Tensor:
    """Global frame indices (B, K) of `index + offsets`, clamped to each frame's episode like LeRobot's padding."""
    lo = episode_from[episode][:, None]
    hi = episode_to[episode][:, None] - 1
    idx = index[:, None] + torch.tensor(offsets, device=index.device)[None]
    return torch.maximum(torch.minimum(idx, hi), lo)


def read_manifest(root: Path, key: HashedKey) -> tuple[Path, dict] | None:
    """(entry, manifest) of `key`'s entry if it was built for `key` and completed, else None: nothing else
    is trusted."""
    entry = key.entry(root)
    try:
        manifest = json.loads((entry / "manifest.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if manifest.get("key") != asdict(key) or not manifest.get("complete"):
        return None
    return entry, manifest


def write_entry(final: Path, write: Callable[[Path], dict]) -> None:
    """Build a cache entry with `write(tmp) -> manifest` in a temporary folder, then rename it into place.

    The manifest (marked complete) is written last, and the folder only becomes `final` once whole, so
    an interrupted build leaves nothing that `load_*` would trust; the temporary folder is removed.
    """
    tmp = final.with_name(f"{final.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        manifest = write(tmp)
        (tmp / "manifest.json").write_text(json.dumps({**manifest, "complete": True}, indent=2))
        shutil.rmtree(final, ignore_errors=True)
        os.replace(tmp, final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@dataclass
class FeatureCache:
    """Per-frame features of each camera (N, Dv), per-task text features (n_tasks, Dt), episode bounds."""

    frames: dict[str, Tensor]
    tasks: Tensor
    episode_from: Tensor
    episode_to: Tensor

    def window(self, index: Tensor, episode: Tensor, offsets: tuple[int, ...]) -> Tensor:
        """Global frame indices (B, K) of the window, clamped to the episode like LeRobot's padding."""
        return episode_window(self.episode_from, self.episode_to, index, episode, offsets)

    def to(self, device: torch.device | str) -> FeatureCache:
        return FeatureCache({k: v.to(device) for k, v in self.frames.items()}, self.tasks.to(device),
                            self.episode_from.to(device), self.episode_to.to(device))


def load_cache(root: Path, key: CacheKey) -> FeatureCache | None:
    """The complete entry for `key`, or None. Entries without a matching manifest are ignored."""
    if (found := read_manifest(root, key)) is None:
        return None
    entry, manifest = found
    try:
        tensors = load_file(entry / "features.safetensors")
        cache = FeatureCache(
            frames={cam: tensors[cam] for cam in manifest["cameras"]},
            tasks=tensors["tasks"],
            episode_from=tensors["episode_from"],
            episode_to=tensors["episode_to"],
        )
    except Exception as err:  # noqa: BLE001  (safetensors raises its own error types for damaged files)
        log.warning("feature cache %s is unreadable (%s: %s): building it again", entry, type(err).__name__, err)
        return None
    problem = non_finite_rows(cache)
    if problem:
        log.warning("feature cache %s holds non-finite values (%s): building it again", entry, problem)
        return None
    return cache


def non_finite_rows(cache: FeatureCache) -> str | None:
    """'camera: episode E frame F, ...' for the first cached rows with NaN/inf features, or None."""
    for cam, feats in {**cache.frames, "task text": cache.tasks}.items():
        bad = (~torch.isfinite(feats).all(dim=-1)).nonzero().flatten()[:5].tolist()
        if bad and cam == "task text":
            return f"task text: tasks {bad}"
        if bad:
            episode = [int(torch.searchsorted(cache.episode_to, torch.tensor(i), right=True)) for i in bad]
            return f"{cam}: " + ", ".join(f"episode {e} frame {i - int(cache.episode_from[e])}"
                                          for e, i in zip(episode, bad, strict=True))
    return None


def build_cache(
    root: Path,
    repo_id: str,
    vision_backbone: str,
    text_encoder: str,
    image_size: int = schema.IMAGE_SIZE,
    batch_size: int = 32,
    max_length: int = 77,
) -> FeatureCache:
    """Encode every frame and task of the dataset at `root` and store the entry atomically."""
    from lerobot.datasets import LeRobotDataset
    from transformers import AutoTokenizer

    from lerobot_flowdit.dataset_checks import check_files
    from lerobot_flowdit.encoders import FrozenEncoders, prepare_frames

    root = Path(root)
    key = CacheKey.for_dataset(root, vision_backbone, text_encoder, image_size)
    if (found := load_cache(root, key)) is not None:
        return found
    check_files(root, repo_id)
    dataset = LeRobotDataset(repo_id, root=root)
    cameras = [c for c in CAMERAS if c in dataset.meta.features]
    encoders = FrozenEncoders(vision_backbone, text_encoder, batch_size)
    loader = torch.utils.data.DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=0)
    feats: dict[str, list[Tensor]] = {cam: [] for cam in cameras}
    for batch in tqdm(loader, desc=f"feature cache {root.name}", unit="batch"):
        for cam in cameras:
            feats[cam].append(encoders.encode_images(prepare_frames(batch[cam], image_size)))
    tokenizer = AutoTokenizer.from_pretrained(text_encoder)
    task_names = list(dataset.meta.tasks.sort_values("task_index").index)
    tokens = tokenizer(task_names, padding="max_length", truncation=True, max_length=max_length, return_tensors="pt")
    episodes = dataset.meta.episodes
    tensors = {cam: torch.cat(v).contiguous() for cam, v in feats.items()}
    tensors["tasks"] = encoders.encode_text(tokens["input_ids"], tokens["attention_mask"]).contiguous()
    tensors["episode_from"] = torch.tensor(list(episodes["dataset_from_index"]), dtype=torch.long)
    tensors["episode_to"] = torch.tensor(list(episodes["dataset_to_index"]), dtype=torch.long)

    def write(tmp: Path) -> dict:
        save_file(tensors, tmp / "features.safetensors")
        return {"key": asdict(key), "cameras": cameras, "frames": dataset.meta.total_frames}

    built = FeatureCache({cam: t for cam, t in tensors.items() if cam in cameras}, tensors["tasks"],
                         tensors["episode_from"], tensors["episode_to"])
    problem = non_finite_rows(built)
    if problem:  # the encoders gave NaN/inf: the frames themselves are at fault, caching them would train on it
        raise ValueError(f"the frozen encoders give non-finite features for {root} ({problem}); "
                         "check those frames of the dataset")
    write_entry(key.entry(root), write)
    log.info("feature cache written to %s", key.entry(root))
    cache = load_cache(root, key)
    if cache is None:
        raise OSError(f"the feature cache just written to {key.entry(root)} cannot be read back; "
                      "check the disk, delete that folder and run again")
    return cache


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, required=True, help="dataset root (folder with meta/)")
    parser.add_argument("--repo-id", default=None, help="dataset repo id (default: local/<folder name>)")
    parser.add_argument("--vision-backbone", default="facebook/dinov2-base")
    parser.add_argument("--text-encoder", default="openai/clip-vit-base-patch32")
    parser.add_argument("--image-size", type=int, default=schema.IMAGE_SIZE)
    parser.add_argument("--batch-size", type=int, default=32)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    if not (args.root / "meta" / "info.json").is_file():
        parser.error(f"--root {args.root} is not a LeRobot dataset (no meta/info.json)")
    try:
        cache = build_cache(args.root, args.repo_id or f"local/{args.root.name}", args.vision_backbone,
                            args.text_encoder, args.image_size, args.batch_size)
    except FileNotFoundError as err:
        parser.error(str(err))
    print(f"{len(cache.episode_from)} episodes, " + ", ".join(f"{k}: {tuple(v.shape)}" for k, v in cache.frames.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
