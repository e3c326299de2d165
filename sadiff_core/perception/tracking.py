"""Point trackers: ground truth from simulation, and OpenCV pyramidal Lucas–Kanade for videos.

The paper tracks its grid keypoints with TAPIR. Here the training flow comes from the
simulator itself (:func:`track_ground_truth`: points attached to the object's body, carried
through its recorded poses and projected), and :func:`track_lk` is the tracker a user runs
on a video of their own (OpenCV's ``calcOpticalFlowPyrLK``, a well-kept implementation).

Pixel convention: x right, y down, pixel centres at +0.5 (as the rest of ``sadiff_core``).
OpenCV puts pixel centres at integers; :func:`track_lk` converts at its boundary.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from robot.camera import project_points

__all__ = ["TrackingError", "GTTrackConfig", "GTTracks", "track_ground_truth", "LKConfig", "track_lk"]


class TrackingError(ValueError):
    """Inputs a tracker cannot work with."""


# ---------------------------------------------------------------------------- ground truth
@dataclass(frozen=True)
class GTTrackConfig:
    """Visibility test of the ground-truth tracker.

    A point is visible when it projects into the image, in front of the camera, and the
    surface rendered at its pixel does not hide it:

    * the pixel shows the tracked object itself (needs its masks) and the point's camera
      depth is at most the rendered depth + ``visibility_tol_m`` (sub-pixel sampling of a
      slanted surface; the object's own far side is hidden by more than that), or
    * the rendered surface there is not in front of the point by more than
      ``occluder_eps_m`` (the point sits on a silhouette edge and the pixel centre sees the
      background behind it).

    So a finger pad or a frame a few millimetres in front of the object does hide it. Without
    masks the test is the plain depth test with ``visibility_tol_m``.

    Attributes:
        visibility_tol_m: tolerance where the pixel shows the object itself (a few mm to 1 cm).
        occluder_eps_m: how far in front another surface may be and still not count as
            hiding the point (depth rounding only).
    """

    visibility_tol_m: float = 0.01
    occluder_eps_m: float = 0.002

    def __post_init__(self) -> None:
        if not (0.0 < self.visibility_tol_m <= 0.1):
            raise ValueError(f"visibility_tol_m must lie in (0, 0.1] m, got {self.visibility_tol_m}")
        if not (0.0 <= self.occluder_eps_m <= self.visibility_tol_m):
            raise ValueError(f"occluder_eps_m must lie in [0, visibility_tol_m], got {self.occluder_eps_m}")


@dataclass
class GTTracks:
    """Ground-truth tracks of N object-attached points over T frames.

    Attributes:
        flow_px: (T, N, 2) float32 pixel positions; frame 0 equals the input keypoints.
        visible: (T, N) bool in the image and not occluded (depth test); all True at frame 0
            when no depth frames were given for visibility.
        xyz_body_m: (N, 3) float64 the points in the body frame of the tracked part at frame 0.
        xyz_base_m: (T, N, 3) float64 the points in the base frame at each frame.
    """

    flow_px: np.ndarray
    visible: np.ndarray
    xyz_body_m: np.ndarray
    xyz_base_m: np.ndarray


def _sample_nearest(img: np.ndarray, uv_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Values of a (H, W) image at (..., 2) pixel positions (the pixel containing each point).

    Returns values (...,) and inside (...,) bool; values outside the image are NaN.
    """
    h, w = img.shape
    col = np.floor(uv_px[..., 0]).astype(np.int64)
    row = np.floor(uv_px[..., 1]).astype(np.int64)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h) & np.isfinite(uv_px).all(-1)
    vals = np.full(uv_px.shape[:-1], np.nan, dtype=np.float64)
    vals[inside] = img[row[inside], col[inside]]
    return vals, inside


