"""Pieces every converter shares: limits, resampling, episode splitting, frame resizing, workers.

Converters turn one source recording into zero or more `Episode`s in a worker process; only the main
process writes the LeRobotDataset (see `writer.py`). Everything here is pure and deterministic so a
resumed run recomputes exactly the episodes an interrupted one would have produced.
"""

from __future__ import annotations

import argparse
import collections
import concurrent.futures
import multiprocessing
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any, Literal

import cv2
import numpy as np

from actionnav import schema
from actionnav.geometry import wrap_angle

ResizeMode = Literal["crop", "letterbox"]


@dataclass(frozen=True)
class VelocityLimits:
    """Physical limits of one embodiment; action = velocity / limit, clipped to [-1, 1].

    A limit of 0 means the embodiment cannot move along that axis (e.g. lateral motion of a
    differential-drive robot): its normalised action is always 0.
    """

    vx_max: float  # m/s
    vy_max: float  # m/s
    omega_max: float  # rad/s

    def as_array(self) -> np.ndarray:
        return np.array([self.vx_max, self.vy_max, self.omega_max], dtype=np.float64)

    def to_json(self) -> dict[str, Any]:
        return {
            "x.vel": {"max": self.vx_max, "unit": "m/s"},
            "y.vel": {"max": self.vy_max, "unit": "m/s"},
            "theta.vel": {"max": self.omega_max, "unit": "rad/s"},
            "note": "physical = action * max (actions were clipped to [-1, 1])",
        }


def normalise_velocities(velocities: np.ndarray, limits: VelocityLimits) -> tuple[np.ndarray, int]:
    """(T, 3) physical velocities -> (T, 3) float32 actions in [-1, 1] and the number of clipped values."""
    lim = limits.as_array()
    safe = np.where(lim > 0, lim, 1.0)
    scaled = np.where(lim > 0, velocities / safe, 0.0)
    clipped = int(np.count_nonzero(np.abs(scaled) > 1.0 + 1e-6))
    return np.clip(scaled, -1.0, 1.0).astype(np.float32), clipped


@dataclass
class Episode:
    """One contiguous, resampled segment ready to be written (frames already 224x224 RGB uint8)."""

    frames: np.ndarray  # (T, S, S, 3) uint8
    state: np.ndarray  # (T, 4) float32 [x, y, z, yaw]
    action: np.ndarray  # (T, 3) float32 in [-1, 1]
    task: str
    info: dict[str, Any] = field(default_factory=dict)  # provenance stored in the side-car

    def __len__(self) -> int:
        return int(self.frames.shape[0])


@dataclass
class SourceResult:
    """What a worker made of one source: episodes, or the reason the whole source was skipped."""

    source: str
    episodes: list[Episode] = field(default_factory=list)
    error: str | None = None
    notes: list[str] = field(default_factory=list)  # non-fatal: dropped segments, clipped actions
    clipped_actions: int = 0


class SourceError(ValueError):
    """A source file is malformed; the message says what is wrong (the caller adds the file name)."""


# ---------------------------------------------------------------------------------------------
# Geometry and time


def velocities_from_poses(xy: np.ndarray, yaw: np.ndarray, dt: float, lateral: bool) -> np.ndarray:
    """Body-frame (vx, vy, omega) from world poses by forward differences; the last step repeats.

    Forward differences make action t the command that moves the robot from pose t to pose t+1,
    the same convention as a recorded command stream.
    """
    n = xy.shape[0]
    if n < 2:
        return np.zeros((n, 3), dtype=np.float64)
    d = np.diff(xy, axis=0)
    c, s = np.cos(yaw[:-1]), np.sin(yaw[:-1])
    vx = (c * d[:, 0] + s * d[:, 1]) / dt
    vy = (-s * d[:, 0] + c * d[:, 1]) / dt if lateral else np.zeros_like(vx)
    om = wrap_angle(np.diff(yaw)) / dt
    v = np.stack([vx, vy, om], axis=1)
    return np.concatenate([v, v[-1:]], axis=0)


def output_times(t_start: float, t_end: float, fps: float) -> np.ndarray:
    """Output sample times t_start + k/fps that fall inside [t_start, t_end]."""
    count = int(np.floor((t_end - t_start) * fps + 1e-6)) + 1
    return t_start + np.arange(count, dtype=np.float64) / fps


def nearest_index(t_src: np.ndarray, t_out: np.ndarray) -> np.ndarray:
    """Index of the source sample closest in time to each output time (ties go to the earlier one)."""
    right = np.clip(np.searchsorted(t_src, t_out, side="left"), 1, len(t_src) - 1)
    left = right - 1
    choose_right = np.abs(t_src[right] - t_out) < np.abs(t_out - t_src[left])
    return np.where(choose_right, right, left) if len(t_src) > 1 else np.zeros_like(t_out, dtype=int)


def hold_index(t_src: np.ndarray, t_out: np.ndarray) -> np.ndarray:
    """Index of the latest source sample at or before each output time (zero-order hold)."""
    return np.clip(np.searchsorted(t_src, t_out + 1e-9, side="right") - 1, 0, len(t_src) - 1)


