"""Object masks from depth alone: the pixels of a box that stand off the supporting surface.

A real camera gives no segmentation render. Given the boxes of the objects (from the
operator, or any box detector) the pipeline still needs each object's pixels, for the
keypoint grid and for the object's 3D points. On a table top they are the pixels inside the
box that rise above the table: the table is the dominant plane of the depth image, found by
RANSAC, and an object pixel is one at least ``min_height_m`` above it.

Why written here: RANSAC plane fitting lives in Open3D or PCL, neither of which is in this
stack for one 30-line routine; OpenCV has no 3D plane RANSAC.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np

from robot.camera import Observation, ObservationError
from sadiff_core.perception.boxes import Box

__all__ = ["DepthMaskConfig", "SupportPlane", "support_plane", "masks_from_depth", "segmentation_from_boxes"]


@dataclass(frozen=True)
class DepthMaskConfig:
    """Attributes:
    inlier_m: a point within this distance of a candidate plane supports it.
    iterations: RANSAC hypotheses.
    max_points: depth points sampled for the fit (the fit needs a few thousand, not all).
    min_height_m: an object pixel stands at least this far above the plane, toward the camera.
    min_inlier_frac: fewer inliers than this fraction of the valid points: no plane is
        trusted, and every valid pixel of a box counts as the object's.
    seed: RANSAC's random seed (the masks are deterministic).
    """

    inlier_m: float = 0.006
    iterations: int = 200
    max_points: int = 6000
    min_height_m: float = 0.008
    min_inlier_frac: float = 0.2
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0 < self.inlier_m < 0.1 or not 0 <= self.min_height_m < 0.5:
            raise ValueError(
                f"inlier_m must lie in (0, 0.1) m and min_height_m in [0, 0.5) m, "
                f"got {self.inlier_m}, {self.min_height_m}"
            )
        if self.iterations < 1 or self.max_points < 3:
            raise ValueError(f"iterations must be ≥ 1 and max_points ≥ 3, got {self.iterations}, {self.max_points}")


@dataclass(frozen=True)
class SupportPlane:
    """A plane n·x = d in the base frame, n pointing toward the camera (metres).

    Attributes: normal: (3,) unit normal. offset_m: d. inlier_frac: share of the depth points on it.
    """

    normal: np.ndarray
    offset_m: float
    inlier_frac: float

    def height_m(self, xyz_base: np.ndarray) -> np.ndarray:
        """(N,) signed distance of (N, 3) points above the plane, metres."""
        return np.asarray(xyz_base) @ self.normal - self.offset_m


def support_plane(obs: Observation, config: DepthMaskConfig | None = None) -> SupportPlane | None:
    """The dominant plane of the depth image (the table), or None when no plane holds
    ``min_inlier_frac`` of the valid points (or there are too few)."""
    xyz, valid = obs.pixel_points_base()
    return _fit_plane(xyz[valid], obs.T_base_cam[:3, 3], config or DepthMaskConfig())


def _fit_plane(pts: np.ndarray, camera_base_m: np.ndarray, cfg: DepthMaskConfig) -> SupportPlane | None:
    """RANSAC over (N, 3) base-frame points, then a least-squares refit; the normal faces the camera."""
    if len(pts) < 3:
        return None
    rng = np.random.default_rng(cfg.seed)
    if len(pts) > cfg.max_points:
        pts = pts[rng.choice(len(pts), cfg.max_points, replace=False)]
    tri = pts[rng.integers(0, len(pts), size=(cfg.iterations, 3))]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-9
    if not ok.any():
        return None
    n, tri = n[ok] / norm[ok, None], tri[ok]
    d = np.einsum("ij,ij->i", n, tri[:, 0])
    counts = (np.abs(pts @ n.T - d) < cfg.inlier_m).sum(0)
    best = int(np.argmax(counts))
    inl = pts[np.abs(pts @ n[best] - d[best]) < cfg.inlier_m]
    # Least-squares refit on the inliers (their centroid and smallest principal axis).
    c = inl.mean(0)
    normal = np.linalg.svd(inl - c, full_matrices=False)[2][-1]
    if (camera_base_m - c) @ normal < 0:
        normal = -normal
    frac = float(np.mean(np.abs(pts @ normal - c @ normal) < cfg.inlier_m))
    if frac < cfg.min_inlier_frac:
        return None
    return SupportPlane(normal, float(c @ normal), frac)


def masks_from_depth(
    obs: Observation,
    boxes: Sequence[Box],
    config: DepthMaskConfig | None = None,
    plane: SupportPlane | None = None,
    flat: Collection[str] = (),
) -> dict[str, np.ndarray]:
    """Each box's object pixels: inside the box, with valid depth, above the support plane.

    Where boxes overlap, a pixel goes to the smallest box holding it (a small object in front
    of a large one is usually the nearer). Without a trusted plane every valid pixel of the
    box counts, as it does for the boxes named in ``flat`` (a goal marker or a mat lying on
    the table: nothing of it stands above the plane).

    Returns:
        name → (H, W) bool mask (possibly empty).
    """
    cfg = config or DepthMaskConfig()
    h, w = obs.depth_m.shape
    xyz, valid = obs.pixel_points_base()
    plane = plane if plane is not None else _fit_plane(xyz[valid], obs.T_base_cam[:3, 3], cfg)
    above = valid if plane is None else valid & (plane.height_m(xyz) >= cfg.min_height_m)
    above = above.reshape(h, w)
    owner = np.full((h, w), -1, np.int32)
    area = np.full((h, w), np.inf)
    for i, b in enumerate(boxes):
        x0, y0, x1, y1 = (int(round(v)) for v in b.xyxy_px)
        x0, y0, x1, y1 = max(0, x0), max(0, y0), min(w, x1), min(h, y1)
        if x1 <= x0 or y1 <= y0:
            continue
        sub = area[y0:y1, x0:x1]
        smaller = b.area_px < sub
        owner[y0:y1, x0:x1][smaller] = i
        sub[smaller] = b.area_px
    valid = valid.reshape(h, w)
    return {b.name: (owner == i) & (valid if b.name in flat else above) for i, b in enumerate(boxes)}


def segmentation_from_boxes(
    obs: Observation, boxes: Sequence[Box], config: DepthMaskConfig | None = None, flat: Collection[str] = ()
) -> Observation:
    """A copy of ``obs`` whose ``seg`` / ``object_names`` come from :func:`masks_from_depth`
    (``flat``: names of boxes lying flat on the table).

    Raises:
        ObservationError: two boxes share a name, or the depth image has no valid pixel.
    """
    names = [b.name for b in boxes]
    if len(set(names)) != len(names):
        raise ObservationError(f"box names must be unique, got {names}")
    if not np.any(np.isfinite(obs.depth_m) & (obs.depth_m > 0)):
        raise ObservationError("the depth image has no valid pixel (all zero or NaN): masks need depth")
    masks = masks_from_depth(obs, boxes, config, flat=flat)
    seg = np.full(obs.depth_m.shape, -1, np.int16)
    for i, name in enumerate(names):
        seg[masks[name]] = i
    return Observation(obs.rgb, obs.depth_m, obs.K, obs.T_base_cam, seg, names)
