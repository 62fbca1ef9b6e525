"""MP4 read/write with PyAV (H.264, yuv420p) plus the resampling the dataset needs."""

from __future__ import annotations

from pathlib import Path

import av
import numpy as np


def write_mp4(path: str | Path, frames: np.ndarray, fps: int) -> None:
    """Encode (T, H, W, 3) uint8 RGB; odd sizes are padded by one pixel (yuv420p needs even sides)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    t, h, w, _ = frames.shape
    ph, pw = h + (h % 2), w + (w % 2)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    with av.open(str(tmp), mode="w") as container:
        stream = container.add_stream("libx264", rate=int(fps))
        stream.width, stream.height, stream.pix_fmt = pw, ph, "yuv420p"
        stream.options = {"crf": "18", "preset": "veryfast"}
        for frame in frames:
            if (ph, pw) != (h, w):
                frame = np.pad(frame, ((0, ph - h), (0, pw - w), (0, 0)), mode="edge")
            for packet in stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    tmp.replace(path)


def read_mp4(path: str | Path) -> tuple[np.ndarray, int]:
    """Decode to (T, H, W, 3) uint8 RGB and the stream's frame rate."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        fps = int(round(float(stream.average_rate or stream.guessed_rate or 10)))
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(stream)]
    return np.stack(frames), fps


def resample(frames: np.ndarray, fps_in: int, fps_out: int) -> np.ndarray:
    """Nearest-frame resampling in time, keeping the first and the last frame."""
    if fps_in == fps_out or len(frames) < 2:
        return frames
    duration = (len(frames) - 1) / fps_in
    n = int(round(duration * fps_out)) + 1
    idx = np.clip(np.round(np.arange(n) * fps_in / fps_out).astype(int), 0, len(frames) - 1)
    idx[-1] = len(frames) - 1
    return frames[idx]
