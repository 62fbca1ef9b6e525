"""Procedural, photo-like first images (a furnished room drawn with OpenCV) for offline demos and tests.

No photos ship with the package and none can be downloaded, so a seeded renderer draws a one-point
perspective room: tiled floor, walls with doors, posters and shelves, ceiling lights, noise and
vignetting, i.e. the texture and depth cues optical flow and the ego-motion warp need.
"""

from __future__ import annotations

import cv2
import numpy as np


def render_room(seed: int = 0, size: tuple[int, int] = (224, 224)) -> np.ndarray:
    """(H, W, 3) uint8 RGB image of a random room seen from a level camera at head height."""
    rng = np.random.default_rng(seed)
    h, w = size
    img = np.zeros((h, w, 3), np.float32)
    cx, cy = w / 2 + rng.uniform(-0.05, 0.05) * w, h / 2
    # Far wall rectangle (vanishing-point perspective).
    fw, fh = w * rng.uniform(0.28, 0.4), h * rng.uniform(0.3, 0.42)
    x0, x1 = int(cx - fw / 2), int(cx + fw / 2)
    y0, y1 = int(cy - fh * 0.55), int(cy + fh * 0.45)
    wall = rng.uniform(140, 210, 3)
    floor = rng.uniform(60, 130, 3)
    ceil = rng.uniform(190, 235, 3)
    side = wall * rng.uniform(0.75, 0.9)
    img[:] = wall
    poly = lambda pts, col: cv2.fillPoly(img, [np.array(pts, np.int32)], tuple(float(c) for c in col))  # noqa: E731
    poly([(0, h), (w, h), (x1, y1), (x0, y1)], floor)
    poly([(0, 0), (w, 0), (x1, y0), (x0, y0)], ceil)
    poly([(0, 0), (x0, y0), (x0, y1), (0, h)], side)
    poly([(w, 0), (x1, y0), (x1, y1), (w, h)], side * 0.95)
    # Floor tiles: lines converging to the vanishing point plus receding cross lines.
    for k in np.linspace(-2.5, 3.5, 13):
        cv2.line(img, (int(x0 + (x1 - x0) * (k / 1.0) / 1.0), y1), (int(cx + (k - 0.5) * w * 1.6), h),
                 tuple(float(c) for c in floor * 0.7), 1, cv2.LINE_AA)
    for d in (1.2, 1.5, 2.0, 2.8, 4.2, 7.0):
        t = 1.0 / d
        y = int(y1 + (h - y1) * t)
        cv2.line(img, (0, y), (w, y), tuple(float(c) for c in floor * 0.65), 1, cv2.LINE_AA)
    # Doors / posters on the side walls, boxes and a table on the floor.
    for _ in range(int(rng.integers(2, 5))):
        left = rng.random() < 0.5
        t0, t1 = sorted(rng.uniform(0.1, 0.9, 2))
        xa = int(t0 * x0) if left else int(w - t0 * (w - x1))
        xb = int(t1 * x0) if left else int(w - t1 * (w - x1))
        ya, yb = int(h * 0.3 * (1 - t0) + y0 * t0), int(h - (h - y1) * t0 - 10)
        col = rng.uniform(30, 255, 3)
        cv2.rectangle(img, (min(xa, xb), min(ya, yb)), (max(xa, xb), max(ya, yb)), tuple(float(c) for c in col), -1)
        cv2.rectangle(img, (min(xa, xb), min(ya, yb)), (max(xa, xb), max(ya, yb)), (20.0, 20.0, 20.0), 1)
    for _ in range(int(rng.integers(2, 6))):
        px = int(rng.uniform(x0 + 4, x1 - 14))
        py = int(rng.uniform(y0 + 4, y1 - 14))
        s = int(rng.uniform(5, 14))
        cv2.rectangle(img, (px, py), (px + s, py + s), tuple(float(c) for c in rng.uniform(20, 255, 3)), -1)
    for _ in range(int(rng.integers(1, 4))):
        bx = rng.uniform(0.15, 0.85) * w
        by = rng.uniform(y1 + 8, h - 10)
        s = (by - cy) * rng.uniform(0.3, 0.6)
        col = rng.uniform(40, 200, 3)
        cv2.rectangle(img, (int(bx - s), int(by - s * 1.2)), (int(bx + s), int(by)), tuple(float(c) for c in col), -1)
        cv2.rectangle(img, (int(bx - s), int(by - s * 1.2)), (int(bx + s), int(by)), tuple(float(c) for c in col * 0.5), 1)
    for lx in np.linspace(x0, x1, 3):
        cv2.ellipse(img, (int(lx), int(y0 * 0.6)), (int(w * 0.05), 3), 0, 0, 360, (255.0, 250.0, 235.0), -1)
    # Photo-like finish: texture noise, slight blur, vignetting.
    img += rng.normal(0, 7, img.shape).astype(np.float32)
    img = cv2.GaussianBlur(img, (3, 3), 0.6)
    yy, xx = np.mgrid[0:h, 0:w]
    vign = 1.0 - 0.35 * (((xx - w / 2) / w) ** 2 + ((yy - h / 2) / h) ** 2)
    return np.clip(img * vign[..., None], 0, 255).astype(np.uint8)


def zoom_clip(image: np.ndarray, frames: int = 40, rate: float = 0.015) -> np.ndarray:
    """A pure zoom into the image: uniform expansion without parallax (what a naive 'forward' looks like)."""
    h, w = image.shape[:2]
    out = []
    for i in range(frames):
        s = 1.0 + rate * i
        m = np.array([[s, 0, (1 - s) * (w - 1) / 2], [0, s, (1 - s) * (h - 1) / 2]], np.float32)
        out.append(cv2.warpAffine(image, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT))
    return np.stack(out)
