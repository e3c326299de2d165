"""Reading the skill robustly: the classifier's box-pooled image token, the randomised looks it
is trained on, and the words' evidence joined with a classifier that can be wrong with certainty."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sadiff_core.model.look_augment import LookAugmentConfig, randomise_look, table_mask
from sadiff_core.model.skill_encoder import box_pool
from sadiff_core.planner import join_skill_evidence
from scenes.registry import make_episode
from scenes.render import RenderConfig


def _grid_tokens(h: int = 8, w: int = 8, d: int = 3) -> torch.Tensor:
    """(1, h·w, d) tokens whose first channel is the cell's index."""
    t = torch.zeros(1, h * w, d)
    t[0, :, 0] = torch.arange(h * w, dtype=torch.float32)
    t[0, :, 1] = 1.0
    return t


def test_box_pool_weighs_the_cells_the_box_covers():
    tok = _grid_tokens()
    one_cell = box_pool(tok, torch.tensor([[48.0, 32.0, 64.0, 48.0]]), (128, 128))  # row 2, column 3
    assert one_cell[0, 0].item() == pytest.approx(2 * 8 + 3) and one_cell[0, 1].item() == pytest.approx(1.0)
    two_cells = box_pool(tok, torch.tensor([[48.0, 32.0, 80.0, 48.0]]), (128, 128))  # columns 3 and 4 equally
    assert two_cells[0, 0].item() == pytest.approx(19.5)
    lopsided = box_pool(tok, torch.tensor([[60.0, 32.0, 80.0, 48.0]]), (128, 128))  # 4 px of column 3, 16 of 4
    assert lopsided[0, 0].item() == pytest.approx((4 * 19 + 16 * 20) / 20)
    tiny = box_pool(tok, torch.tensor([[50.0, 33.0, 50.0, 33.0]]), (128, 128))  # empty: one pixel at its corner
    assert tiny[0, 0].item() == pytest.approx(19)
    outside = box_pool(tok, torch.tensor([[300.0, -50.0, 400.0, -10.0]]), (128, 128))  # the nearest pixel inside
    assert outside[0, 0].item() == pytest.approx(7)
    with pytest.raises(ValueError, match="grid"):
        box_pool(torch.zeros(1, 10, 3), torch.tensor([[0.0, 0.0, 5.0, 5.0]]), (128, 128))


@pytest.fixture(scope="module")
def drawer_scene():
    ep = make_episode("open_drawer", 3, "train")
    with ep.renderer(RenderConfig(width_px=128, height_px=128)) as r:
        return ep, r.observe(ep.data)


def test_the_table_is_found_from_depth_and_segmentation(drawer_scene):
    ep, obs = drawer_scene
    table = table_mask(obs)
    assert 0.3 < table.mean() < 0.8  # the camera looks down at the table
    for obj in ep.layout.objects:
        if obj.name in obs.object_names:
            assert not (table & obs.mask(obj.name)).any(), obj.name
    with pytest.raises(ValueError, match="segmentation"):
        table_mask(type(obs)(obs.rgb, obs.depth_m, obs.K, obs.T_base_cam))


def test_randomised_looks_change_the_table_and_light_only(drawer_scene):
    _, obs = drawer_scene
    table = table_mask(obs)
    same_light = LookAugmentConfig(gain_range=(1.0, 1.0), offset_range=(0.0, 0.0))
    a = randomise_look(obs, np.random.default_rng(5), same_light, table)
    assert a.shape == obs.rgb.shape and a.dtype == np.uint8
    np.testing.assert_array_equal(a[~table], obs.rgb[~table])  # objects and robot untouched
    assert np.abs(a[table].astype(int) - obs.rgb[table]).mean() > 10  # a new table
    b = randomise_look(obs, np.random.default_rng(5), same_light, table)
    np.testing.assert_array_equal(a, b)  # seeded
    lit = randomise_look(obs, np.random.default_rng(6))
    assert np.abs(lit[~table].astype(int) - obs.rgb[~table]).mean() > 1  # the light changes everything


def test_a_floor_lets_an_explicit_verb_beat_a_classifier_certain_of_another_skill():
    certain_wrong = {"pick_place": 1.0, "pushing": 0.0, "pouring": 0.0}
    words_push = {"pick_place": 0.0, "pushing": 0.98, "pouring": 0.02}
    joined = join_skill_evidence(certain_wrong, words_push, 2.0)
    assert max(joined, key=joined.get) == "pick_place"  # no floor: the classifier's certainty vetoes
    joined = join_skill_evidence(certain_wrong, words_push, 2.0, floor=0.02)
    assert max(joined, key=joined.get) == "pushing"
    neutral = {"pick_place": 0.5, "pushing": 0.5, "pouring": 0.0}
    leaning = {"pick_place": 0.8, "pushing": 0.2, "pouring": 0.0}
    joined = join_skill_evidence(leaning, neutral, 2.0)
    assert max(joined, key=joined.get) == "pick_place"  # words that do not decide leave it to the classifier
    assert join_skill_evidence(leaning, {}, 2.0) == leaning
    assert sum(join_skill_evidence(leaning, words_push, 2.0).values()) == pytest.approx(1.0)
