"""Ego-motion measured from a clip with dense optical flow (OpenCV Farneback).

For each frame pair the flow is split into the parts a moving camera produces: yaw (near-uniform
horizontal flow, the same at every depth), expansion (radial flow ~ forward speed / depth, which
differs between near floor and far wall: parallax), lateral parallax and residual incoherence.
A zoom has expansion too but the same at every pixel, which is how it is told apart from walking.

Yaw is taken from sparse corner tracks (Shi-Tomasi + pyramidal Lucas-Kanade, forward-backward
checked) when enough survive, else from the dense flow when enough of it is consistent; on frames
where neither is trustworthy (a textureless grey wall filling the view) the pair is marked
unreliable instead of guessed, so the judge can abstain rather than reject.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

WORK_WIDTH = 128
# The flow's yaw over the true turn, median of turns in place on training scenes (benchmarks/flow_yaw_scale.py):
# a head camera ahead of the turning axis also slides sideways as the robot turns, and that parallax reads as
# extra yaw. Embodiments not measured read 1.
YAW_SCALE = {"g1": 1.083, "wheeled": 1.095}
MIN_TRACKS = 12  # forward-backward consistent corner tracks needed to trust the sparse yaw
MIN_TRACK_SPREAD = 0.05  # minor-axis std of the tracks / image width: below it they lie along one edge
MIN_DENSE_FRACTION = 0.05  # consistent, textured fraction of the image needed to trust the dense flow
# Dense flow under-reads the fast near-floor motion; this gain makes the floor's travel match the true path length
# of sim rehearsals on training-split scenes (`benchmarks/floor_travel.py` prints the fit).
FLOOR_GAIN = 1.15


@dataclass
class PairMotion:
    yaw: float  # rad per frame, + = camera turns left
    expansion: float  # median radial rate (1/frames), + = moving forward
    expansion_spread: float  # robust spread of per-pixel expansion / |median|: ~0 for a zoom
    center_expansion: float  # expansion of the central window (what lies straight ahead)
    lateral_parallax: float  # horizontal flow difference near floor vs. horizon band (px), + = camera moves left
    climb: float  # mean vertical flow of the horizon band (px), + = camera rises
    magnitude: float  # mean flow magnitude (px per frame at WORK_WIDTH)
    residual: float  # mean abs photometric error after flow warping (0..255)
    brightness: float  # mean intensity of the later frame
    sharpness: float  # fine-detail energy of the later frame relative to a blurred copy
    valid_fraction: float
    tracks: int = 0  # consistent corner tracks
    dense: bool = True  # expansion / parallax measured (enough consistent dense flow)
    reliable: bool = True  # False = too little texture to measure this pair's motion; its values are 0
    floor_speed: float = float("nan")  # forward travel (m per frame) from the floor's vertical flow; NaN = unknown


@dataclass
class ClipMotion:
    pairs: list[PairMotion] = field(default_factory=list)
    focal: float = 0.0
    fps: int = 10

    def series(self, name: str) -> np.ndarray:
        return np.array([getattr(p, name) for p in self.pairs], dtype=np.float64)


def _gray(frame: np.ndarray, width: int) -> np.ndarray:
    h, w = frame.shape[:2]
    g = cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)
    return cv2.resize(g, (width, max(8, int(round(h * width / w)))), interpolation=cv2.INTER_AREA)


def _flow(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return cv2.calcOpticalFlowFarneback(a, b, None, 0.5, 3, 15, 3, 5, 1.2, 0)


def _fit_yaw(u: np.ndarray, v: np.ndarray, x: np.ndarray, y: np.ndarray, focal: float) -> float:
    best = (np.inf, 0.0)
    for y0 in (-0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3):
        dx, dy = x, y - y0
        r = np.hypot(dx, dy)
        keep = r > 0.08
        tx, ty = -dy[keep] / r[keep], dx[keep] / r[keep]
        obs = u[keep] * tx + v[keep] * ty  # observed tangential flow (px)
        basis = focal * ((1.0 + x[keep] ** 2) * tx + x[keep] * y[keep] * ty)  # tangential flow per rad of yaw
        if basis.size < 20 or float(basis @ basis) < 1e-6:
            continue
        w = float(obs @ basis / (basis @ basis))
        for _ in range(2):  # trim the worst 20 % and refit (occlusions, independently moving content)
            res = np.abs(obs - w * basis)
            sel = res <= np.percentile(res, 80)
            if float(basis[sel] @ basis[sel]) < 1e-6:
                break
            w = float(obs[sel] @ basis[sel] / (basis[sel] @ basis[sel]))
        cost = float(np.mean(np.abs(obs - w * basis)))
        if cost < best[0]:
            best = (cost, w)
    if not np.isfinite(best[0]):
        return float(np.median(u / (focal * (1.0 + x**2))))
    return best[1]


def _track_yaw(a: np.ndarray, b: np.ndarray, focal: float) -> tuple[float | None, int]:
    """Yaw from corner tracks that survive a forward-backward check; None when too few do."""
    h, w = a.shape
    pts = cv2.goodFeaturesToTrack(a, 200, 0.01, 4, blockSize=5)
    if pts is None or len(pts) < MIN_TRACKS:
        return None, 0 if pts is None else len(pts)
    lk = {"winSize": (15, 15), "maxLevel": 3}
    nxt, st, _ = cv2.calcOpticalFlowPyrLK(a, b, pts, None, **lk)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(b, a, nxt, None, **lk)
    ok = (st[:, 0] == 1) & (st2[:, 0] == 1) & (np.linalg.norm((back - pts)[:, 0], axis=1) < 0.5)
    n = int(ok.sum())
    if n < MIN_TRACKS:
        return None, n
    p, q = pts[ok, 0], nxt[ok, 0]
    # Corners strung along a single edge (floor meets a blank wall) slide freely along it (aperture
    # problem), so their horizontal flow says nothing about yaw.
    if float(np.sqrt(max(np.linalg.eigvalsh(np.cov(p.T))[0], 0.0))) < MIN_TRACK_SPREAD * w:
        return None, n
    u, v = q[:, 0] - p[:, 0], q[:, 1] - p[:, 1]
    x, y = (p[:, 0] - (w - 1) / 2) / focal, (p[:, 1] - (h - 1) / 2) / focal
    if n >= 20:
        return _fit_yaw(u, v, x, y, focal), n
    return float(np.median(u / (focal * (1.0 + x**2)))), n


def _floor_speed(vr: np.ndarray, ok: np.ndarray, yn: np.ndarray, focal: float, camera: tuple[float, float]) -> float:
    """Forward travel (m) between two frames from the floor's vertical flow (rotation removed), with the camera's
    known height and pitch: a floor point at ground distance Z, seen at angle t below the optical axis, moves
    down the image by f * h * T / (cos(t)^2 (Z^2 + h^2)) when the camera moves T forward (the same in every
    column). The median over the floor band; NaN when too little floor is measurable."""
    height, pitch_deg = camera
    below = np.arctan(yn) + np.deg2rad(-pitch_deg)  # angle below the horizontal
    floor = ok & (below > np.deg2rad(8.0))
    if floor.sum() < 20:
        return float("nan")
    z = height / np.tan(below[floor])
    per_px = vr[floor] * np.cos(np.arctan(yn[floor])) ** 2 * (z ** 2 + height ** 2) / (focal * height)
    return FLOOR_GAIN * float(np.median(per_px))


def measure_clip(frames: np.ndarray, fps: int, fovy_deg: float, width: int = WORK_WIDTH,
                 camera: tuple[float, float] | None = None, yaw_scale: float = 1.0) -> ClipMotion:
    """Per-pair motion statistics of a (T, H, W, 3) uint8 clip; fovy sets the focal length in pixels, and the
    camera's (height m, pitch deg), when given, the metric forward travel read from the floor. The yaw read
    from the pixels is divided by `yaw_scale` (the embodiment's calibration, `YAW_SCALE`)."""
    grays = [_gray(f, width) for f in frames]
    h, w = grays[0].shape
    focal = (h / 2) / np.tan(np.deg2rad(fovy_deg) / 2)
    cx, cy = (w - 1) / 2, (h - 1) / 2
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    xn, yn = (xs - cx) / focal, (ys - cy) / focal
    border = np.zeros((h, w), bool)
    bh, bw = max(2, h // 16), max(2, w // 16)
    border[bh:-bh, bw:-bw] = True
    horizon_band = np.abs(ys - cy) < h * 0.12
    floor_band = ys > cy + h * 0.28
    center = (np.abs(xs - cx) < w * 0.18) & (np.abs(ys - cy) < h * 0.18)
    clip = ClipMotion(focal=float(focal), fps=fps)
    for a, b in zip(grays[:-1], grays[1:], strict=True):
        fwd = _flow(a, b)
        bwd = _flow(b, a)
        # Forward-backward consistency rejects flow on textureless or occluded pixels.
        mx, my = xs + fwd[..., 0], ys + fwd[..., 1]
        back = cv2.remap(bwd, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=1e3)
        consistent = np.hypot(fwd[..., 0] + back[..., 0], fwd[..., 1] + back[..., 1]) < 0.7
        # numpy's square root, not cv2.magnitude: OpenCV's SIMD path rounds differently with the buffer's
        # alignment, so the same clip measured twice could flip a pixel across the threshold below.
        gx, gy = cv2.Sobel(a, cv2.CV_32F, 1, 0), cv2.Sobel(a, cv2.CV_32F, 0, 1)
        grad = np.sqrt(gx * gx + gy * gy)
        valid = consistent & border & (grad > max(8.0, float(np.percentile(grad[border], 50))))
        u, v = fwd[..., 0], fwd[..., 1]
        warped = cv2.remap(b, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        residual = float(np.mean(np.abs(warped.astype(np.float32) - a.astype(np.float32))[border]))
        # Fine-detail energy relative to the same image slightly blurred: low for blurry frames, and far less
        # dependent on what is in view than the raw Laplacian variance.
        lap = float(cv2.Laplacian(b, cv2.CV_64F).var() / (cv2.Laplacian(cv2.GaussianBlur(b, (0, 0), 1.5), cv2.CV_64F).var() + 1.0))
        frac = float(valid.mean() / max(border.mean(), 1e-6))
        track_yaw, tracks = _track_yaw(a, b, float(focal))
        dense_ok = valid.sum() >= 30 and frac >= MIN_DENSE_FRACTION
        if track_yaw is None and not dense_ok:
            clip.pairs.append(PairMotion(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, float(np.hypot(u, v)[border].mean()),
                                         residual, float(b.mean()), lap, frac, tracks, dense=False, reliable=False))
            continue
        # Yaw from the flow component perpendicular to the lines through the focus of expansion: forward
        # translation moves points along those lines at any depth, so what is left is rotation. The FOE's
        # height is unknown (camera pitch), so a few candidates are tried and the best least-squares fit wins.
        # Corner tracks win over dense flow: on weak texture Farneback smears a wall's edges into fake rotation.
        yaw = track_yaw if track_yaw is not None else _fit_yaw(u[valid], v[valid], xn[valid], yn[valid], focal)
        if not dense_ok:  # too little dense support for expansion/parallax: yaw only
            clip.pairs.append(PairMotion(yaw / yaw_scale, 0.0, 0.0, 0.0, 0.0, 0.0, float(np.hypot(u, v)[border].mean()),
                                         residual, float(b.mean()), lap, frac, tracks, dense=False))
            continue
        # Radial flow after removing the rotation, per unit radius = forward speed / depth.
        ur = u - yaw * focal * (1.0 + xn**2)
        vr = v - yaw * focal * xn * yn
        r2 = xn**2 + yn**2
        radial_ok = valid & (r2 > 0.02)
        e = (ur * xn + vr * yn) / np.maximum(r2, 1e-6) / focal
        ev = e[radial_ok]
        exp_med = float(np.median(ev)) if ev.size else 0.0
        spread = float((np.percentile(ev, 80) - np.percentile(ev, 20)) / max(abs(exp_med), 1e-4)) if ev.size > 20 else 0.0
        cen = valid & center
        ce = e[cen & (r2 > 0.002)]
        center_e = float(np.median(ce)) if ce.size > 10 else exp_med
        fl, hz = valid & floor_band, valid & horizon_band
        lat = float(np.median(ur[fl]) - np.median(ur[hz])) if fl.sum() > 10 and hz.sum() > 10 else 0.0
        climb = float(np.median(vr[hz])) if hz.sum() > 10 else 0.0
        speed = _floor_speed(vr, valid & floor_band, yn, float(focal), camera) if camera is not None else float("nan")
        clip.pairs.append(PairMotion(
            yaw=yaw / yaw_scale, expansion=exp_med, expansion_spread=spread, center_expansion=center_e,
            lateral_parallax=lat, climb=climb, magnitude=float(np.hypot(u, v)[valid].mean()),
            residual=residual, brightness=float(b.mean()), sharpness=lap, valid_fraction=frac, tracks=tracks,
            floor_speed=speed,
        ))
    return clip
