"""Checks of a LeRobotDataset's columns before a policy trains on it (a NaN action must not train a NaN model)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from actionnav import schema


def non_finite_actions(root: str | Path, key: str = schema.ACTION) -> list[tuple[int, int]]:
    """(episode_index, frame_index) of every row whose `key` holds NaN or inf, read from the parquet files."""
    import pyarrow.parquet as pq

    bad: list[tuple[int, int]] = []
    for path in sorted((Path(root) / "data").rglob("*.parquet")):
        table = pq.read_table(path, columns=[key, "episode_index", "frame_index"])
        values = np.asarray(table.column(key).combine_chunks().flatten(), dtype=np.float64).reshape(table.num_rows, -1)
        rows = np.flatnonzero(~np.isfinite(values).all(axis=1))
        if rows.size:
            episodes = table.column("episode_index").to_numpy()[rows]
            frames = table.column("frame_index").to_numpy()[rows]
            bad += list(zip(episodes.tolist(), frames.tolist(), strict=True))
    return bad


def check_actions(root: str | Path, key: str = schema.ACTION) -> None:
    """Raise `ValueError` naming the episodes and frames whose actions are not finite."""
    bad = non_finite_actions(root, key)
    if bad:
        shown = ", ".join(f"episode {e} frame {f}" for e, f in bad[:8])
        more = f" and {len(bad) - 8} more" if len(bad) > 8 else ""
        raise ValueError(f"the dataset at {root} has NaN/inf in {key!r} in {len(bad)} row(s): {shown}{more}; "
                         "drop or repair those frames (the converters drop non-finite samples) before training")


def missing_files(root: str | Path, repo_id: str) -> list[str]:
    """Data and video files the dataset's metadata names that are not on disk, relative to `root`.

    LeRobot would try to download them from the Hub (and fail offline without naming them)."""
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    meta = LeRobotDatasetMetadata(repo_id, root=root)
    wanted = {meta.get_data_file_path(ep) for ep in range(meta.total_episodes)}
    wanted |= {meta.get_video_file_path(ep, key) for ep in range(meta.total_episodes) for key in meta.video_keys}
    return sorted(str(p) for p in wanted if not (Path(root) / p).is_file())


def check_files(root: str | Path, repo_id: str) -> None:
    """Raise `FileNotFoundError` naming the dataset files that are missing under `root`."""
    missing = missing_files(root, repo_id)
    if missing:
        more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
        raise FileNotFoundError(f"the dataset at {root} lacks {len(missing)} file(s) its metadata names: "
                                f"{', '.join(missing[:5])}{more}; copy them back or rebuild the dataset")
