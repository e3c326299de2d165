"""One RGB-D observation with calibration: what a real robot's camera would give the pipeline."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Observation", "ObservationError", "project_points"]


class ObservationError(ValueError):
    """An observation whose arrays do not fit together."""


@dataclass
class Observation:
    """An RGB-D frame from a calibrated camera.

    Attributes:
        rgb: (H, W, 3) uint8 colour image.
        depth_m: (H, W) float32 metric depth along the optical axis; 0 or NaN where unknown.
        K: (3, 3) float64 pinhole intrinsics at this resolution (OpenCV convention).
        T_base_cam: (4, 4) float64 maps OpenCV camera-frame points into the robot base frame.
        seg: (H, W) int16 index into ``object_names`` of the object seen at each pixel, −1 for
            none; only simulated observations have it.
        object_names: names ``seg`` indexes.
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    K: np.ndarray
    T_base_cam: np.ndarray
    seg: np.ndarray | None = None
    object_names: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.rgb.ndim != 3 or self.rgb.shape[2] != 3 or self.rgb.dtype != np.uint8:
            raise ObservationError(f"rgb must be (H, W, 3) uint8, got {self.rgb.shape} {self.rgb.dtype}")
        h, w = self.rgb.shape[:2]
        if self.depth_m.shape != (h, w):
            raise ObservationError(f"depth_m must be {(h, w)} like rgb, got {self.depth_m.shape}")
        self.depth_m = np.asarray(self.depth_m, dtype=np.float32)
        self.K = np.asarray(self.K, dtype=np.float64)
        self.T_base_cam = np.asarray(self.T_base_cam, dtype=np.float64)
        if self.K.shape != (3, 3) or self.T_base_cam.shape != (4, 4):
            raise ObservationError(
                f"K must be (3, 3) and T_base_cam (4, 4), got {self.K.shape}, {self.T_base_cam.shape}"
            )
        if self.seg is not None and self.seg.shape != (h, w):
            raise ObservationError(f"seg must be {(h, w)} like rgb, got {self.seg.shape}")

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.rgb.shape[1], self.rgb.shape[0]

    def mask(self, name: str) -> np.ndarray:
        """(H, W) bool pixels of object ``name`` (needs ``seg``)."""
        if self.seg is None:
            raise ObservationError("this observation has no segmentation")
        return self.seg == self.object_names.index(name)

    def points_cam(self, uv_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Back-project pixels with the depth map.

        Args:
            uv_px: (N, 2) pixel coordinates (x right, y down; pixel centres at +0.5).
        Returns:
            xyz_cam: (N, 3) camera-frame points, metres; valid: (N,) bool where depth was known.
        """
        uv = np.asarray(uv_px, dtype=np.float64)
        h, w = self.depth_m.shape
        col = np.clip(np.floor(uv[:, 0]).astype(int), 0, w - 1)
        row = np.clip(np.floor(uv[:, 1]).astype(int), 0, h - 1)
        z = self.depth_m[row, col].astype(np.float64)
        valid = np.isfinite(z) & (z > 0)
        z = np.where(valid, z, 0.0)
        x = (uv[:, 0] - self.K[0, 2]) / self.K[0, 0] * z
        y = (uv[:, 1] - self.K[1, 2]) / self.K[1, 1] * z
        return np.stack([x, y, z], axis=1), valid

    def pixel_points_base(self) -> tuple[np.ndarray, np.ndarray]:
        """Every pixel back-projected into the base frame.

        Returns:
            xyz_base: (H·W, 3) metres, row-major; valid: (H·W,) bool where depth was known.
        """
        h, w = self.depth_m.shape
        rows, cols = np.mgrid[0:h, 0:w]
        xyz_cam, valid = self.points_cam(np.stack([cols.ravel() + 0.5, rows.ravel() + 0.5], axis=1))
        T = self.T_base_cam
        return xyz_cam @ T[:3, :3].T + T[:3, 3], valid


def project_points(K: np.ndarray, T_base_cam: np.ndarray, xyz_base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project base-frame points into the image.

    Args:
        xyz_base: (..., 3) points in the base frame, metres.
    Returns:
        uv_px: (..., 2) pixel coordinates; z_cam_m: (...,) depth along the optical axis.
    """
    T_cam_base = np.linalg.inv(T_base_cam)
    p = xyz_base @ T_cam_base[:3, :3].T + T_cam_base[:3, 3]
    z = p[..., 2]
    uv = (p[..., :2] / np.where(np.abs(z) < 1e-9, 1e-9, z)[..., None]) * np.diag(K)[:2] + K[:2, 2]
    return uv, z
