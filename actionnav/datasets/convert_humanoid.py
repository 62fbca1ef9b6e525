"""Recorded humanoid episodes (Isaac Sim / Isaac Lab) -> LeRobotDataset in the Action Agent schema.

    python -m actionnav.datasets.convert_humanoid --src PATH --out DIR --layout {robomimic,folder}

Two input layouts (documented in docs/datasets.md): robomimic-style HDF5 (`data/demo_k/...`, one
source per demo) and plain folders (`frames/*.png` + `velocities.csv` + `instruction.txt`).
"""

from __future__ import annotations

import argparse
import csv
import logging
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import h5py
import numpy as np
from tqdm import tqdm

from actionnav.datasets.convert_common import (
    ResampleSpec, SourceError, SourceResult, VelocityLimits, add_common_args, build_episode,
    convert_sources, print_summary, segments, split_points,
)
from actionnav.geometry import wrap_angle

# Unitree G1 velocity-command ranges as commonly used for its Isaac Lab locomotion policies
# (forward 1.0 m/s, lateral 0.5 m/s, yaw 1.0 rad/s); the hardware walks faster, the policies don't.
G1_LIMITS = VelocityLimits(vx_max=1.0, vy_max=0.5, omega_max=1.0)
DEFAULT_INSTRUCTION = "Walk to the goal."
DEFAULT_SOURCE_RATE = 30.0  # Hz, robomimic files without an `fps` attribute (Isaac Sim camera rate)
POSITION_KEYS = ("root_pos_w", "root_pos", "base_pos")
YAW_KEYS = ("root_yaw", "base_yaw", "yaw")
QUAT_KEYS = ("root_quat_w", "root_quat", "base_quat")  # (w, x, y, z), Isaac Sim convention
CSV_REQUIRED = ("timestamp", "vx", "vy", "omega")
CSV_POSE = ("x", "y", "z", "yaw")


@dataclass(frozen=True)
class HumanoidSettings:
    spec: ResampleSpec
    limits: VelocityLimits
    instruction: str | None  # None: use the recording's own instruction
    source_rate: float | None  # None: robomimic `fps` attribute, else DEFAULT_SOURCE_RATE
    max_gap_factor: float
    camera_key: str | None
    position_key: str | None
    yaw_key: str | None
    quat_key: str | None


@dataclass(frozen=True)
class HumanoidJob:
    layout: str
    path: str  # HDF5 file or episode folder
    demo: str | None  # robomimic demo group name
    source: str
    settings: HumanoidSettings


# ---------------------------------------------------------------------------------------------
# Shared: poses, segmenting


def integrate_poses(t: np.ndarray, vel: np.ndarray) -> np.ndarray:
    """Dead-reckoned (N, 4) poses from body-frame velocities when a recording has no pose stream."""
    pose = np.zeros((len(t), 4))
    for i in range(1, len(t)):
        dt = t[i] - t[i - 1]
        x, y, _, yaw = pose[i - 1]
        vx, vy, om = vel[i - 1]
        pose[i] = [x + (vx * np.cos(yaw) - vy * np.sin(yaw)) * dt, y + (vx * np.sin(yaw) + vy * np.cos(yaw)) * dt,
                   0.0, wrap_angle(np.array(yaw + om * dt))]
    return pose


