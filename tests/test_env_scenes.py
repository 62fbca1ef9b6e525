"""Scenes are a pure function of (kind, seed): same seed -> same pixels; and they render fast enough."""

import numpy as np
import pytest

from actionnav.envs.embodiments import get_embodiment
from actionnav.envs.mjcf import scene_mjcf
from actionnav.envs.scenes import HOSPITAL, SCENE_KINDS, WAREHOUSE, generate_scene
from actionnav.envs.sim import NavSim


def _frames(kind: str, seed: int, steps: int = 3) -> np.ndarray:
    scene = generate_scene(kind, seed)
    start = (1.5, 1.2 if kind == WAREHOUSE else scene.extras["corridor_width"] / 2, 1.2, 0.0)
    sim = NavSim(scene, get_embodiment("g1"), start)
    out = [sim.render()]
    for _ in range(steps):
        sim.step(np.array([0.6, 0.0, 0.2]))
        out.append(sim.render())
    sim.close()
    return np.stack(out)


@pytest.mark.parametrize("kind", SCENE_KINDS)
def test_same_seed_same_pixels(kind):
    a, b = _frames(kind, 11), _frames(kind, 11)
    assert a.shape == (4, 224, 224, 3) and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)
    assert generate_scene(kind, 11) == generate_scene(kind, 11)


@pytest.mark.parametrize("kind", SCENE_KINDS)
def test_different_seed_different_scene(kind):
    assert generate_scene(kind, 1).boxes != generate_scene(kind, 2).boxes
    assert not np.array_equal(_frames(kind, 1, 0), _frames(kind, 2, 0))


def test_frames_look_like_rooms():
    f = _frames(HOSPITAL, 5, 0)[0].astype(float)
    assert 40 < f.mean() < 220 and f.std() > 15  # lit, textured, not blank


def test_mjcf_disables_shadows_and_multisampling():
    xml = scene_mjcf(generate_scene(WAREHOUSE, 0), get_embodiment("g1"))
    assert 'shadowsize="0"' in xml and 'offsamples="0"' in xml


@pytest.mark.parametrize("kind", SCENE_KINDS)
def test_landmarks_named(kind):
    scene = generate_scene(kind, 3)
    kinds = {lm.kind for lm in scene.landmarks}
    assert {"door", "marker", "corridor_end"} <= kinds
    assert ("shelf" in kinds) if kind == WAREHOUSE else ("chair" in kinds or "bed" in kinds)


@pytest.mark.parametrize("kind", SCENE_KINDS)
def test_walls_and_floors_are_textured(kind):
    """Facing a wall, the image keeps local detail for optical flow: plaster on the wall, grain on the floor."""
    scene = generate_scene(kind, 4)
    xmin, xmax, ymin, ymax = scene.bounds
    start = (xmin + 0.5, ymin + 0.6, 1.2, -np.pi / 2)  # a corner, looking at the south wall from 0.6 m
    sim = NavSim(scene, get_embodiment("g1"), start)
    grey = sim.render().astype(float).mean(axis=2)
    sim.close()
    for band in (grey[20:90], grey[170:220]):  # wall, floor
        blocks = band[: band.shape[0] // 8 * 8, :224].reshape(-1, 8, 28, 8).std(axis=(1, 3))
        assert np.median(blocks) > 1.0, np.median(blocks)  # a flat colour gives 0
