"""ATE / DA / SPL / nDTW on hand-made trajectories."""

import numpy as np

from actionnav.envs.embodiments import get_embodiment
from actionnav.envs.metrics import aggregate, ate, direction_accuracy, ndtw, spl

G1 = get_embodiment("g1")


def _line(n, dy=0.0):
    return np.stack([np.linspace(0, 5, n), np.full(n, dy), np.full(n, 1.2), np.zeros(n)], axis=1)


def test_ate_is_time_matched_rmse_without_alignment():
    ref = _line(20)
    assert ate(ref, ref) == 0.0
    assert abs(ate(_line(20, 0.3), ref) - 0.3) < 1e-9  # a constant offset is not aligned away
    assert ate(ref[:10], ref) > 0.5  # stopping halfway costs the remaining distance


def test_direction_accuracy():
    poses = _line(11)
    fwd = np.tile([0.8, 0.0, 0.0], (10, 1))
    assert direction_accuracy(fwd, poses, fwd, poses, G1) == 1.0
    assert direction_accuracy(-fwd, poses, fwd, poses, G1) == 0.0
    side = np.tile([0.0, 0.8, 0.0], (10, 1))  # 90 degrees off
    assert direction_accuracy(side, poses, fwd, poses, G1) == 0.0
    slight = np.tile([0.8, 0.2, 0.0], (10, 1))  # ~11 degrees off (vy limit is half of vx)
    assert direction_accuracy(slight, poses, fwd, poses, G1) == 1.0
    still = np.zeros((10, 3))
    assert direction_accuracy(still, poses, still, poses, G1) == 1.0  # both stopped agree
    # The expert finished after 5 steps: moving on afterwards disagrees with its "stop".
    assert direction_accuracy(fwd, poses, fwd[:5], poses[:6], G1) == 0.5


def test_spl_and_ndtw():
    ref = _line(20)
    assert spl(True, ref, 5.0) == 1.0 and spl(False, ref, 5.0) == 0.0
    detour = np.concatenate([ref, ref[::-1], ref])
    assert 0.3 < spl(True, detour, 5.0) < 0.4
    assert abs(ndtw(ref, ref, 0.5) - 1.0) < 1e-9
    assert ndtw(_line(20, 1.0), ref, 0.5) < 0.2


def test_aggregate_groups_by_embodiment_and_suite():
    recs = [{"embodiment": "g1", "suite": s, "success": float(ok), "ate": 0.1, "da": 0.8, "spl": 0.5, "ndtw": 0.7,
             "collided": 0.0} for s, ok in [("turning", 1), ("turning", 0), ("straight_line", 1)]]
    agg = aggregate(recs)
    assert agg["g1/turning"]["SR"] == 50.0 and agg["g1/all"]["n_episodes"] == 3 and abs(agg["g1/all"]["DA"] - 80.0) < 1e-9
