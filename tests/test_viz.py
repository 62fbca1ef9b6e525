"""Rerun recordings: an .rrd that rerun reads back, holding every stream we promise."""

from __future__ import annotations

import numpy as np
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
