"""Masks from depth inside boxes: a fixture's part against its fixture, and masks that grow past a
box that cuts its object short (sadiff_core/perception/depth_mask.py)."""

from __future__ import annotations

import numpy as np
import pytest

from sadiff_core.perception.boxes import Box, boxes_from_segmentation
from sadiff_core.perception.depth_mask import DepthMaskConfig, masks_from_depth
from sadiff_core.perception.detect import is_part_of
from scenes.registry import make_episode
from scenes.render import RenderConfig


def _frame(task: str, seed: int):
    ep = make_episode(task, seed)
    with ep.renderer(RenderConfig(width_px=128, height_px=128)) as r:
        obs = r.observe(ep.data)
    parts = {p.name: o.name for p in ep.layout.objects for o in ep.layout.objects if is_part_of(p, o)}
    return obs, boxes_from_segmentation(obs), parts


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max(1, (a | b).sum()))


@pytest.mark.parametrize(
    "task, seed, alone, split", [("open_chest_lid", 3, 0.6, 0.95), ("open_cabinet_door", 3, 0.3, 0.6)]
)
def test_a_part_is_its_fixtures_top_where_they_meet(task, seed, alone, split):
    """A lid's box holds its chest's smaller box, a door's box most of its carcass top: by box
    size alone the chest takes the lid's front and the door the carcass. By height the part
    keeps its top and nothing of the fixture (a door's side face, seen past its carcass, goes to
    the fixture)."""
    obs, boxes, parts = _frame(task, seed)
    assert parts == {"part": "fixture"}
    truth = obs.mask("part")
    by_size = masks_from_depth(obs, list(boxes.values()), DepthMaskConfig(grow_frac=0.0))["part"]
    by_height = masks_from_depth(obs, list(boxes.values()), parts=parts)
    assert _iou(by_size, truth) < alone
    assert _iou(by_height["part"], truth) >= split
    assert (by_height["part"] & ~truth).sum() <= 0.05 * truth.sum()  # nothing of the fixture


def test_a_mask_grows_past_a_box_that_cuts_its_object_short():
    obs, boxes, _ = _frame("pick_block_plate", 3)
    x0, y0, x1, y1 = boxes["obj"].xyxy_px
    cut = {**boxes, "obj": Box("obj", (x0, y0 + 0.12 * (y1 - y0), x1 - 0.12 * (x1 - x0), y1))}  # two sides cut short
    truth = obs.mask("obj")
    kept = masks_from_depth(obs, list(cut.values()), DepthMaskConfig(grow_frac=0.0))["obj"]
    grown = masks_from_depth(obs, list(cut.values()))
    assert kept.sum() <= 0.8 * truth.sum()
    assert (grown["obj"] & truth).sum() >= 0.85 * truth.sum()  # all but its lowest rim, as an uncut box gives
    assert (grown["obj"] & ~truth).sum() <= 0.05 * truth.sum()  # it does not run into the table or the plate
    assert not (grown["obj"] & grown["dest"]).any()


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"part_band_m": 0.0}, "part_band_m"),
        ({"part_span": 1.5}, "part_span"),
        ({"grow_frac": -0.1}, "grow_frac"),
        ({"grow_depth_m": 0.0}, "grow_depth_m"),
    ],
)
def test_depth_mask_config_rejects_nonsense(kwargs, message):
    with pytest.raises(ValueError, match=message):
        DepthMaskConfig(**kwargs)
