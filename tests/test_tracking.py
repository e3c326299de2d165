"""Trackers: ground truth through recorded poses (synthetic and in a real MuJoCo demo), and LK."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sadiff_core.data.demo import DemoConfig, DemoRecorder
from sadiff_core.perception.keypoints import KeypointConfig
from sadiff_core.perception.tracking import LKConfig, TrackingError, track_ground_truth, track_lk

K = np.array([[100.0, 0, 32], [0, 100.0, 32], [0, 0, 1]])


def translation(x, y, z) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def test_gt_of_a_translating_body_matches_the_pinhole_projection():
    depth = np.full((64, 64), 1.0, np.float32)
    pts = np.array([[32.5, 32.5], [20.25, 40.75], [50.0, 10.0]], np.float32)
    # Camera = base; the body starts 0.3 m to the side and moves 0.1 m along camera x.
    poses = np.stack([translation(0.3, 0, 0), translation(0.35, 0, 0), translation(0.4, 0, 0)])
    tr = track_ground_truth(pts, depth, K, np.eye(4), poses)
    assert tr.flow_px.shape == (3, 3, 2) and tr.flow_px.dtype == np.float32
    np.testing.assert_array_equal(tr.flow_px[0], pts)
    np.testing.assert_allclose(tr.flow_px[1], pts + [5.0, 0.0], atol=1e-4)  # fx · 0.05 m / 1 m
    np.testing.assert_allclose(tr.flow_px[2], pts + [10.0, 0.0], atol=1e-4)
    assert tr.visible.all()
    np.testing.assert_allclose(tr.xyz_base_m[2, :, 2], 1.0)


def test_gt_visibility_from_depth_test_and_image_bounds():
    depth = np.full((64, 64), 1.0, np.float32)
    pts = np.array([[32.5, 32.5], [60.5, 32.5]], np.float32)
    poses = np.stack([np.eye(4), translation(0.05, 0, 0)])  # second point leaves the image (+5 px)
    depths = np.stack([depth, depth.copy()])
    depths[1, :, 30:45] = 0.6  # an occluder 40 cm in front of the first point's new place
    tr = track_ground_truth(pts, depth, K, np.eye(4), poses, depths)
    assert tr.visible[0].all()
    assert not tr.visible[1, 0]  # occluded
    assert not tr.visible[1, 1]  # outside the image
    depths[1, :, 30:45] = 0.995  # within the 1 cm tolerance: still visible
    assert track_ground_truth(pts, depth, K, np.eye(4), poses, depths).visible[1, 0]


def test_gt_visibility_with_target_masks_tells_contact_occluders_from_the_object():
    depth = np.full((64, 64), 1.0, np.float32)
    pts = np.array([[10.5, 10.5], [30.5, 30.5], [50.5, 50.5]], np.float32)
    poses = np.stack([np.eye(4), np.eye(4)])
    depths = np.stack([depth, depth.copy()])
    masks = np.ones((2, 64, 64), bool)
    depths[1, 5:15, 5:15] = 0.995  # 5 mm in front of point 0: a finger pad, not the object
    masks[1, 5:15, 5:15] = False
    depths[1, 25:35, 25:35] = 0.995  # the object's own surface, 5 mm off by sub-pixel sampling
    depths[1, 45:55, 45:55] = 1.2  # the pixel centre sees the background behind an edge point
    masks[1, 45:55, 45:55] = False
    vis = track_ground_truth(pts, depth, K, np.eye(4), poses, depths, masks).visible
    assert vis[1].tolist() == [False, True, True]
    # The plain depth test cannot tell the finger pad from the object.
    assert track_ground_truth(pts, depth, K, np.eye(4), poses, depths).visible[1].tolist() == [True, True, True]


def test_gt_rejects_points_without_depth_and_bad_shapes():
    depth = np.zeros((16, 16), np.float32)
    with pytest.raises(TrackingError, match="no depth"):
        track_ground_truth(np.array([[4.0, 4.0]]), depth, K, np.eye(4), np.eye(4)[None])
    with pytest.raises(TrackingError, match="T_base_body"):
        track_ground_truth(np.array([[4.0, 4.0]]), depth + 1, K, np.eye(4), np.eye(4))


def test_gt_flow_of_a_mujoco_demo_starts_at_the_keypoints_and_stays_on_the_object():
    cfg = DemoConfig(width_px=96, height_px=96, n_frames=10, keypoints=KeypointConfig(nx=8, ny=8, n_points=64))
    with DemoRecorder("pick_block_plate", 0, cfg=cfg) as rec:
        demo = rec.record()
        np.testing.assert_array_equal(demo.flow_px[0], demo.keypoints_px)
        assert demo.visible[0].all()
        target = demo.object_names.index(demo.target)
        for t, tick in enumerate(demo.ticks):
            rec._set_tick(int(tick))
            seg = rec.renderer.segmentation(rec.ep.data)
            uv, vis = demo.flow_px[t], demo.visible[t]
            assert vis.any()
            in_mask = seg[np.floor(uv[vis, 1]).astype(int), np.floor(uv[vis, 0]).astype(int)] == target
            # Sub-pixel points on the silhouette's edge may fall in a background pixel (a small
            # block is ~6 px wide here), but most visible points are on the object's pixels.
            assert in_mask.mean() >= 0.7, (t, in_mask.mean())
    # The object was carried: its points moved by many pixels, and its pose by centimetres.
    assert np.linalg.norm(demo.flow_px[-1] - demo.flow_px[0], axis=1).mean() > 5.0
    assert np.linalg.norm(demo.T_base_obj[-1, :3, 3] - demo.T_base_obj[0, :3, 3]) > 0.1


def smooth_texture(h, w, seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noise = rng.uniform(0, 255, (h, w)).astype(np.float32)
    tex = cv2.GaussianBlur(noise, (0, 0), 2.0)
    tex = (tex - tex.min()) / (tex.max() - tex.min()) * 255
    return tex.astype(np.uint8)


def test_lk_tracks_a_translating_texture_to_sub_pixel_accuracy():
    h, w, n_frames = 96, 96, 12
    step = np.array([0.7, -0.4])  # px per frame
    tex = smooth_texture(h, w)
    frames = []
    for f in range(n_frames):
        M = np.float32([[1, 0, step[0] * f], [0, 1, step[1] * f]])
        g = cv2.warpAffine(tex, M, (w, h), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
        frames.append(np.repeat(g[..., None], 3, axis=2))
    frames = np.stack(frames)
    gy, gx = np.mgrid[30:60:5, 30:60:5]
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1).astype(np.float32) + 0.25
    tracks, status = track_lk(frames, pts, LKConfig(win_size_px=(15, 15)))
    assert tracks.shape == (n_frames, len(pts), 2) and status.shape == (n_frames, len(pts))
    truth = pts[None] + np.arange(n_frames)[:, None, None] * step
    err = np.linalg.norm(tracks - truth, axis=-1)
    assert status.all()
    assert err.max() < 0.3 and err.mean() < 0.1, (err.mean(), err.max())


def test_lk_input_checks():
    with pytest.raises(TrackingError, match="uint8"):
        track_lk(np.zeros((2, 8, 8, 3), np.float32), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="odd"):
        LKConfig(win_size_px=(8, 8))