def interp_pose(t_src: np.ndarray, pose: np.ndarray, t_out: np.ndarray) -> np.ndarray:
    """Linear interpolation of (N, 4) [x, y, z, yaw] poses; yaw is unwrapped first, rewrapped after."""
    unwrapped = pose.copy()
    unwrapped[:, 3] = np.unwrap(pose[:, 3])
    out = np.stack([np.interp(t_out, t_src, unwrapped[:, i]) for i in range(4)], axis=1)
    out[:, 3] = wrap_angle(out[:, 3])
    return out


def split_points(
    t: np.ndarray, xy: np.ndarray | None, max_gap_s: float, max_speed: float | None
) -> np.ndarray:
    """Indices i where a new segment starts at sample i (a timing gap or an odometry jump before it)."""
    dt = np.diff(t)
    breaks = dt > max_gap_s
    if xy is not None and max_speed is not None and len(xy) > 1:
        step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        breaks |= step > max_speed * np.maximum(dt, 1e-9)
    return np.flatnonzero(breaks) + 1


def segments(n: int, starts: np.ndarray, drop: np.ndarray | None = None) -> list[tuple[int, int]]:
    """Half-open [a, b) runs of samples, cut at `starts` and with `drop` samples (e.g. collisions) removed."""
    keep = np.ones(n, dtype=bool) if drop is None else ~drop.astype(bool)
    cut = np.zeros(n, dtype=bool)
    cut[starts[(starts > 0) & (starts < n)]] = True
    runs: list[tuple[int, int]] = []
    a: int | None = None
    for i in range(n):
        if a is not None and (cut[i] or not keep[i]):
            runs.append((a, i))
            a = None
        if keep[i] and a is None:
            a = i
    if a is not None:
        runs.append((a, n))
    return runs


# ---------------------------------------------------------------------------------------------
# Frames


def as_rgb_uint8(frame: np.ndarray, what: str = "frame") -> np.ndarray:
    """One source frame -> (H, W, 3) uint8, by one rule for every converter.

    uint8 is taken as it is; floats in [0, 1] are scaled by 255 and floats in [0, 255] rounded (anything
    else, or a non-finite value, is refused); grey (H, W) or (H, W, 1) frames are repeated to RGB and an
    alpha channel is dropped. Channel-first frames and other integer types are refused, naming the fix.
    """
    a = np.asarray(frame)
    if a.ndim == 3 and a.shape[0] in (1, 3, 4) and a.shape[-1] not in (1, 3, 4):
        raise SourceError(f"{what} is channel-first {a.shape}; store frames as (H, W, 3)")
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] not in (1, 3, 4):
        raise SourceError(f"expected an RGB frame (H, W, 3) (or grey / RGBA), {what} has shape {a.shape}")
    a = np.repeat(a, 3, axis=2) if a.shape[2] == 1 else a[..., :3]
    if a.dtype == np.uint8:
        return np.ascontiguousarray(a)
    if not np.issubdtype(a.dtype, np.floating):
        raise SourceError(f"{what} has dtype {a.dtype}; give uint8 (0..255) or float (0..1) frames")
    if not np.isfinite(a).all():
        raise SourceError(f"{what} holds NaN or infinite pixel values")
    lo, hi = float(a.min()), float(a.max())
    if lo < 0.0 or hi > 255.0:
        raise SourceError(f"{what} has float pixels in [{lo:.3g}, {hi:.3g}]; expected [0, 1] or [0, 255]")
    return np.rint(a * 255.0 if hi <= 1.0 else a).astype(np.uint8)


