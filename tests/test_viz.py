"""Rerun recordings: an .rrd that rerun reads back, holding every stream we promise."""

from __future__ import annotations

import numpy as np
import pytest
from rerun.experimental import RrdReader

from lerobot_flowdit.viz import EpisodeLog, save_recording


def test_recording_round_trip(tmp_path):
    t = 6
    ep = EpisodeLog(
        name="g1_straight_0", instruction="walk toward the table",
        executed=np.full((t, 3), 0.5, dtype=np.float32), path=np.cumsum(np.ones((t + 1, 2)) * 0.1, axis=0),
        reference_frames=np.zeros((t + 1, 32, 32, 3), np.uint8), live_frames=np.zeros((t + 1, 32, 32, 3), np.uint8),
        chunks=np.zeros((t, 8, 3), np.float32), expert_path=np.array([[0, 0], [1, 1.0]]), goal=(1.0, 1.0, 0.3),
        metrics={"success": True, "ATE_m": 0.12},
        stage1_iterations=[{"iteration": 1, "scores": {"PA": 70, "PP": 90, "VQ": 85}, "prompt": "walk",
                            "critique": "too slow", "generator": "sim", "bottleneck": "PA"}],
    )
    path = save_recording([ep], tmp_path / "episode.rrd")
    assert path.stat().st_size > 1000
    entities = {str(e) for e in RrdReader(str(path)).store().schema().entity_paths()}
    base = "/episodes/g1_straight_0"
    for sub in ("camera/reference", "camera/live", "map/executed_path", "map/expert_path", "map/goal",
                "velocity/executed/vx", "velocity/planned_chunk/omega", "stage1/scores/PA", "stage1/log"):
        assert f"{base}/{sub}" in entities, sub


def test_frame_dump_reads_the_recording_back(tmp_path):
    from lerobot_flowdit.viz import _read_streams, frame_dump

    t = 4
    live = np.stack([np.full((16, 16, 3), 40 * i, np.uint8) for i in range(t + 1)])  # a different grey per step
    ep = EpisodeLog(name="wheeled_turn_1", instruction="turn left", executed=np.zeros((t, 3), np.float32),
                    path=np.zeros((t + 1, 2)), live_frames=live, goal=(0.5, 0.5, 0.2))
    path = save_recording([ep], tmp_path / "e.rrd")
    images = _read_streams(path)["/episodes/wheeled_turn_1/camera/live"]
    assert len(images["Image:buffer"]) == t + 1
    assert int(np.asarray(images["Image:buffer"][3][0]).reshape(16, 16, 3)[0, 0, 0]) == 120  # step order kept
    png = frame_dump(path, tmp_path / "e.png", n_frames=3)
    import matplotlib.image

    assert matplotlib.image.imread(png).shape[2] in (3, 4)
    with pytest.raises(ValueError, match="episodes"):
        frame_dump(save_recording([], tmp_path / "empty.rrd"), tmp_path / "x.png")
