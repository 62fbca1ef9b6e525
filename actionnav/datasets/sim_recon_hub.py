"""A local copy in the Hub port's layout (`lerobot/berkeley_gnm_recon`) made from RECON-layout HDF5 files.

    python -m actionnav.datasets.sim_recon_hub --src data/sim_recon_hdf5 --out data/recon_hub_copy [--limit 20]
    python -m actionnav.datasets.recon_hub --src data/recon_hub_copy --out data/recon_hub

Nothing here can download the Hub dataset, so this writes what `recon_hub` expects of it, from the corpus
`sim_recon` makes (or the real release): a LeRobotDataset at the files' 3 fps with one 120x160 camera
`observation.images.image`, `observation.state` = (x, y, yaw) and `action` = (forward, lateral) metres per
step in the robot's frame, all named `motor_*`, and empty task strings. One HDF5 file is one episode.
The copy is written whole and moved into place, so an interrupted run leaves no half dataset.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import cv2
import h5py
import numpy as np

from actionnav.datasets.convert_common import decode_image_bytes
from actionnav.datasets.convert_recon import IMAGES, POSITION, YAW, find_sources

HUB_FPS = 3
HUB_HW = (120, 160)


def _motor(n: int) -> list[str]:
    return [f"motor_{i}" for i in range(n)]


def hub_features() -> dict[str, dict]:
    return {"observation.images.image": {"dtype": "video", "shape": (*HUB_HW, 3), "names": ["height", "width", "channel"]},
            "observation.state": {"dtype": "float32", "shape": (3,), "names": _motor(3)},
            "action": {"dtype": "float32", "shape": (2,), "names": _motor(2)}}


def episode_rows(path: Path) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """(state (N, 3) x, y, yaw; action (N, 2) body-frame metres to the next sample; frames at 120x160)."""
    with h5py.File(path, "r") as f:
        xy = np.asarray(f[POSITION][()], np.float64)[:, :2]
        yaw = np.asarray(f[YAW][()], np.float64).reshape(-1)
        frames = [cv2.resize(decode_image_bytes(f[IMAGES][i], f"{path.name} {IMAGES}[{i}]"), HUB_HW[::-1], interpolation=cv2.INTER_AREA)
                  for i in range(len(f[IMAGES]))]
    step = np.diff(xy, axis=0, append=xy[-1:])  # the last sample does not move
    c, s = np.cos(yaw), np.sin(yaw)
    action = np.stack([c * step[:, 0] + s * step[:, 1], -s * step[:, 0] + c * step[:, 1]], axis=1)
    return np.column_stack([xy, yaw]), action, frames


def write_hub_copy(src: Path, out: Path, limit: int | None = None) -> int:
    """Write the copy of `src`'s HDF5 files (the first `limit`) into `out`; returns its episode count."""
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets import LeRobotDataset

    if out.exists():
        raise FileExistsError(f"{out} exists; remove it or pass another --out")
    tmp = out.with_name(f".{out.name}.partial")
    shutil.rmtree(tmp, ignore_errors=True)
    files = find_sources(src)[:limit]
    ds = LeRobotDataset.create("lerobot/berkeley_gnm_recon", fps=HUB_FPS, features=hub_features(), root=tmp,
                               robot_type="jackal", use_videos=True, video_backend="pyav",
                               rgb_encoder=RGBEncoderConfig(vcodec="libsvtav1"))
    try:
        for path in files:
            state, action, frames = episode_rows(path)
            for st, act, img in zip(state, action, frames, strict=True):
                ds.add_frame({"observation.images.image": img, "observation.state": st.astype(np.float32),
                              "action": act.astype(np.float32), "task": ""})
            ds.save_episode(parallel_encoding=False)
    finally:
        ds.finalize()
    tmp.rename(out)
    return len(files)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--src", type=Path, required=True, help="folder of RECON-layout HDF5 files")
    ap.add_argument("--out", type=Path, required=True, help="the copy's LeRobotDataset root (must not exist)")
    ap.add_argument("--limit", type=int, default=None, help="only the first N files")
    a = ap.parse_args(argv)
    try:
        n = write_hub_copy(a.src, a.out, a.limit)
    except (FileExistsError, FileNotFoundError) as err:
        ap.error(str(err))
    print(f"{n} episodes in the Hub port's layout -> {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
