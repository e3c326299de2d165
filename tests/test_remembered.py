"""A reference hidden under the object moved onto it is remembered from an earlier frame
(sadiff_core/perception/remembered.py), and a pushed object's place is its footprint's centre
(sadiff_core/outcome.py: footprint_centre)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sadiff_core.outcome import footprint_centre
from sadiff_core.perception.boxes import boxes_from_segmentation
from sadiff_core.perception.detect import DetectionError, GroundingDetector, detection_points_base
from sadiff_core.perception.remembered import detect_remembering, name_boxes_remembering, reference_points
from scenes.registry import make_episode
from scenes.render import RenderConfig


@pytest.fixture(scope="module")
def book_on_goal():
    """(episode, frame before, frame with the book laid over the goal marker)."""
    ep = make_episode("push_book", 1)
    with ep.renderer(RenderConfig()) as r:
        before = r.observe(ep.data)
        m, d = ep.model, ep.data
        adr = m.jnt_qposadr[m.body("obj").jntadr[0]]
        d.qpos[adr : adr + 2] = ep.body_pose("goal")[:2, 3]
        mujoco.mj_forward(m, d)
        after = r.observe(ep.data)
    return ep, before, after


def test_the_goal_under_the_book_is_boxed_and_its_points_taken_from_the_earlier_frame(book_on_goal):
    ep, before, after = book_on_goal
    assert int(after.mask("goal").sum()) < 8, "the book should hide the goal marker"
    det = GroundingDetector()
    with pytest.raises(DetectionError, match="not visible"):
        detect_remembering(det, after, None, ep.instruction, ep.layout.objects)
    boxes = {b.name: b for b in detect_remembering(det, after, before, ep.instruction, ep.layout.objects)}
    assert boxes["goal"].xyxy_px == boxes_from_segmentation(before, ["goal"])["goal"].xyxy_px
    assert boxes["obj"].xyxy_px == boxes_from_segmentation(after, ["obj"])["obj"].xyxy_px  # the target as it is now
    pts = reference_points(after, before, boxes["goal"])
    assert np.allclose(pts, detection_points_base(before, boxes["goal"]))
    assert float(np.max(pts[:, 2])) < 0.01  # the flat marker, not the book's top over it
    named = name_boxes_remembering(after, before, ["obj", "goal"])
    assert [b.name for b in named] == ["obj", "goal"]
    with pytest.raises(DetectionError, match="goal"):
        name_boxes_remembering(after, None, ["obj", "goal"])


def test_the_target_itself_is_never_remembered(book_on_goal):
    ep, before, _ = book_on_goal
    hidden = type(before)(  # a frame in which nothing is seen
        before.rgb, before.depth_m, before.K, before.T_base_cam, np.full_like(before.seg, -1), before.object_names
    )
    with pytest.raises(DetectionError):
        detect_remembering(GroundingDetector(), hidden, before, ep.instruction, ep.layout.objects)
    with pytest.raises(DetectionError, match="obj"):
        name_boxes_remembering(hidden, before, ["obj", "goal"])


def test_the_footprint_centre_is_where_the_object_is_not_where_its_seen_faces_lean(book_on_goal):
    ep, _, after = book_on_goal
    pts = detection_points_base(after, boxes_from_segmentation(after, ["obj"])["obj"])
    true_xy = ep.body_pose("obj")[:2, 3]
    off_rect = float(np.linalg.norm(footprint_centre(pts) - true_xy))
    assert off_rect < 0.005
    # A box's top and its front face seen from a camera in front: the median leans to the front.
    top = np.c_[np.random.default_rng(0).uniform(-0.06, 0.06, (400, 2)), np.full(400, 0.03)]
    front = np.c_[np.random.default_rng(1).uniform(-0.06, 0.06, 300), np.full(300, -0.06), np.linspace(0, 0.03, 300)]
    seen = np.r_[top, front] + [0.4, 0.1, 0.0]
    assert np.linalg.norm(footprint_centre(seen) - [0.4, 0.1]) < 0.003
    assert np.linalg.norm(np.median(seen, 0)[:2] - [0.4, 0.1]) > 0.005
