"""Where a late frame of a clip was taken, read from its pixels against I_0's RGB and depth.

A path integrated from the floor's flow drifts (a wall filling the view leaves little floor to read, and the
error of every pair adds up: 15-25 % short on a walk up to a far wall). I_0 comes with the head camera's
depth, so each of its corners is a known 3-D point; matching a later frame's corners to them and solving the
perspective-n-point problem gives that frame's camera pose in metres, from the pixels of that frame alone.
The judge registers the latest frame that still matches and integrates the flow's path only from there on.
Nothing here reads a generator's facts or the task's goal.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from stage1_agent.perception.camera import Camera

MIN_INLIERS = 30  # PnP inliers needed to trust a registration
MAX_REPROJ_PX = 2.0  # RANSAC inlier threshold (px at I_0's size)
RATIO = 0.75  # Lowe's ratio test on descriptor matches
MAX_DEPTH_M = 15.0  # farther depth is too coarse to anchor a pose
MAX_HEIGHT_JUMP_M = 0.25  # a ground robot's camera stays at its height: a registration off by more is wrong
# A registration this far from the flow's own path at that frame is a false match (repeated texture, a door
# seen from the other side), not the flow's drift: drift is a fraction of the way walked.
AGREE_FRACTION, AGREE_M, AGREE_DEG = 0.4, 0.5, 20.0


def _optical_to_robot(vec: np.ndarray, pitch_deg: float) -> np.ndarray:
    """A vector in the camera's optical frame (x right, y down, z along the axis) -> (forward, left, up) of
    the robot's frame (`perception.lift`'s convention)."""
    p = math.radians(pitch_deg)
    right, up, along = vec[0], -vec[1], vec[2]
    return np.array([along * math.cos(p) - up * math.sin(p), -right, along * math.sin(p) + up * math.cos(p)])


class FirstViewRegistrar:
    """I_0's corners with their 3-D points, ready to register later frames against (one per task)."""

    def __init__(self, image: np.ndarray, depth: np.ndarray, camera: Camera) -> None:
        self.camera = camera
        self.size = image.shape[:2]
        self.sift = cv2.SIFT_create(nfeatures=3000, contrastThreshold=0.005)
        gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        kps, desc = self.sift.detectAndCompute(gray, None)
        h, w = self.size
        self.focal = camera.focal_px(h)
        keep, pts = [], []
        for i, kp in enumerate(kps):
            u, v = kp.pt
            d = float(depth[min(int(v), h - 1), min(int(u), w - 1)])
            if np.isfinite(d) and 0.2 < d < MAX_DEPTH_M:
                keep.append(i)
                pts.append([(u - w / 2.0) / self.focal * d, (v - h / 2.0) / self.focal * d, d])
        self.points = np.asarray(pts, np.float64).reshape(-1, 3)
        self.desc = desc[keep] if desc is not None and keep else None
        self.matcher = cv2.BFMatcher(cv2.NORM_L2)
        self.K = np.array([[self.focal, 0, w / 2.0], [0, self.focal, h / 2.0], [0, 0, 1]], np.float64)

    def pose(self, frame: np.ndarray) -> np.ndarray | None:
        """(forward, left, yaw rad) of the camera that took `frame`, in the start frame; None when it does not
        register (too few consistent matches, or a pose a ground robot's camera cannot have)."""
        if self.desc is None or len(self.desc) < MIN_INLIERS or frame.shape[:2] != self.size:
            return None
        kps, desc = self.sift.detectAndCompute(cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY), None)
        if desc is None or len(kps) < MIN_INLIERS:
            return None
        pairs = self.matcher.knnMatch(desc, self.desc, k=2)
        good = [m for m, *rest in pairs if rest and m.distance < RATIO * rest[0].distance]
        if len(good) < MIN_INLIERS:
            return None
        obj = self.points[[m.trainIdx for m in good]]
        img = np.array([kps[m.queryIdx].pt for m in good], np.float64)
        ok, rvec, tvec, inliers = cv2.solvePnPRansac(obj, img, self.K, None, reprojectionError=MAX_REPROJ_PX,
                                                     iterationsCount=200, confidence=0.999, flags=cv2.SOLVEPNP_EPNP)
        if not ok or inliers is None or len(inliers) < MIN_INLIERS:
            return None
        idx = inliers[:, 0]
        ok, rvec, tvec = cv2.solvePnP(obj[idx], img[idx], self.K, None, rvec, tvec, useExtrinsicGuess=True,
                                      flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            return None
        rot, _ = cv2.Rodrigues(rvec)
        centre = _optical_to_robot(-rot.T @ tvec[:, 0], self.camera.pitch_deg)
        axis = _optical_to_robot(rot.T @ np.array([0.0, 0.0, 1.0]), self.camera.pitch_deg)
        if abs(float(centre[2])) > MAX_HEIGHT_JUMP_M:
            return None
        return np.array([centre[0], centre[1], math.atan2(axis[1], axis[0])])


def anchored_path(path: np.ndarray, frames: np.ndarray, registrar: FirstViewRegistrar, tries: int = 12,
                  step: int = 4) -> tuple[np.ndarray, int | None]:
    """`path` (N, 4: forward, left, z, yaw in the start frame) with its end re-anchored: the latest of the last
    frames (every `step`-th, at most `tries`) that registers against I_0 fixes where the camera was then, and the
    path's own motion after it is carried over from there. Returns the path (unchanged when no frame
    registers) and the registered frame's index."""
    last = len(path) - 1
    for k in range(last, max(0, last - tries * step), -step):
        pose = registrar.pose(frames[k])
        if pose is None:
            continue
        off = float(np.hypot(*(pose[:2] - path[k, :2])))
        if off > AGREE_FRACTION * float(np.hypot(*path[k, :2])) + AGREE_M or abs(math.degrees(pose[2] - path[k, 3])) > AGREE_DEG:
            continue
        out = path.copy()
        dyaw = pose[2] - path[k, 3]
        c, s = math.cos(dyaw), math.sin(dyaw)
        rel = path[k:, :2] - path[k, :2]
        out[k:, 0] = pose[0] + c * rel[:, 0] - s * rel[:, 1]
        out[k:, 1] = pose[1] + s * rel[:, 0] + c * rel[:, 1]
        out[k:, 3] = path[k:, 3] + dyaw
        return out, k
    return path, None