def track_ground_truth(
    points0_px: np.ndarray,
    depth0_m: np.ndarray,
    K: np.ndarray,
    T_base_cam: np.ndarray,
    T_base_body: np.ndarray,
    depths_m: np.ndarray | None = None,
    target_masks: np.ndarray | None = None,
    cfg: GTTrackConfig | None = None,
) -> GTTracks:
    """Track points attached to a rigid body through its recorded poses.

    The points are back-projected with the first depth frame into the camera frame, mapped
    to the base frame by ``T_base_cam``, expressed in the body frame of the tracked part at
    frame 0, carried through its poses and projected back.

    Args:
        points0_px: (N, 2) first-frame pixel positions (on the body).
        depth0_m: (H, W) first-frame metric depth.
        K: (3, 3) intrinsics at the image size; T_base_cam: (4, 4) camera → base.
        T_base_body: (T, 4, 4) poses of the tracked body in the base frame, frame 0 first.
        depths_m: (T, H, W) rendered depth of each frame, for the visibility test; None skips
            the occlusion test (visibility = inside the image, in front of the camera).
        target_masks: (T, H, W) bool pixels of the tracked body in each frame (see
            :class:`GTTrackConfig` for how they sharpen the test); None: plain depth test.
        cfg: visibility tolerances.
    Returns:
        :class:`GTTracks`.
    Raises:
        TrackingError: mismatched shapes, or a keypoint without depth (not on any surface).
    """
    cfg = cfg or GTTrackConfig()
    p0 = np.asarray(points0_px, dtype=np.float64)
    depth0_m = np.asarray(depth0_m)
    T_base_body = np.asarray(T_base_body, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    T_base_cam = np.asarray(T_base_cam, dtype=np.float64)
    if p0.ndim != 2 or p0.shape[1] != 2:
        raise TrackingError(f"points0_px must be (N, 2), got {p0.shape}")
    if depth0_m.ndim != 2:
        raise TrackingError(f"depth0_m must be (H, W), got {depth0_m.shape}")
    if T_base_body.ndim != 3 or T_base_body.shape[1:] != (4, 4):
        raise TrackingError(f"T_base_body must be (T, 4, 4), got {T_base_body.shape}")
    n_frames = len(T_base_body)
    if depths_m is not None and np.shape(depths_m) != (n_frames, *depth0_m.shape):
        raise TrackingError(f"depths_m must be {(n_frames, *depth0_m.shape)}, got {np.shape(depths_m)}")
    if target_masks is not None and (depths_m is None or np.shape(target_masks) != np.shape(depths_m)):
        raise TrackingError(
            f"target_masks must come with depths_m and be {(n_frames, *depth0_m.shape)}, got {np.shape(target_masks)}"
        )

    z0, inside0 = _sample_nearest(depth0_m, p0)
    bad = ~inside0 | ~np.isfinite(z0) | (z0 <= 0)
    if bad.any():
        raise TrackingError(
            f"{int(bad.sum())} of {len(p0)} keypoints have no depth (outside the image or on empty "
            f"space, first at {p0[np.argmax(bad)].tolist()}); keypoints must lie on a surface"
        )
    xyz_cam = np.stack([(p0[:, 0] - K[0, 2]) / K[0, 0] * z0, (p0[:, 1] - K[1, 2]) / K[1, 1] * z0, z0], axis=1)
    xyz_base0 = xyz_cam @ T_base_cam[:3, :3].T + T_base_cam[:3, 3]
    T_body0_base = np.linalg.inv(T_base_body[0])
    xyz_body = xyz_base0 @ T_body0_base[:3, :3].T + T_body0_base[:3, 3]
    # (T, N, 3): each frame's pose applied to the body-frame points.
    xyz_base = np.einsum("tij,nj->tni", T_base_body[:, :3, :3], xyz_body) + T_base_body[:, None, :3, 3]
    uv, z_cam = project_points(K, T_base_cam, xyz_base)
    h, w = depth0_m.shape
    in_img = (uv[..., 0] >= 0) & (uv[..., 0] < w) & (uv[..., 1] >= 0) & (uv[..., 1] < h) & (z_cam > 0)
    visible = in_img.copy()
    if depths_m is not None:
        for t in range(n_frames):
            d, _ = _sample_nearest(np.asarray(depths_m[t]), uv[t])
            ok = np.isfinite(d)
            if target_masks is None:
                ok &= z_cam[t] <= d + cfg.visibility_tol_m
            else:
                on_target, _ = _sample_nearest(np.asarray(target_masks[t], dtype=np.float64), uv[t])
                on_target = on_target > 0.5
                ok &= (on_target & (z_cam[t] <= d + cfg.visibility_tol_m)) | (z_cam[t] <= d + cfg.occluder_eps_m)
            visible[t] &= ok
    uv[0] = p0  # exact at frame 0 (the round trip differs by float rounding only)
    return GTTracks(flow_px=uv.astype(np.float32), visible=visible, xyz_body_m=xyz_body, xyz_base_m=xyz_base)


# ---------------------------------------------------------------------------- Lucas–Kanade
@dataclass(frozen=True)
class LKConfig:
    """Pyramidal Lucas–Kanade settings (OpenCV ``calcOpticalFlowPyrLK``).

    Attributes:
        win_size_px: (width, height) of the search window at each pyramid level, odd pixels.
            Objects at 128 × 128 are 5–15 px wide: a small window keeps the background out.
        max_level: pyramid levels above the full image (0 = no pyramid).
        max_iter, eps: termination criteria of the iterative search.
        min_eig_threshold: OpenCV's threshold on the window's minimum eigenvalue; weaker
            (textureless) windows are reported lost.
        fb_threshold_px: forward–backward check: a point whose backward track misses its
            start by more than this is marked lost; None turns the check off.
    """

    win_size_px: tuple[int, int] = (9, 9)
    max_level: int = 2
    max_iter: int = 30
    eps: float = 0.01
    min_eig_threshold: float = 1e-4
    fb_threshold_px: float | None = 1.0

    def __post_init__(self) -> None:
        if len(self.win_size_px) != 2 or any(int(s) < 3 or int(s) % 2 == 0 for s in self.win_size_px):
            raise ValueError(f"win_size_px must be two odd sizes ≥ 3, got {self.win_size_px}")
        if not (0 <= self.max_level <= 8):
            raise ValueError(f"max_level must lie in 0…8, got {self.max_level}")
        if self.max_iter < 1 or self.eps <= 0:
            raise ValueError("max_iter must be ≥ 1 and eps > 0")
        if self.fb_threshold_px is not None and self.fb_threshold_px <= 0:
            raise ValueError("fb_threshold_px must be > 0 or None")

    def cv_kwargs(self) -> dict:
        return dict(
            winSize=tuple(int(s) for s in self.win_size_px),
            maxLevel=int(self.max_level),
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, int(self.max_iter), float(self.eps)),
            minEigThreshold=float(self.min_eig_threshold),
        )