def square_frame(rgb: np.ndarray, size: int, mode: ResizeMode) -> np.ndarray:
    """Resize an RGB frame to (size, size, 3).

    "crop" (default) keeps the centre square: no black bars for the policy to latch onto, at the cost
    of the image sides. "letterbox" keeps the whole field of view and pads with black.
    """
    rgb = as_rgb_uint8(rgb)
    h, w = rgb.shape[:2]
    if mode == "crop":
        side = min(h, w)
        y0, x0 = (h - side) // 2, (w - side) // 2
        crop = rgb[y0 : y0 + side, x0 : x0 + side]
        interp = cv2.INTER_AREA if side > size else cv2.INTER_LINEAR
        return cv2.resize(crop, (size, size), interpolation=interp)
    scale = size / max(h, w)
    nh, nw = max(1, round(h * scale)), max(1, round(w * scale))
    small = cv2.resize(rgb, (nw, nh), interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    out = np.zeros((size, size, 3), dtype=np.uint8)
    y0, x0 = (size - nh) // 2, (size - nw) // 2
    out[y0 : y0 + nh, x0 : x0 + nw] = small
    return out


def decode_image_bytes(data: bytes | np.ndarray, what: str) -> np.ndarray:
    """Encoded image bytes (JPEG/PNG) -> RGB uint8; raises SourceError naming `what` when undecodable."""
    buf = np.frombuffer(bytes(data), dtype=np.uint8) if not isinstance(data, np.ndarray) else data
    if buf.size == 0:
        raise SourceError(f"{what} is empty")
    bgr = cv2.imdecode(buf.astype(np.uint8, copy=False), cv2.IMREAD_COLOR)
    if bgr is None:
        raise SourceError(f"{what} is not a decodable image ({buf.size} bytes)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


# ---------------------------------------------------------------------------------------------
# Assembling an episode from a time-stamped source segment


@dataclass(frozen=True)
class ResampleSpec:
    fps: float
    image_size: int = schema.IMAGE_SIZE
    resize: ResizeMode = "crop"
    min_frames: int = 5


def build_episode(
    t: np.ndarray,
    pose: np.ndarray,
    velocities: np.ndarray | None,
    load_frame: Callable[[int], np.ndarray],
    spec: ResampleSpec,
    limits: VelocityLimits,
    task: str,
    lateral: bool,
    info: dict[str, Any],
    offset: int = 0,
) -> tuple[Episode | None, int]:
    """Resample one contiguous segment to `spec.fps`; returns (episode or None if too short, clipped count).

    Frames: nearest source frame. Pose: linear interpolation. Commands: zero-order hold (a command
    stays in force until the next one). Without commands, velocities come from the resampled poses,
    so they are consistent with the output rate. `offset` is the segment's first index in its source
    recording; frame i of the segment is `load_frame(i)`.
    """
    t_out = output_times(float(t[0]), float(t[-1]), spec.fps)
    if len(t_out) < spec.min_frames:
        return None, 0
    state = interp_pose(t, pose, t_out)
    if velocities is None:
        vel = velocities_from_poses(state[:, :2], state[:, 3], 1.0 / spec.fps, lateral)
    else:
        vel = velocities[hold_index(t, t_out)]
    action, clipped = normalise_velocities(vel, limits)
    idx = nearest_index(t, t_out)
    frames = np.stack([square_frame(load_frame(int(i)), spec.image_size, spec.resize) for i in idx])
    info = {**info, "source_start_s": round(float(t[0]), 6), "source_frames": [offset + int(idx[0]), offset + int(idx[-1])]}
    return Episode(frames, state.astype(np.float32), action, task, info), clipped


# ---------------------------------------------------------------------------------------------
# Parallel map with bounded memory


def ordered_map(
    fn: Callable[[Any], SourceResult], items: Iterable[Any], workers: int
) -> Iterator[SourceResult]:
    """`map(fn, items)` in input order, on `workers` processes with at most 2 results in flight each.

    Results hold decoded frames, so an unbounded pool would buffer the whole dataset in RAM while
    the (slower) video encoder in the main process catches up. `workers <= 1` runs inline.
    """
    if workers <= 1:
        for item in items:
            yield fn(item)
        return
    ctx = multiprocessing.get_context("spawn")  # h5py/cv2 state must not be forked mid-use
    with concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        pending: collections.deque[concurrent.futures.Future[SourceResult]] = collections.deque()
        for item in items:
            pending.append(pool.submit(fn, item))
            if len(pending) >= 2 * workers:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()


def convert_sources(writer: Any, jobs: list[Any], source_of: Callable[[Any], str],
                    convert: Callable[[Any], SourceResult], workers: int, desc: str, unit: str) -> None:
    """Convert every job not yet in the writer's ledger, with a progress bar; report each skip."""
    import sys

    from tqdm import tqdm

    todo = [j for j in jobs if not writer.is_done(source_of(j))]
    writer.summary.sources_already_done = len(jobs) - len(todo)
    with tqdm(total=len(jobs), initial=len(jobs) - len(todo), desc=desc, unit=unit) as bar:
        for result in ordered_map(convert, todo, workers):
            writer.write(result)
            bar.update(1)
            if result.error:
                tqdm.write(f"SKIPPED {result.source}: {result.error}", file=sys.stderr)


def print_summary(writer: Any) -> int:
    """The closed writer's summary on stdout, and where its JSON lies; the command's exit status."""
    print(writer.summary.render())
    print(f"summary: {writer.summary_path}")
    return 0


# ---------------------------------------------------------------------------------------------
# CLI pieces


def add_common_args(parser: argparse.ArgumentParser, default_repo_id: str) -> None:
    parser.add_argument("--out", required=True, help="output LeRobotDataset root (created or resumed)")
    parser.add_argument("--repo-id", default=default_repo_id, help="repo_id stored in the dataset")
    parser.add_argument("--fps", type=int, default=schema.FPS, help="output frame rate")
    parser.add_argument("--workers", type=int, default=0, help="decode/resample processes (0 = inline)")
    parser.add_argument("--resize", choices=["crop", "letterbox"], default="crop")
    parser.add_argument("--min-frames", type=int, default=5, help="drop shorter segments (output frames)")
    parser.add_argument("--split", default=None, help="split name recorded for every episode (e.g. train)")
    parser.add_argument("--checkpoint-every", type=int, default=50, help="source files per durable commit")
    parser.add_argument("--vcodec", default="libsvtav1", help="video codec (LeRobot's default is libsvtav1)")
    parser.add_argument("--limit", type=int, default=None, help="convert only the first N source files")
