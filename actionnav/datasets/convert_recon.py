"""RECON (Clearpath Jackal, HDF5 per recording) -> LeRobotDataset in the Action Agent schema.

    python -m actionnav.datasets.convert_recon --src DIR_OF_HDF5 --out DIR [--fps 10] [--workers N]

Each HDF5 file is decoded and resampled in a worker; the main process writes episodes through
`ResumableDatasetWriter`, so an interrupted run resumes where its last commit ended.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from actionnav.datasets.convert_common import (
    ResampleSpec, SourceError, SourceResult, VelocityLimits, add_common_args, build_episode,
    convert_sources, decode_image_bytes, print_summary, segments, split_points,
)

IMAGES = "images/rgb_left"
POSITION = "jackal/position"
YAW = "jackal/yaw"
CMD_LINEAR = "commands/linear_velocity"
CMD_ANGULAR = "commands/angular_velocity"
COLLISION = "collision/any"
TIMESTAMP_KEYS = ("timestamps", "timestamp", "time")  # seconds; none in the public release we know of

# Clearpath Jackal: 2.0 m/s top speed (spec sheet), 4.0 rad/s yaw-rate limit of its stock diff-drive
# controller; no lateral motion. RECON drives at ~0.5-1.5 m/s, so its actions sit well inside [-1, 1].
JACKAL_LIMITS = VelocityLimits(vx_max=2.0, vy_max=0.0, omega_max=4.0)
DEFAULT_SOURCE_RATE = 3.0  # Hz; the rate of the Open X-Embodiment port of RECON. Override with --source-rate.
DEFAULT_INSTRUCTION = "Drive forward through the environment and avoid obstacles."


@dataclass(frozen=True)
class ReconJob:
    path: str
    source: str  # path relative to --src, the key in the ledger and the side-car
    spec: ResampleSpec
    limits: VelocityLimits
    instruction: str
    source_rate: float
    max_gap_factor: float
    max_jump_speed: float


def _read(f: h5py.File, key: str) -> np.ndarray:
    try:
        return np.asarray(f[key][()])
    except (OSError, RuntimeError, ValueError) as e:
        raise SourceError(f"cannot read {key} ({type(e).__name__}: {e})") from e


def _frame_loader(images: h5py.Dataset):
    """Frames as vlen JPEG/PNG bytes (the RECON release) or a raw (N, H, W, 3) uint8 array."""

    def load(i: int) -> np.ndarray:
        try:
            item = images[i]
        except (OSError, RuntimeError, ValueError) as e:
            raise SourceError(f"cannot read {IMAGES}[{i}] ({type(e).__name__}: {e})") from e
        if images.ndim == 4:  # raw pixels: dtype and range are checked where the frame is squared
            return np.asarray(item)
        return decode_image_bytes(np.asarray(item, dtype=np.uint8), f"{IMAGES}[{i}]")

    return load


def _timestamps(f: h5py.File, n: int, source_rate: float) -> tuple[np.ndarray, str]:
    for key in TIMESTAMP_KEYS:
        if key in f and isinstance(f[key], h5py.Dataset) and f[key].shape[:1] == (n,):
            t = _read(f, key).astype(np.float64).reshape(n)
            if np.median(np.diff(t)) > 1e3:
                t = t * 1e-9  # nanosecond ROS stamps
            if not np.all(np.diff(t) > 0):
                raise SourceError(f"{key} is not strictly increasing")
            return t - t[0], f"timestamps from '{key}'"
    return np.arange(n, dtype=np.float64) / source_rate, f"fixed source rate {source_rate} Hz"


def convert_recon_file(job: ReconJob) -> SourceResult:
    """One RECON HDF5 file -> its episodes, or an error naming what is wrong (never raises)."""
    result = SourceResult(source=job.source)
    try:
        try:
            f = h5py.File(job.path, "r")
        except OSError as e:
            raise SourceError(f"not a readable HDF5 file (corrupt or truncated?): {e}") from e
        with f:
            missing = [k for k in (IMAGES, POSITION, YAW) if k not in f]
            if missing:
                raise SourceError(f"missing required dataset(s) {', '.join(missing)}")
            n = int(f[IMAGES].shape[0])
            position = _read(f, POSITION).astype(np.float64)
            yaw = _read(f, YAW).astype(np.float64).reshape(-1)
            if position.ndim != 2 or position.shape[1] not in (2, 3):
                raise SourceError(f"{POSITION} has shape {position.shape}, expected (N, 3)")
            lengths = {IMAGES: n, POSITION: len(position), YAW: len(yaw)}
            has_cmd = CMD_LINEAR in f and CMD_ANGULAR in f
            if has_cmd:
                lin = _read(f, CMD_LINEAR).astype(np.float64).reshape(-1)
                ang = _read(f, CMD_ANGULAR).astype(np.float64).reshape(-1)
                lengths |= {CMD_LINEAR: len(lin), CMD_ANGULAR: len(ang)}
            collision = None
            if COLLISION in f:
                collision = _read(f, COLLISION).astype(bool).reshape(-1)
                lengths[COLLISION] = len(collision)
            if len(set(lengths.values())) != 1:
                raise SourceError(f"datasets differ in length: {lengths}")
            if n < 2:
                raise SourceError(f"only {n} sample(s)")
            t, clock = _timestamps(f, n, job.source_rate)
            z = position[:, 2] if position.shape[1] == 3 else np.zeros(n)
            pose = np.stack([position[:, 0], position[:, 1], z, yaw], axis=1)
            velocities = None
            if has_cmd:
                velocities = np.stack([lin, np.zeros(n), ang], axis=1)  # a Jackal cannot strafe
            else:
                result.notes.append("no commands/*: velocities computed from odometry")
            bad = ~np.isfinite(pose).all(axis=1)
            if velocities is not None:
                bad |= ~np.isfinite(velocities).all(axis=1)
            if bad.any():
                result.notes.append(f"{int(bad.sum())} samples with non-finite odometry/commands dropped")
            drop = bad | (collision if collision is not None else False)
            period = float(np.median(np.diff(t)))
            starts = split_points(t, np.where(bad[:, None], 0.0, pose[:, :2]), job.max_gap_factor * period,
                                  job.max_jump_speed)
            load = _frame_loader(f[IMAGES])
            for k, (a, b) in enumerate(segments(n, starts, drop)):
                if b - a < 2:
                    result.notes.append(f"segment {k} [{a}:{b}) has <2 samples, dropped")
                    continue
                episode, clipped = build_episode(
                    t[a:b], pose[a:b], None if velocities is None else velocities[a:b],
                    lambda i, a=a: load(a + i), job.spec, job.limits, job.instruction, lateral=False,
                    info={"segment": k, "clock": clock,
                          "velocity_source": "commands" if has_cmd else "odometry"}, offset=a,
                )
                if episode is None:
                    result.notes.append(f"segment {k} [{a}:{b}) shorter than {job.spec.min_frames} frames, dropped")
                    continue
                result.episodes.append(episode)
                result.clipped_actions += clipped
    except SourceError as e:
        result.episodes, result.error = [], str(e)
    except Exception as e:  # noqa: BLE001 - one bad file must not stop a batch of thousands
        result.episodes, result.error = [], f"unexpected {type(e).__name__}: {e}"
    return result


def find_sources(src: Path) -> list[Path]:
    files = sorted(p for p in src.rglob("*") if p.suffix.lower() in (".h5", ".hdf5") and p.is_file())
    if not files:
        raise FileNotFoundError(f"no .h5/.hdf5 files under {src}")
    return files


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--src", required=True, help="directory of RECON .h5/.hdf5 files (searched recursively)")
    add_common_args(p, default_repo_id="local/recon")
    p.add_argument("--instruction", default=DEFAULT_INSTRUCTION, help="task string of every episode")
    p.add_argument("--source-rate", type=float, default=DEFAULT_SOURCE_RATE,
                   help="Hz, used when a file has no timestamps dataset")
    p.add_argument("--max-gap-factor", type=float, default=1.5,
                   help="split where consecutive samples are further apart than this many median periods")
    p.add_argument("--vx-max", type=float, default=JACKAL_LIMITS.vx_max, help="m/s for action 1.0")
    p.add_argument("--omega-max", type=float, default=JACKAL_LIMITS.omega_max, help="rad/s for action 1.0")
    p.add_argument("--max-jump-speed", type=float, default=None,
                   help="m/s; faster odometry steps count as a gap (default 2 x --vx-max)")
    return p


def main(argv: list[str] | None = None) -> int:
    # Imported here, not at module level: spawned workers import this module and need no LeRobot.
    from actionnav.datasets.writer import ConversionOptions, ResumableDatasetWriter

    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints a config banner per episode otherwise
    src, out = Path(args.src), Path(args.out)
    limits = VelocityLimits(args.vx_max, 0.0, args.omega_max)
    spec = ResampleSpec(fps=args.fps, resize=args.resize, min_frames=args.min_frames)
    files = find_sources(src)[: args.limit]
    options = ConversionOptions(
        converter="recon", repo_id=args.repo_id, fps=args.fps, robot_type="jackal", embodiment="jackal",
        limits=limits, vcodec=args.vcodec, split=args.split, checkpoint_every=args.checkpoint_every,
        extra={"resize": args.resize, "source_rate": args.source_rate, "instruction": args.instruction,
               "min_frames": args.min_frames, "max_gap_factor": args.max_gap_factor,
               "max_jump_speed": args.max_jump_speed,
               "frames": "nearest source frame", "commands": "zero-order hold", "pose": "linear"},
    )
    with ResumableDatasetWriter(out, options) as writer:
        jobs = [
            ReconJob(str(p), p.relative_to(src).as_posix(), spec, limits, args.instruction, args.source_rate,
                     args.max_gap_factor, args.max_jump_speed or 2.0 * args.vx_max)
            for p in files
        ]
        convert_sources(writer, jobs, lambda j: j.source, convert_recon_file, args.workers, "RECON", "file")
    return print_summary(writer)


if __name__ == "__main__":
    sys.exit(main())