def yaw_from_quat_wxyz(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _episodes_from_stream(
    result: SourceResult, t: np.ndarray, pose: np.ndarray, vel: np.ndarray, load, task: str,
    settings: HumanoidSettings, info: dict,
) -> None:
    if not np.all(np.diff(t) > 0):
        raise SourceError("timestamps are not strictly increasing")
    bad = ~(np.isfinite(pose).all(axis=1) & np.isfinite(vel).all(axis=1))
    if bad.any():
        result.notes.append(f"{int(bad.sum())} samples with non-finite pose/velocity dropped")
    period = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    starts = split_points(t, None, settings.max_gap_factor * period, None)
    for k, (a, b) in enumerate(segments(len(t), starts, bad)):
        if b - a < 2:
            result.notes.append(f"segment {k} [{a}:{b}) has <2 samples, dropped")
            continue
        episode, clipped = build_episode(
            t[a:b], pose[a:b], vel[a:b], lambda i, a=a: load(a + i), settings.spec, settings.limits, task,
            lateral=True, info={**info, "segment": k}, offset=a,
        )
        if episode is None:
            result.notes.append(f"segment {k} [{a}:{b}) shorter than {settings.spec.min_frames} frames, dropped")
            continue
        result.episodes.append(episode)
        result.clipped_actions += clipped


# ---------------------------------------------------------------------------------------------
# robomimic-style HDF5


def _attr_text(group: h5py.Group, names: tuple[str, ...]) -> str | None:
    for name in names:
        if name in group.attrs:
            value = group.attrs[name]
            return value.decode() if isinstance(value, bytes) else str(value)
    return None


def _pick(obs: h5py.Group, explicit: str | None, candidates: tuple[str, ...], what: str) -> str | None:
    if explicit is not None:
        if explicit not in obs:
            raise SourceError(f"obs/{explicit} ({what}) not found; obs has {sorted(obs.keys())}")
        return explicit
    return next((k for k in candidates if k in obs), None)


def _camera_key(obs: h5py.Group, explicit: str | None) -> str:
    if explicit is not None:
        return _pick(obs, explicit, (), "camera")  # type: ignore[return-value]
    rgb = [k for k, v in obs.items() if isinstance(v, h5py.Dataset) and v.ndim == 4 and v.shape[-1] == 3
           and v.dtype == np.uint8]
    if len(rgb) != 1:
        raise SourceError(f"cannot choose the camera among obs keys {sorted(rgb)}; pass --camera-key")
    return rgb[0]


def _read(ds: h5py.Dataset, what: str) -> np.ndarray:
    try:
        return np.asarray(ds[()])
    except (OSError, RuntimeError, ValueError) as e:
        raise SourceError(f"cannot read {what} ({type(e).__name__}: {e})") from e


def convert_robomimic_demo(job: HumanoidJob, result: SourceResult) -> None:
    s = job.settings
    try:
        f = h5py.File(job.path, "r")
    except OSError as e:
        raise SourceError(f"not a readable HDF5 file (corrupt or truncated?): {e}") from e
    with f:
        root = f"data/{job.demo}"
        if root not in f or "obs" not in f[root] or "actions" not in f[root]:
            raise SourceError(f"{root} lacks obs/ or actions")
        demo, obs = f[root], f[root]["obs"]
        vel = _read(demo["actions"], f"{root}/actions").astype(np.float64)
        if vel.ndim != 2 or vel.shape[1] != 3:
            raise SourceError(f"{root}/actions has shape {vel.shape}, expected (T, 3) = (vx, vy, omega)")
        cam = _camera_key(obs, s.camera_key)
        images = obs[cam]
        n = len(vel)
        if images.shape[0] != n:
            raise SourceError(f"{root}/obs/{cam} has {images.shape[0]} frames but actions has {n} rows")
        rate = s.source_rate
        if rate is None:
            attr = demo.attrs.get("fps", f["data"].attrs.get("fps"))
            rate = float(attr) if attr is not None else DEFAULT_SOURCE_RATE
        t = np.arange(n, dtype=np.float64) / rate
        pos_key = _pick(obs, s.position_key, POSITION_KEYS, "position")
        yaw_key = _pick(obs, s.yaw_key, YAW_KEYS, "yaw")
        quat_key = None if yaw_key else _pick(obs, s.quat_key, QUAT_KEYS, "orientation quaternion")
        if pos_key and (yaw_key or quat_key):
            pos = _read(obs[pos_key], f"obs/{pos_key}").astype(np.float64).reshape(n, -1)
            if yaw_key:
                yaw = _read(obs[yaw_key], f"obs/{yaw_key}").astype(np.float64).reshape(n)
            else:
                yaw = yaw_from_quat_wxyz(_read(obs[quat_key], f"obs/{quat_key}").astype(np.float64).reshape(n, 4))
            z = pos[:, 2] if pos.shape[1] >= 3 else np.zeros(n)
            pose, state_source = np.stack([pos[:, 0], pos[:, 1], z, yaw], axis=1), f"obs/{pos_key}+{yaw_key or quat_key}"
        else:
            pose, state_source = integrate_poses(t, vel), "integrated from actions"
            result.notes.append("no pose keys: state dead-reckoned from actions")
        task = s.instruction or _attr_text(demo, ("instruction", "task")) or _attr_text(f["data"], ("instruction", "task"))
        if task is None:
            task = DEFAULT_INSTRUCTION
            result.notes.append(f"no instruction attribute: using '{task}'")

        def load(i: int) -> np.ndarray:
            try:
                return np.asarray(images[i], dtype=np.uint8)
            except (OSError, RuntimeError, ValueError) as e:
                raise SourceError(f"cannot read {root}/obs/{cam}[{i}] ({type(e).__name__}: {e})") from e

        _episodes_from_stream(result, t, pose, vel, load, task, s,
                              {"camera_key": cam, "state_source": state_source, "source_rate": rate})


def robomimic_demos(path: Path) -> list[str] | str:
    """Demo names in natural order (demo_2 before demo_10), or an error string for an unreadable file."""
    try:
        with h5py.File(path, "r") as f:
            if "data" not in f:
                return "no top-level 'data' group (not a robomimic-style file)"
            names = list(f["data"].keys())
    except OSError as e:
        return f"not a readable HDF5 file (corrupt or truncated?): {e}"
    return sorted(names, key=lambda k: (len(k), k))


# ---------------------------------------------------------------------------------------------
# folder layout


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    if not path.exists():
        raise SourceError("velocities.csv is missing")
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        header = [h.strip() for h in (reader.fieldnames or [])]
        missing = [c for c in CSV_REQUIRED if c not in header]
        if missing:
            raise SourceError(f"velocities.csv lacks column(s) {missing} (has {header})")
        rows = list(reader)
    cols: dict[str, np.ndarray] = {}
    for name in header:
        try:
            cols[name] = np.array([float(r[name]) for r in rows], dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise SourceError(f"velocities.csv column '{name}' has a non-numeric or missing value ({e})") from e
    return cols


def convert_folder_episode(job: HumanoidJob, result: SourceResult) -> None:
    s, folder = job.settings, Path(job.path)
    cols = _read_csv(folder / "velocities.csv")
    frames = sorted(p for p in (folder / "frames").glob("*") if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
    n = len(cols["timestamp"])
    if n < 2:
        raise SourceError(f"velocities.csv has {n} row(s)")
    if len(frames) != n:
        raise SourceError(f"frames/ has {len(frames)} images but velocities.csv has {n} rows")
    t = cols["timestamp"] - cols["timestamp"][0]
    vel = np.stack([cols["vx"], cols["vy"], cols["omega"]], axis=1)
    if all(c in cols for c in CSV_POSE):
        pose, state_source = np.stack([cols[c] for c in CSV_POSE], axis=1), "csv x,y,z,yaw"
    else:
        pose, state_source = integrate_poses(t, vel), "integrated from velocities"
    instruction_file = folder / "instruction.txt"
    task = s.instruction or (instruction_file.read_text().strip() if instruction_file.exists() else "")
    if not task:
        task = DEFAULT_INSTRUCTION
        result.notes.append(f"no instruction.txt: using '{task}'")

    def load(i: int) -> np.ndarray:
        bgr = cv2.imread(str(frames[i]), cv2.IMREAD_COLOR)
        if bgr is None:
            raise SourceError(f"frames/{frames[i].name} is not a decodable image")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    _episodes_from_stream(result, t, pose, vel, load, task, s, {"state_source": state_source})


def folder_episodes(src: Path) -> list[Path]:
    found = sorted({p.parent for p in src.rglob("velocities.csv")} | {p.parent for p in src.rglob("frames")
                                                                       if p.is_dir()})
    if not found:
        raise FileNotFoundError(f"no episode folders (with velocities.csv or frames/) under {src}")
    return found


# ---------------------------------------------------------------------------------------------


def convert_humanoid_source(job: HumanoidJob) -> SourceResult:
    """One demo or episode folder -> its episodes, or an error naming what is wrong (never raises)."""
    result = SourceResult(source=job.source)
    try:
        if job.layout == "robomimic":
            convert_robomimic_demo(job, result)
        else:
            convert_folder_episode(job, result)
    except SourceError as e:
        result.episodes, result.error = [], str(e)
    except Exception as e:  # noqa: BLE001 - one bad recording must not stop the batch
        result.episodes, result.error = [], f"unexpected {type(e).__name__}: {e}"
    return result


def make_jobs(src: Path, layout: str, settings: HumanoidSettings) -> tuple[list[HumanoidJob], list[SourceResult]]:
    """Jobs in a fixed order plus results for files that could not even be listed (corrupt HDF5)."""
    jobs: list[HumanoidJob] = []
    broken: list[SourceResult] = []
    if layout == "folder":
        for folder in folder_episodes(src):
            rel = folder.relative_to(src).as_posix() if folder != src else src.name
            jobs.append(HumanoidJob(layout, str(folder), None, rel, settings))
        return jobs, broken
    files = [src] if src.is_file() else sorted(p for p in src.rglob("*") if p.suffix.lower() in (".h5", ".hdf5"))
    if not files:
        raise FileNotFoundError(f"no .h5/.hdf5 files at {src}")
    for path in files:
        rel = path.name if src.is_file() else path.relative_to(src).as_posix()
        demos = robomimic_demos(path)
        if isinstance(demos, str):
            broken.append(SourceResult(source=rel, error=demos))
            continue
        jobs += [HumanoidJob(layout, str(path), d, f"{rel}:{d}", settings) for d in demos]
    return jobs, broken


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--src", required=True, help="robomimic .hdf5 file/dir, or a dir of episode folders")
    p.add_argument("--layout", choices=["robomimic", "folder"], required=True)
    add_common_args(p, default_repo_id="local/humanoid")
    p.add_argument("--instruction", default=None, help="override every episode's instruction")
    p.add_argument("--source-rate", type=float, default=None,
                   help=f"robomimic Hz (default: the file's `fps` attribute, else {DEFAULT_SOURCE_RATE})")
    p.add_argument("--max-gap-factor", type=float, default=1.5, help="split at gaps > this many median periods")
    p.add_argument("--camera-key", default=None, help="robomimic obs key of the RGB camera (default: the only one)")
    p.add_argument("--position-key", default=None, help=f"robomimic obs key (T,3); default first of {POSITION_KEYS}")
    p.add_argument("--yaw-key", default=None, help=f"robomimic obs key (T,); default first of {YAW_KEYS}")
    p.add_argument("--quat-key", default=None, help=f"robomimic obs key (T,4) wxyz; default first of {QUAT_KEYS}")
    p.add_argument("--embodiment", default="unitree_g1", help="robot_type / embodiment name")
    p.add_argument("--vx-max", type=float, default=G1_LIMITS.vx_max, help="m/s for action 1.0")
    p.add_argument("--vy-max", type=float, default=G1_LIMITS.vy_max, help="m/s for action 1.0")
    p.add_argument("--omega-max", type=float, default=G1_LIMITS.omega_max, help="rad/s for action 1.0")
    return p


def main(argv: list[str] | None = None) -> int:
    # Imported here, not at module level: spawned workers import this module and need no LeRobot.
    from actionnav.datasets.writer import ConversionOptions, ResumableDatasetWriter

    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints a config banner per episode otherwise
    limits = VelocityLimits(args.vx_max, args.vy_max, args.omega_max)
    settings = HumanoidSettings(
        ResampleSpec(fps=args.fps, resize=args.resize, min_frames=args.min_frames), limits, args.instruction,
        args.source_rate, args.max_gap_factor, args.camera_key, args.position_key, args.yaw_key, args.quat_key,
    )
    jobs, broken = make_jobs(Path(args.src), args.layout, settings)
    jobs = jobs[: args.limit]
    options = ConversionOptions(
        converter=f"humanoid-{args.layout}", repo_id=args.repo_id, fps=args.fps, robot_type=args.embodiment,
        embodiment=args.embodiment, limits=limits, vcodec=args.vcodec, split=args.split,
        checkpoint_every=args.checkpoint_every,
        extra={"resize": args.resize, "layout": args.layout, "source_rate": args.source_rate,
               "instruction": args.instruction, "min_frames": args.min_frames, "max_gap_factor": args.max_gap_factor,
               "keys": [args.camera_key, args.position_key, args.yaw_key, args.quat_key],
               "frames": "nearest source frame", "velocities": "zero-order hold", "pose": "linear"},
    )
    with ResumableDatasetWriter(Path(args.out), options) as writer:
        for b in broken:
            writer.write(b)
            tqdm.write(f"SKIPPED {b.source}: {b.error}", file=sys.stderr)
        convert_sources(writer, jobs, lambda j: j.source, convert_humanoid_source, args.workers, "humanoid",
                        "episode")
    return print_summary(writer)


if __name__ == "__main__":
    sys.exit(main())
