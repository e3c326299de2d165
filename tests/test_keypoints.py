"""Grid keypoints on synthetic masks."""

from __future__ import annotations

import numpy as np
import pytest

from sadiff_core.perception.boxes import box_from_mask
from sadiff_core.perception.keypoints import KeypointConfig, KeypointError, grid_keypoints, resample_indices


def disc_mask(h=64, w=64, cx=20.0, cy=30.0, r=5.0) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w] + 0.5
    return (xx - cx) ** 2 + (yy - cy) ** 2 <= r**2


def on_mask(mask: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return mask[np.floor(pts[:, 1]).astype(int), np.floor(pts[:, 0]).astype(int)]


def test_grid_points_lie_on_the_mask_inside_the_box_and_are_exactly_n():
    mask = disc_mask()
    box = box_from_mask(mask)
    pts = grid_keypoints(mask, box, KeypointConfig(nx=16, ny=16, n_points=256))
    assert pts.shape == (256, 2) and pts.dtype == np.float32
    assert on_mask(mask, pts).all()
    x0, y0, x1, y1 = box
    assert (pts[:, 0] > x0).all() and (pts[:, 0] < x1).all() and (pts[:, 1] > y0).all() and (pts[:, 1] < y1).all()
    # The box is 10 px wide: a 16 × 16 grid is sub-pixel, and the disc keeps ~π/4 of it.
    assert 150 <= len(np.unique(pts, axis=0)) < 256
    # Cell centres of the grid: (x − x0) / cell − 0.5 is an integer column index.
    col = (pts[:, 0] - x0) / ((x1 - x0) / 16) - 0.5
    row = (pts[:, 1] - y0) / ((y1 - y0) / 16) - 0.5
    np.testing.assert_allclose(col, np.round(col), atol=1e-4)
    np.testing.assert_allclose(row, np.round(row), atol=1e-4)


def test_resampling_is_deterministic_and_subsamples_evenly():
    mask = np.zeros((64, 64), bool)
    mask[10:50, 5:45] = True
    cfg = KeypointConfig(nx=20, ny=20, n_points=100)
    a = grid_keypoints(mask, box_from_mask(mask), cfg)
    b = grid_keypoints(mask, box_from_mask(mask), cfg)
    np.testing.assert_array_equal(a, b)
    assert len(np.unique(a, axis=0)) == 100  # 400 grid points on the mask, 100 distinct kept
    # Evenly spread: every grid row is represented.
    assert len(np.unique(a[:, 1])) == 20


def test_random_resampling_stays_on_mask():
    mask = disc_mask(r=7)
    rng = np.random.default_rng(0)
    pts = grid_keypoints(mask, box_from_mask(mask), KeypointConfig(n_points=300), rng=rng)
    assert pts.shape == (300, 2) and on_mask(mask, pts).all()
    other = grid_keypoints(mask, box_from_mask(mask), KeypointConfig(n_points=300), rng=np.random.default_rng(1))
    assert not np.array_equal(pts, other)


def test_tiny_mask_falls_back_to_pixel_centres():
    mask = np.zeros((32, 32), bool)
    mask[7, 3] = mask[7, 4] = True
    pts = grid_keypoints(mask, box_from_mask(mask), KeypointConfig(nx=4, ny=4, n_points=10, min_grid_points=20))
    assert pts.shape == (10, 2)
    assert set(map(tuple, pts.tolist())) == {(3.5, 7.5), (4.5, 7.5)}
    counts = [int((pts[:, 0] == x).sum()) for x in (3.5, 4.5)]
    assert counts == [5, 5]  # balanced repetition


def test_empty_mask_and_bad_inputs_raise_clear_errors():
    with pytest.raises(KeypointError, match="empty"):
        grid_keypoints(np.zeros((8, 8), bool), (0, 0, 4, 4))
    with pytest.raises(KeypointError, match="x_max > x_min"):
        grid_keypoints(disc_mask(), (10, 10, 10, 20))
    with pytest.raises(ValueError, match="n_points"):
        KeypointConfig(n_points=0)
    with pytest.raises(KeypointError):
        resample_indices(0, 5)


def test_resample_indices_cover_every_item_when_upsampling():
    idx = resample_indices(7, 20)
    assert idx.shape == (20,) and set(idx.tolist()) == set(range(7))
    assert np.all(np.diff(idx) >= 0)
