"""Anytime visual odometry with OpenCV: GFTT corners tracked by pyramidal Lucas-Kanade.

The knob is the maximum number of features (SVO's "max corners"); a second knob is the
number of pyramid levels of the tracker. Metric scale comes from a depth source:

* ``"ground"`` — a downward camera over flat ground (the world plane z = 0) with a
  rangefinder along the optical axis (``SensorFrame.range_m``), or else the camera's height
  above the ground from elsewhere (``height_m``: the autopilot's altitude): keyframe
  features are intersected with the ground;
* ``"rgbd"`` — a depth image registered to the camera;
* ``"stereo"`` — a second camera (``SensorFrame.right_image``): features are tracked
  into it and triangulated;
* ``"mono"`` — none: the essential matrix between frames (RANSAC), translation of unit
  length per step (align with a similarity transform afterwards).

Metric modes track 2-D features against the 3-D points of the last keyframe and solve
PnP with RANSAC each frame; a new keyframe is made when too few tracks remain. After a
loss (too few features, PnP failure) the next frame starts a new keyframe from the last
valid pose (recovery; that frame's estimate is invalid, "recovering": its pose is the old
one, not a measurement). A planar scene is degenerate for the essential matrix, so a
downward camera should use ``"ground"``. Frames: see :mod:`onboard.estimation.base`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np

from onboard.estimation.base import Camera, PoseEstimate, SensorFrame, SettingError, velocity_between

DEPTH_SOURCES = ("ground", "rgbd", "stereo", "mono")


@dataclass(frozen=True)
class VOSetting:
    """One knob setting: features kept and tracker pyramid levels."""

    max_features: int
    pyramid_levels: int = 3

    @property
    def name(self) -> str:
        return str(self.max_features) if self.pyramid_levels == 3 else f"{self.max_features}/L{self.pyramid_levels}"

    @classmethod
    def parse(cls, text: str) -> "VOSetting":
        """"200" or "200/L2"."""
        try:
            if "/L" in text:
                n, levels = text.split("/L")
                return cls(int(n), int(levels))
            return cls(int(text))
        except ValueError:
            raise SettingError(f"VO setting {text!r}: expected N or N/Lk (N features, k pyramid levels)") from None


@dataclass
class VOConfig:
    """Tuning that is not a knob (pixels unless stated)."""

    min_features: int = 12  # fewer tracked features than this: invalid
    min_inliers: int = 10  # fewer PnP / essential-matrix inliers: invalid
    min_inlier_ratio: float = 0.3  # fewer inliers than this share of the tracks: invalid (garbage frames)
    keyframe_ratio: float = 0.6  # new keyframe when tracks fall below this share of max_features
    ransac_px: float = 2.0
    fb_check_px: float = 1.0  # forward-backward tracking error allowed
    min_distance_px: float = 8.0
    quality: float = 0.01
    window_px: int = 21
    detect_scale: int = 1  # corners are detected on the image shrunk by this factor, then refined at full size
    min_depth_m: float = 0.1
    max_depth_m: float = 40.0
    min_parallax_px: float = 0.5  # mono: below this median flow the step is degenerate

    def __post_init__(self) -> None:
        if self.detect_scale < 1 or self.window_px < 3:
            raise ValueError(f"VO parameters detect_scale (≥ 1) and window_px (≥ 3): got "
                             f"{self.detect_scale} and {self.window_px}")

    @classmethod
    def with_overrides(cls, overrides: dict[str, float]) -> "VOConfig":
        """The defaults with some fields replaced; ValueError naming an unknown field or a
        value of the wrong kind (a fraction for a whole-number field)."""
        base = cls()
        values = {}
        for name, value in overrides.items():
            if not hasattr(base, name):
                raise ValueError(f"unknown VO parameter {name!r}; known: {sorted(vars(base))}")
            kind = type(getattr(base, name))
            if isinstance(value, bool) or not isinstance(value, (int, float)) or (kind is int and value != int(value)):
                raise ValueError(f"VO parameter {name}: expected {'a whole number' if kind is int else 'a number'}, "
                                 f"got {value!r}")
            values[name] = kind(value)
        return cls(**values)


class VisualOdometry:
    """Anytime VO for one camera (see the module docstring).

    Args:
        camera: the reference camera's intrinsics.
        depth_source: one of ``DEPTH_SOURCES``.
        settings: knob settings, cheapest first (names like "100" or "100/L2").
        right_camera: the stereo partner (``"stereo"``), with ``T_cam0_self``.
    """

    def __init__(self, camera: Camera, depth_source: str = "rgbd",
                 settings: list[str] | None = None, config: VOConfig | None = None,
                 right_camera: Camera | None = None) -> None:
        if depth_source not in DEPTH_SOURCES:
            raise ValueError(f"depth_source must be one of {DEPTH_SOURCES}, got {depth_source!r}")
        if depth_source == "stereo" and (right_camera is None or right_camera.T_cam0_self is None):
            raise ValueError("stereo VO needs right_camera with T_cam0_self")
        self.camera, self.depth_source, self.right_camera = camera, depth_source, right_camera
        self.config = config or VOConfig()
        parsed = [VOSetting.parse(s) for s in (settings or ["50", "100", "200", "400"])]
        self._settings = {s.name: s for s in parsed}
        self.reset()

    @property
    def settings(self) -> list[str]:
        return list(self._settings)

    def reset(self, initial_pose: np.ndarray | None = None) -> None:
        self.T_wc = np.eye(4) if initial_pose is None else np.array(initial_pose, dtype=float)
        self.prev_image: np.ndarray | None = None
        self.pts2d = np.zeros((0, 2), np.float32)  # in the previous image (distorted pixels)
        self.pts3d = np.zeros((0, 3))  # world points (metric modes)
        self.need_keyframe = True
        self.last_valid: tuple[float, np.ndarray] | None = None

    # ------------------------------------------------------------------ helpers
    def _undistort(self, pts: np.ndarray, cam: Camera | None = None) -> np.ndarray:
        """Distorted pixels (N, 2) → normalised image coordinates (N, 2)."""
        cam = cam or self.camera
        if len(pts) == 0:
            return np.zeros((0, 2))
        return cv2.undistortPoints(pts.reshape(-1, 1, 2).astype(np.float64), cam.K, cam.dist).reshape(-1, 2)

    def _detect(self, image: np.ndarray, count: int, keep: np.ndarray) -> np.ndarray:
        """Up to ``count`` new corners away from the ``keep`` points."""
        if count <= 0:
            return np.zeros((0, 2), np.float32)
        f = self.config.detect_scale
        small = image if f == 1 else cv2.resize(image, None, fx=1 / f, fy=1 / f, interpolation=cv2.INTER_AREA)
        mask = np.full(small.shape[:2], 255, np.uint8)
        for x, y in keep:
            cv2.circle(mask, (int(x / f), int(y / f)), max(1, int(self.config.min_distance_px / f)), 0, -1)
        corners = cv2.goodFeaturesToTrack(small, maxCorners=int(count), qualityLevel=self.config.quality,
                                          minDistance=self.config.min_distance_px / f, mask=mask,
                                          blockSize=max(3, 7 // f | 1))
        if corners is None:
            return np.zeros((0, 2), np.float32)
        corners = corners * f
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 20, 0.03)
        cv2.cornerSubPix(image, corners, (5, 5), (-1, -1), criteria)
        return corners.reshape(-1, 2)

    def _track(self, prev: np.ndarray, cur: np.ndarray, pts: np.ndarray, levels: int) -> tuple[np.ndarray, np.ndarray]:
        """LK with a forward-backward check: (tracked points (N, 2), ok mask (N,))."""
        if len(pts) == 0:
            return pts, np.zeros(0, bool)
        win = (self.config.window_px, self.config.window_px)
        p0 = pts.reshape(-1, 1, 2).astype(np.float32)
        p1, st, _ = cv2.calcOpticalFlowPyrLK(prev, cur, p0, None, winSize=win, maxLevel=levels)
        back, st2, _ = cv2.calcOpticalFlowPyrLK(cur, prev, p1, None, winSize=win, maxLevel=levels)
        fb = np.linalg.norm((back - p0).reshape(-1, 2), axis=1)
        h, w = cur.shape[:2]
        p1 = p1.reshape(-1, 2)
        inside = (p1[:, 0] >= 0) & (p1[:, 0] < w) & (p1[:, 1] >= 0) & (p1[:, 1] < h)
        ok = (st.ravel() == 1) & (st2.ravel() == 1) & (fb < self.config.fb_check_px) & inside
        return p1, ok

    def _points3d(self, frame: SensorFrame, pts: np.ndarray, levels: int) -> tuple[np.ndarray, np.ndarray]:
        """World points for keyframe features: (points (N, 3), ok (N,)); NaN where unknown."""
        n = len(pts)
        out = np.full((n, 3), np.nan)
        if n == 0:
            return out, np.zeros(0, bool)
        rays = np.hstack([self._undistort(pts), np.ones((n, 1))])  # camera frame, z = 1
        R, c = self.T_wc[:3, :3], self.T_wc[:3, 3]
        cfg = self.config
        if self.depth_source == "rgbd":
            if frame.depth_m is None:
                return out, np.zeros(n, bool)
            ij = np.round(pts).astype(int)
            ij[:, 0] = np.clip(ij[:, 0], 0, frame.depth_m.shape[1] - 1)
            ij[:, 1] = np.clip(ij[:, 1], 0, frame.depth_m.shape[0] - 1)
            z = frame.depth_m[ij[:, 1], ij[:, 0]].astype(float)
            ok = np.isfinite(z) & (z > cfg.min_depth_m) & (z < cfg.max_depth_m)
            X_c = rays * np.where(ok, z, np.nan)[:, None]
        elif self.depth_source == "ground":
            axis = R[:, 2]  # optical axis in the world
            if frame.range_m is not None and np.isfinite(frame.range_m) and frame.range_m > 0:
                height = frame.range_m * max(-axis[2], 1e-6)  # camera height above z = 0
            elif frame.height_m is not None and np.isfinite(frame.height_m) and frame.height_m > 0:
                height = float(frame.height_m)
            else:
                return out, np.zeros(n, bool)
            c = np.array([c[0], c[1], height])
            self.T_wc[2, 3] = height
            d_w = rays @ R.T
            lam = -c[2] / np.where(d_w[:, 2] < -1e-6, d_w[:, 2], np.nan)
            X_w = c + lam[:, None] * d_w
            ok = np.isfinite(lam) & (lam > 0)
            return np.where(ok[:, None], X_w, np.nan), ok
        else:  # stereo
            if frame.right_image is None:
                return out, np.zeros(n, bool)
            right, ok = self._track(frame.image, frame.right_image, pts, levels)
            T_c0_c1 = self.right_camera.T_cam0_self
            T_c1_c0 = np.linalg.inv(T_c0_c1)
            P0 = np.hstack([np.eye(3), np.zeros((3, 1))])
            P1 = T_c1_c0[:3, :]
            n0 = self._undistort(pts)
            n1 = self._undistort(right, self.right_camera)
            Xh = cv2.triangulatePoints(P0, P1, n0.T, n1.T)
            X_c = (Xh[:3] / Xh[3]).T
            z = X_c[:, 2]
            ok &= np.isfinite(z) & (z > cfg.min_depth_m) & (z < cfg.max_depth_m)
            X_c = np.where(ok[:, None], X_c, np.nan)
        X_w = X_c @ R.T + c
        return X_w, ok

    # ------------------------------------------------------------------ one frame
    def estimate(self, frame: SensorFrame, setting: str) -> PoseEstimate:
        start, cpu0 = time.perf_counter(), time.thread_time()
        if setting not in self._settings:
            raise SettingError(f"unknown VO setting {setting!r}; known: {self.settings}")
        s = self._settings[setting]
        if frame.image is None or frame.image.ndim != 2 or frame.image.dtype != np.uint8:
            return self._result(frame, s, False, "no grey uint8 image in the frame", start, cpu0)
        if self.depth_source == "mono":
            valid, reason = self._mono_step(frame.image, s)
        else:
            valid, reason = self._metric_step(frame, s)
        self.prev_image = frame.image
        return self._result(frame, s, valid, reason, start, cpu0)

    def _result(self, frame, s, valid, reason, start, cpu0) -> PoseEstimate:
        vel = None
        if valid:
            vel = velocity_between(self.last_valid, frame.t_s, self.T_wc)
            self.last_valid = (frame.t_s, self.T_wc.copy())
        return PoseEstimate(t_s=frame.t_s, T_world_sensor=self.T_wc.copy(), valid=valid, reason=reason,
                            setting=s.name, compute_s=time.perf_counter() - start,
                            cpu_s=time.thread_time() - cpu0, features=len(self.pts2d), velocity_mps=vel)

    def _cap(self, s: VOSetting) -> None:
        """Switching to fewer features: keep the strongest (detection order)."""
        if len(self.pts2d) > s.max_features:
            self.pts2d = self.pts2d[:s.max_features]
            self.pts3d = self.pts3d[:s.max_features]

    def _keyframe(self, frame: SensorFrame, s: VOSetting) -> tuple[bool, str]:
        """Top up features in this frame and give them 3-D points from the depth source."""
        new = self._detect(frame.image, s.max_features - len(self.pts2d), self.pts2d)
        X, ok = self._points3d(frame, new, s.pyramid_levels)
        self.pts2d = np.vstack([self.pts2d, new[ok]]).astype(np.float32)
        self.pts3d = np.vstack([self.pts3d, X[ok]])
        self.need_keyframe = False
        if len(self.pts2d) < self.config.min_features:
            self.need_keyframe = True
            if len(new) and not ok.any():
                return False, "no depth for the features (depth source missing or out of range)"
            return False, "too few features"
        return True, ""

    def _metric_step(self, frame: SensorFrame, s: VOSetting) -> tuple[bool, str]:
        self._cap(s)
        if self.prev_image is None or self.need_keyframe or len(self.pts2d) == 0:
            recovering = self.prev_image is not None  # after a loss, not a (re)start
            self.pts2d = np.zeros((0, 2), np.float32)
            self.pts3d = np.zeros((0, 3))
            valid, reason = self._keyframe(frame, s)
            if valid and recovering:  # the pose is the last valid one, not a measurement of this frame
                return False, "recovering: new keyframe at the last valid pose"
            return valid, reason
        tracked, ok = self._track(self.prev_image, frame.image, self.pts2d, s.pyramid_levels)
        pts2d, pts3d = tracked[ok], self.pts3d[ok]
        if len(pts2d) < self.config.min_features:
            self.need_keyframe = True
            self.pts2d, self.pts3d = pts2d, pts3d
            return False, f"too few features tracked ({len(pts2d)})"
        und = self._undistort(pts2d)
        if self.depth_source == "ground":
            found, rvec, tvec, inliers = self._plane_pose(pts3d, und)
        else:
            R_cw = self.T_wc[:3, :3].T
            rvec, _ = cv2.Rodrigues(R_cw)
            tvec = (-R_cw @ self.T_wc[:3, 3]).reshape(3, 1)
            found, rvec, tvec, inliers = cv2.solvePnPRansac(
                pts3d, und, np.eye(3), None, rvec.copy(), tvec.copy(), useExtrinsicGuess=True,
                iterationsCount=100, reprojectionError=self.config.ransac_px / self.camera.fx,
                confidence=0.999, flags=cv2.SOLVEPNP_ITERATIVE)
        if not found or inliers is None or len(inliers) < max(self.config.min_inliers,
                                                              self.config.min_inlier_ratio * len(pts2d)):
            self.need_keyframe = True
            self.pts2d, self.pts3d = pts2d, pts3d
            return False, "tracking lost (PnP found too few inliers)"
        idx = inliers.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(pts3d[idx], und[idx], np.eye(3), None, rvec, tvec)
        R, _ = cv2.Rodrigues(rvec)
        T_cw = np.eye(4)
        T_cw[:3, :3], T_cw[:3, 3] = R, tvec.ravel()
        self.T_wc = np.linalg.inv(T_cw)
        self.pts2d, self.pts3d = pts2d[idx], pts3d[idx]
        if len(self.pts2d) < self.config.keyframe_ratio * s.max_features:
            self._keyframe(frame, s)  # top up from this (now located) frame
        return True, ""

    def _plane_pose(self, pts3d: np.ndarray, und: np.ndarray):
        """Pose from ground points (z = 0) by a RANSAC homography, decomposed: (ok, rvec, tvec, inliers).

        Planar PnP from minimal sets confuses tilt with translation; the homography
        H ∝ [r1 r2 t] from all inliers does not.
        """
        H, mask = cv2.findHomography(pts3d[:, :2], und, cv2.RANSAC, self.config.ransac_px / self.camera.fx)
        if H is None or mask is None:
            return False, None, None, None
        h1, h2, h3 = H[:, 0], H[:, 1], H[:, 2]
        scale = 2.0 / (np.linalg.norm(h1) + np.linalg.norm(h2))
        if h3[2] * scale < 0:  # the ground must lie in front of the camera
            scale = -scale
        r1, r2, t = h1 * scale, h2 * scale, h3 * scale
        U, _, Vt = np.linalg.svd(np.column_stack([r1, r2, np.cross(r1, r2)]))
        R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
        rvec, _ = cv2.Rodrigues(R)
        return True, rvec, t.reshape(3, 1), np.flatnonzero(mask.ravel())[:, None]

    def _mono_step(self, image: np.ndarray, s: VOSetting) -> tuple[bool, str]:
        self._cap(s)
        if self.prev_image is None:
            self.pts2d = self._detect(image, s.max_features, np.zeros((0, 2)))
            return (True, "") if len(self.pts2d) >= self.config.min_features else (False, "too few features")
        tracked, ok = self._track(self.prev_image, image, self.pts2d, s.pyramid_levels)
        p0, p1 = self.pts2d[ok], tracked[ok]
        valid, reason = True, ""
        if len(p1) < self.config.min_features:
            valid, reason = False, f"too few features tracked ({len(p1)})"
        elif np.median(np.linalg.norm(p1 - p0, axis=1)) < self.config.min_parallax_px:
            valid, reason = False, "degenerate geometry (no parallax)"
        else:
            n0, n1 = self._undistort(p0), self._undistort(p1)
            E, mask = cv2.findEssentialMat(n0, n1, np.eye(3), method=cv2.RANSAC, prob=0.999,
                                           threshold=self.config.ransac_px / self.camera.fx)
            if E is None or E.shape != (3, 3) or mask is None or int(mask.sum()) < self.config.min_inliers:
                valid, reason = False, "degenerate geometry (no essential matrix)"
            else:
                count, R, t, mask = cv2.recoverPose(E, n0, n1, np.eye(3), mask=mask)
                if count < self.config.min_inliers:
                    valid, reason = False, "degenerate geometry (pose not recovered)"
                else:
                    T_c1_c0 = np.eye(4)  # previous camera → current camera, unit translation
                    T_c1_c0[:3, :3], T_c1_c0[:3, 3] = R, t.ravel() / max(np.linalg.norm(t), 1e-12)
                    self.T_wc = self.T_wc @ np.linalg.inv(T_c1_c0)
                    keep = mask.ravel() > 0
                    p1 = p1[keep]
        self.pts2d = p1.astype(np.float32)
        if len(self.pts2d) < self.config.keyframe_ratio * s.max_features:
            new = self._detect(image, s.max_features - len(self.pts2d), self.pts2d)
            self.pts2d = np.vstack([self.pts2d, new]).astype(np.float32)
        return valid, reason