def _gray(frame: np.ndarray) -> np.ndarray:
    if frame.ndim == 2:
        return frame
    return cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)


def track_lk(
    frames_rgb: np.ndarray, points0_px: np.ndarray, cfg: LKConfig | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Track points forward through a video, frame to frame, with pyramidal LK.

    A point LK loses in a frame keeps its last position and is tried again from there in the
    next frame.

    Args:
        frames_rgb: (F, H, W, 3) uint8 video (or (F, H, W) grayscale).
        points0_px: (N, 2) positions in frame 0 (pixel centres at +0.5).
        cfg: LK settings.
    Returns:
        tracks_px: (F, N, 2) float32 positions (frame 0 = ``points0_px``);
        status: (F, N) bool, True where LK (and the forward–backward check) tracked the point.
    """
    cfg = cfg or LKConfig()
    frames = np.asarray(frames_rgb)
    if frames.dtype != np.uint8 or frames.ndim not in (3, 4) or (frames.ndim == 4 and frames.shape[-1] != 3):
        raise TrackingError(f"frames_rgb must be (F, H, W, 3) or (F, H, W) uint8, got {frames.shape} {frames.dtype}")
    p0 = np.asarray(points0_px, dtype=np.float32)
    if p0.ndim != 2 or p0.shape[1] != 2:
        raise TrackingError(f"points0_px must be (N, 2), got {p0.shape}")
    n_frames, n = len(frames), len(p0)
    tracks = np.empty((n_frames, n, 2), dtype=np.float32)
    status = np.zeros((n_frames, n), dtype=bool)
    tracks[0], status[0] = p0, True
    kw = cfg.cv_kwargs()
    prev_img = _gray(frames[0])
    prev = (p0 - 0.5).reshape(-1, 1, 2)  # OpenCV pixel centres at integers
    for f in range(1, n_frames):
        img = _gray(frames[f])
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(prev_img, img, prev, None, **kw)
        ok = st.reshape(-1).astype(bool) & np.isfinite(nxt).reshape(n, 2).all(1)
        if cfg.fb_threshold_px is not None:
            back, st_b, _ = cv2.calcOpticalFlowPyrLK(img, prev_img, nxt, None, **kw)
            fb_err = np.linalg.norm((back - prev).reshape(n, 2), axis=1)
            ok &= st_b.reshape(-1).astype(bool) & (fb_err <= cfg.fb_threshold_px)
        cur = np.where(ok[:, None, None], nxt, prev)
        tracks[f] = cur.reshape(n, 2) + 0.5
        status[f] = ok
        prev_img, prev = img, cur.astype(np.float32)
    return tracks, status
