"""Headless RGB, metric depth and segmentation rendering of a MuJoCo camera.

Rendering runs through ``MUJOCO_GL=egl`` (Mesa on the CPU here); it is set before MuJoCo
creates its first context if the user has not chosen a backend.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from robot.camera import Observation  # noqa: E402

__all__ = ["RenderConfig", "CameraRenderer"]


@dataclass(frozen=True)
class RenderConfig:
    """Attributes:
    width_px, height_px: image size (model default 128 × 128).
    camera: MuJoCo camera name.
    depth_noise_m: std of Gaussian noise added to depth (0 = exact simulator depth).
    """

    width_px: int = 128
    height_px: int = 128
    camera: str = "front"
    depth_noise_m: float = 0.0

    def __post_init__(self) -> None:
        if not (8 <= self.width_px <= 1280 and 8 <= self.height_px <= 960):
            raise ValueError(f"image size must lie within 8…1280 × 8…960, got {self.width_px}×{self.height_px}")
        if self.depth_noise_m < 0:
            raise ValueError("depth_noise_m must be ≥ 0")


class CameraRenderer:
    """Renders observations of one compiled model from one fixed camera.

    Args:
        model: compiled MuJoCo model (its offscreen buffer must be at least the image size).
        K: (3, 3) intrinsics at the render size; T_base_cam: (4, 4) extrinsics.
        geom_object: (ngeom,) object index of each geom (−1 for robot, table, …).
        object_names: names those indices refer to.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        K: np.ndarray,
        T_base_cam: np.ndarray,
        geom_object: np.ndarray,
        object_names: list[str],
        cfg: RenderConfig | None = None,
    ) -> None:
        self.cfg = cfg or RenderConfig()
        self.model = model
        self.K = np.asarray(K, float)
        self.T_base_cam = np.asarray(T_base_cam, float)
        self.geom_object = np.asarray(geom_object, dtype=np.int16)
        self.object_names = list(object_names)
        self._renderer = mujoco.Renderer(model, self.cfg.height_px, self.cfg.width_px)
        self._rng = np.random.default_rng(0)

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> "CameraRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def rgb(self, data: mujoco.MjData) -> np.ndarray:
        """(H, W, 3) uint8."""
        r = self._renderer
        r.update_scene(data, self.cfg.camera)
        return r.render().copy()

    def depth(self, data: mujoco.MjData) -> np.ndarray:
        """(H, W) float32 metric depth along the optical axis."""
        r = self._renderer
        r.enable_depth_rendering()
        try:
            r.update_scene(data, self.cfg.camera)
            d = r.render().astype(np.float32)
        finally:
            r.disable_depth_rendering()
        if self.cfg.depth_noise_m > 0:
            d = d + self._rng.normal(0.0, self.cfg.depth_noise_m, d.shape).astype(np.float32)
        return d

    def segmentation(self, data: mujoco.MjData) -> np.ndarray:
        """(H, W) int16 object index per pixel, −1 where no task or distractor object is seen."""
        r = self._renderer
        r.enable_segmentation_rendering()
        try:
            r.update_scene(data, self.cfg.camera)
            ids = r.render()
        finally:
            r.disable_segmentation_rendering()
        geom = ids[..., 0]
        # int(): comparing an array with the pybind enum itself goes element by element in Python (~10 ms).
        is_geom = (ids[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & (geom >= 0)
        out = np.full(geom.shape, -1, dtype=np.int16)
        out[is_geom] = self.geom_object[geom[is_geom]]
        return out

    def observe(self, data: mujoco.MjData, *, with_seg: bool = True) -> Observation:
        """RGB, depth and (optionally) segmentation of the current state."""
        return Observation(
            rgb=self.rgb(data),
            depth_m=self.depth(data),
            K=self.K,
            T_base_cam=self.T_base_cam,
            seg=self.segmentation(data) if with_seg else None,
            object_names=self.object_names,
        )
