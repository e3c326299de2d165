"""Keypoints on the target object: a uniform grid inside its box, kept on the object mask.

As in the paper (and Im2Flow2Act), the points a flow describes are a uniform Nx × Ny grid
inside the target's first-frame box; only grid points that land on the object are kept,
then the set is resampled to a fixed N so every flow has the same shape. At 128 × 128 the
objects are small (5–15 px boxes), so the grid is finer than the pixels: points are
sub-pixel, which the trackers handle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["KeypointConfig", "KeypointError", "grid_keypoints", "resample_indices"]


class KeypointError(ValueError):
    """A mask or box from which no keypoints can be drawn."""


@dataclass(frozen=True)
class KeypointConfig:
    """Attributes:
    nx, ny: grid columns and rows inside the box (paper default 16 × 16).
    n_points: N, the fixed number of keypoints returned.
    min_grid_points: when fewer grid points than this land on the mask (an object a few
        pixels wide), the centres of the mask's pixels are used instead.
    """

    nx: int = 16
    ny: int = 16
    n_points: int = 256
    min_grid_points: int = 8

    def __post_init__(self) -> None:
        if self.nx < 1 or self.ny < 1:
            raise ValueError(f"grid must be at least 1 × 1, got {self.nx} × {self.ny}")
        if self.n_points < 1:
            raise ValueError(f"n_points must be ≥ 1, got {self.n_points}")
        if self.min_grid_points < 1:
            raise ValueError(f"min_grid_points must be ≥ 1, got {self.min_grid_points}")


def resample_indices(n_have: int, n_want: int, rng: np.random.Generator | None = None) -> np.ndarray:
    """Indices that turn ``n_have`` items into exactly ``n_want``.

    Without ``rng`` the choice is deterministic and spread evenly: a subsample keeps
    evenly spaced items, an upsample repeats each item ⌊n_want/n_have⌋ or one more times
    (in order). With ``rng`` the items are drawn at random (without replacement when
    subsampling; every item at least once, then random repeats, when upsampling).

    Returns:
        (n_want,) int64 indices into the ``n_have`` items.
    """
    if n_have < 1:
        raise KeypointError("cannot resample an empty set of points")
    if rng is None:
        # floor(i · n_have / n_want) is evenly spaced when subsampling and a balanced
        # repetition when upsampling.
        return (np.arange(n_want, dtype=np.int64) * n_have) // n_want
    if n_have >= n_want:
        return np.sort(rng.choice(n_have, size=n_want, replace=False)).astype(np.int64)
    extra = rng.choice(n_have, size=n_want - n_have, replace=True)
    return np.sort(np.concatenate([np.arange(n_have), extra])).astype(np.int64)


def grid_keypoints(
    mask: np.ndarray,
    box_xyxy_px,
    cfg: KeypointConfig | None = None,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Grid keypoints of one object.

    Args:
        mask: (H, W) bool pixels of the object.
        box_xyxy_px: (x_min, y_min, x_max, y_max) box in pixel edges (see :class:`sadiff_core.perception.boxes.Box`).
        cfg: grid size and N.
        rng: random resampling when given; deterministic otherwise.
    Returns:
        (N, 2) float32 pixel coordinates (x right, y down; pixel centres at +0.5), each on
        a mask pixel.
    Raises:
        KeypointError: an empty mask, or a box that does not span an area.
    """
    cfg = cfg or KeypointConfig()
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise KeypointError(f"mask must be (H, W), got shape {mask.shape}")
    if not mask.any():
        raise KeypointError("the object mask is empty: the object is not visible, so no keypoints can be placed on it")
    x0, y0, x1, y1 = (float(v) for v in box_xyxy_px)
    if not (x1 > x0 and y1 > y0):
        raise KeypointError(f"box must have x_max > x_min and y_max > y_min, got {box_xyxy_px}")
    h, w = mask.shape
    # Cell centres of an nx × ny grid over the box.
    gx = x0 + (np.arange(cfg.nx) + 0.5) * (x1 - x0) / cfg.nx
    gy = y0 + (np.arange(cfg.ny) + 0.5) * (y1 - y0) / cfg.ny
    uv = np.stack(np.meshgrid(gx, gy, indexing="xy"), axis=-1).reshape(-1, 2)  # row-major: y outer
    col = np.floor(uv[:, 0]).astype(int)
    row = np.floor(uv[:, 1]).astype(int)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    on = np.zeros(len(uv), dtype=bool)
    on[inside] = mask[row[inside], col[inside]]
    pts = uv[on]
    if len(pts) < cfg.min_grid_points:
        # A tiny object: the grid misses it, so take the centres of its pixels (those in the
        # box, or all of them when the box and mask do not overlap).
        in_box = np.zeros_like(mask)
        in_box[
            max(0, int(np.floor(y0))) : max(0, int(np.ceil(y1))), max(0, int(np.floor(x0))) : max(0, int(np.ceil(x1)))
        ] = True
        rows, cols = np.nonzero(mask & in_box)
        if len(rows) == 0:
            rows, cols = np.nonzero(mask)
        pts = np.stack([cols + 0.5, rows + 0.5], axis=1).astype(np.float64)
    idx = resample_indices(len(pts), cfg.n_points, rng)
    return pts[idx].astype(np.float32)
