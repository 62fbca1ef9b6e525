"""Procedural surface textures (plaster, concrete, ceiling) as PNG assets for the MJCF scenes.

Flat-coloured walls and floors give a camera nothing to track but their outlines: walking towards a
blank wall or turning in front of one moves almost no pixels, so a vision policy (and optical flow)
cannot tell motion from standing still there. Real rooms have stains, grain and seams at every scale;
these textures give each surface such detail from a few octaves of smooth value noise, grey so that
they shade the material's colour without adding hue (Stage I reads landmarks by their paint).
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

SIZE = 256  # texels per side; the material's texrepeat sets how many metres one tile spans


def value_noise(size: int, cells: tuple[int, ...], weights: tuple[float, ...], seed: int) -> np.ndarray:
    """(size, size) tileable smooth noise in [0, 1]: random grids of `cells` per side, bicubic, summed."""
    rng = np.random.default_rng(seed)
    out = np.zeros((size, size), dtype=np.float64)
    for n, w in zip(cells, weights, strict=True):
        grid = rng.random((n, n))
        tiled = np.tile(grid, (3, 3))  # resize the 3x3 tiling and keep the middle: seamless edges
        big = cv2.resize(tiled, (3 * size, 3 * size), interpolation=cv2.INTER_CUBIC)
        out += w * big[size:2 * size, size:2 * size]
    out -= out.min()
    return out / max(out.max(), 1e-9)


# name -> (cells per side of each octave, their weights, darkest texel, seed)
_SPECS: dict[str, tuple[tuple[int, ...], tuple[float, ...], float, int]] = {
    "plaster": ((4, 12, 32, 80, 128), (1.0, 0.7, 0.6, 0.5, 0.35), 0.5, 1),
    "concrete": ((6, 16, 40, 96, 128), (0.8, 0.6, 0.5, 0.45, 0.35), 0.5, 2),
    "ceiling": ((6, 24), (1.0, 0.5), 0.8, 3),
}


@lru_cache(maxsize=None)
def texture_png(name: str) -> bytes:
    """PNG bytes of the grey texture `name` (brightness in [darkest, 1], multiplied by the material rgba)."""
    cells, weights, darkest, seed = _SPECS[name]
    grey = darkest + (1.0 - darkest) * value_noise(SIZE, cells, weights, seed)
    img = np.repeat((grey * 255).round().astype(np.uint8)[..., None], 3, axis=2)
    ok, data = cv2.imencode(".png", img)
    if not ok:
        raise RuntimeError(f"could not encode the {name} texture")
    return data.tobytes()


def texture_assets() -> dict[str, bytes]:
    """{file name: PNG bytes} for `mujoco.MjModel.from_xml_string(xml, assets)`."""
    return {f"{name}.png": texture_png(name) for name in _SPECS}
