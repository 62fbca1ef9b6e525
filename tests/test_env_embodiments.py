"""Every embodiment obeys its own limits through MuJoCo dynamics; the wheeled base never slides sideways."""

import numpy as np
import pytest

from actionnav.envs.embodiments import EMBODIMENTS, get_embodiment
from actionnav.envs.scenes import SceneSpec, _outer_walls
from actionnav.envs.sim import NavSim


def _open_sim(name: str) -> NavSim:
    """An empty 30 m hall, so no contact ever disturbs the measured dynamics."""
    walls = tuple(_outer_walls(0.0, 30.0, 0.0, 30.0, "wall_warehouse"))
    scene = SceneSpec("warehouse", 0, (0.0, 30.0, 0.0, 30.0), walls, (), ((15.0, 15.0, 3.0),), "floor_concrete", "wall_warehouse")
    return NavSim(scene, get_embodiment(name), (15.0, 15.0, 1.2, 0.0))


@pytest.mark.parametrize("name", sorted(EMBODIMENTS))
def test_speeds_never_exceed_limits(name):
    emb = get_embodiment(name)
    sim = _open_sim(name)
    rng = np.random.default_rng(0)
    for t in range(60):
        action = rng.uniform(-3, 3, 3)  # out-of-range on purpose
        if t % 7 == 0:
            action[int(rng.integers(3))] = np.nan
        info = sim.step(action)
        assert not info.collided
        v = info.body_velocity
        assert abs(v[0]) <= emb.vx_max * 1.02 + 1e-6
        assert abs(v[2]) <= emb.omega_max * 1.02 + 1e-6
        if emb.vy_mode != "none":
            assert abs(v[1]) <= emb.vy_max * 1.02 + 1e-6
        assert np.all(np.isfinite(sim.pose))


def test_wheeled_ignores_vy_and_never_moves_laterally():
    sim = _open_sim("wheeled")
    start = sim.pose.copy()
    for _ in range(10):
        sim.step(np.array([0.0, 1.0, 0.0]))  # pure sideways command: ignored
    np.testing.assert_allclose(sim.pose[:2], start[:2], atol=1e-6)
    worst = 0.0
    for t in range(80):  # full speed with hard turns: lateral slip stays negligible
        sim.step(np.array([1.0, 1.0, 1.0 if (t // 20) % 2 == 0 else -1.0]))
        worst = max(worst, abs(sim.lateral_velocity()))
    assert worst < 0.05


def test_acceleration_limit_shapes_the_response():
    emb = get_embodiment("wheeled")
    sim = _open_sim("wheeled")
    v1 = sim.step(np.array([1.0, 0.0, 0.0])).body_velocity[0]
    assert v1 <= emb.accel_max * 0.1 + 1e-6  # one 0.1 s step cannot exceed accel * dt


def test_drone_climbs_with_vy_and_banks():
    sim = _open_sim("drone")
    z0 = sim.pose[2]
    for _ in range(10):
        sim.step(np.array([0.0, 1.0, 0.0]))
    assert sim.pose[2] > z0 + 0.3
    for _ in range(10):
        sim.step(np.array([1.0, 0.0, 1.0]))
    quat = sim.model.cam_quat[sim._cam].copy()
    sim2 = _open_sim("drone")
    assert not np.allclose(quat, sim2.model.cam_quat[sim2._cam])  # camera rolled into the turn


def test_humanoid_camera_bobs_while_walking():
    sim = _open_sim("g1")
    zs = []
    for _ in range(20):
        sim.step(np.array([1.0, 0.0, 0.0]))
        zs.append(sim.pose[2])
    assert 0.005 < np.ptp(zs[5:]) < 0.1 and abs(np.mean(zs) - 1.2) < 0.05
