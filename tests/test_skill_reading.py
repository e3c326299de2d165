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


def test_a_move_that_says_where_but_not_how_is_labelled_by_the_scene():
    from sadiff_core.language.paraphrase import FRAMES, generate, label_for

    # "move the puck to the target": pushing on a pushing scene, pick-and-place on a placing one,
    # and a move (not a pour) on a pouring scene; an explicit verb keeps its own skill anywhere.
    assert label_for("pick_place", False, "pushing") == "pushing"
    assert label_for("pushing", False, "pick_place") == "pick_place"
    assert label_for("pushing", False, "pouring") == "pick_place"
    assert label_for("pick_place", True, "pushing") == "pick_place"
    assert label_for("slide_opening", False, "hinge_opening") == "hinge_opening"
    assert label_for("pouring", False, "pushing") == "pouring"
    # Both moving skills list the same neutral frames, so the words alone stay even.
    neutral = {s: {f for f, e in FRAMES[s] if not e} for s in ("pick_place", "pushing")}
    assert neutral["pick_place"] and neutral["pick_place"] == neutral["pushing"]
    explicit_push = {f for f, e in FRAMES["pushing"] if e}
    assert not any(f.startswith("[push|shove|nudge|slide|scoot|drag|move]") for f in explicit_push)
    rng = np.random.default_rng(0)
    texts = [t for t, _ in generate("pushing", {"O": "red puck", "D": "blue target"}, rng, 1000)]
    assert any("without picking it up" in t.lower() for t in texts)  # the pronoun where English puts it


def test_a_flat_destination_is_slid_onto_and_a_standing_one_placed_on():
    from sadiff_core.planner import FLAT_DESTINATION_M, destination_evidence

    marker = np.c_[np.random.default_rng(0).uniform(-0.03, 0.03, (50, 2)), np.full(50, 0.001)]
    plate = marker + [0.0, 0.0, 0.012]
    assert destination_evidence(marker, 9.0) == {"pushing": 9.0}
    assert destination_evidence(plate, 9.0) == {"pick_place": 9.0}
    assert destination_evidence(None, 9.0) == {} and destination_evidence(marker, 1.0) == {}
    assert plate[:, 2].min() > FLAT_DESTINATION_M > marker[:, 2].max()
    unsure = {"pick_place": 0.6, "pushing": 0.4, "pouring": 0.0}
    neutral = {"pick_place": 0.5, "pushing": 0.5, "pouring": 0.0}  # "move the puck to the target"
    joined = join_skill_evidence(unsure, neutral, 2.0, scene=destination_evidence(marker, 9.0))
    assert max(joined, key=joined.get) == "pushing"
    lifting = {"pick_place": 0.97, "pushing": 0.03, "pouring": 0.0}  # "pick up the puck and drop it on…"
    joined = join_skill_evidence(unsure, lifting, 2.0, scene=destination_evidence(marker, 9.0))
    assert max(joined, key=joined.get) == "pick_place"
    assert sum(joined.values()) == pytest.approx(1.0)
