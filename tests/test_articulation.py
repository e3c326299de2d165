"""Which way a part opens, from how it looks: the crop, the checkpoint, the shipped reader on
rendered scenes, and how the planner lets it split the opening skills."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sadiff_core.perception.articulation import (
    DEFAULT_DIR,
    ArticulationError,
    ArticulationNet,
    ArticulationReader,
    part_crop,
    save_articulation,
)
from sadiff_core.perception.articulation_training import main as train_main
from sadiff_core.perception.articulation_training import render_scene
from sadiff_core.planner import join_skill_evidence, split_opening

ROOT = Path(__file__).resolve().parents[1]


def test_the_crop_is_colour_and_relative_depth_around_the_box():
    rgb = np.zeros((128, 128, 3), np.uint8)
    rgb[40:60, 50:70] = 255
    depth = np.full((128, 128), 1.0, np.float32)
    depth[40:60, 50:70] = 0.9  # the part stands 10 cm nearer than the table behind it
    x = part_crop(rgb, depth, (50, 40, 70, 60))
    assert x.shape == (4, 48, 48) and x.dtype == np.float32
    assert x[:3, 24, 24].min() == pytest.approx(1.0) and x[:3, 0, 0].max() == pytest.approx(0.0)
    assert x[3, 24, 24] == pytest.approx(0.0) and x[3, 0, 0] == pytest.approx(0.1 / 0.15)
    for bad in [(10, 10, 10, 20), (0, 0, np.nan, 5), (30, 30, 20, 40)]:
        with pytest.raises(ArticulationError, match="x1 > x0"):
            part_crop(rgb, depth, bad)


def test_a_checkpoint_is_refused_when_its_weights_do_not_belong(tmp_path):
    net = ArticulationNet().eval()
    save_articulation(tmp_path / "a", net, {"note": "test"})
    reader = ArticulationReader.load(tmp_path / "a")
    assert reader.record == {"note": "test"}
    rgb, depth = np.zeros((128, 128, 3), np.uint8), np.ones((128, 128), np.float32)
    assert reader.p_sliding(rgb, depth, (40, 40, 60, 60)) == pytest.approx(
        ArticulationReader(net).p_sliding(rgb, depth, (40, 40, 60, 60))
    )
    weights = tmp_path / "a" / "articulation.safetensors"
    weights.write_bytes(weights.read_bytes()[:-4] + b"\0\0\0\0")
    with pytest.raises(ArticulationError, match="does not belong"):
        ArticulationReader.load(tmp_path / "a")
    with pytest.raises(ArticulationError, match="no articulation checkpoint"):
        ArticulationReader.load(tmp_path / "missing")
    meta = json.loads((tmp_path / "a" / "articulation.json").read_text())
    meta["format"] = "something-else"
    (tmp_path / "a" / "articulation.json").write_text(json.dumps(meta))
    with pytest.raises(ArticulationError, match="not an articulation checkpoint"):
        ArticulationReader.load(tmp_path / "a")


# Development seeds (the shipped reader was trained on seeds 0–399); each opening task's
# sliding or hinged part, in the training scenes and on an unseen table and light.
@pytest.mark.parametrize("variant", ["train", "background"])
def test_the_shipped_reader_tells_sliding_from_hinged_parts(variant):
    reader = ArticulationReader.load(DEFAULT_DIR)
    tasks = [
        "open_sliding_door",
        "open_drawer",
        "open_sliding_lid",
        "open_cabinet_door",
        "open_microwave",
        "open_chest_lid",
    ]
    for task in tasks:
        for seed in (500000, 500001):
            s = render_scene((task, seed, variant))
            p = reader.p_sliding(s["rgb"], s["depth_m"], s["part_box"])
            assert (p > 0.5) == s["slides"], (task, seed, p)
            p_fixture = reader.p_sliding(s["rgb"], s["depth_m"], s["fixture_box"])  # "open the cabinet"
            assert (p_fixture > 0.5) == s["slides"], (task, seed, "fixture", p_fixture)
        ajar = render_scene((task, 500002, variant, 0.4))  # a closed loop looks again at a part half opened
        p_ajar = reader.p_sliding(ajar["rgb"], ajar["depth_m"], ajar["part_box"])
        assert (p_ajar > 0.5) == ajar["slides"], (task, "opened 40 %", p_ajar)


def test_the_look_splits_the_opening_mass_and_explicit_words_still_win():
    classifier = {"pushing": 0.1, "slide_opening": 0.05, "hinge_opening": 0.85}  # "open the door" reads hinged
    split = split_opening(classifier, 0.97)
    assert split["pushing"] == 0.1 and split["slide_opening"] + split["hinge_opening"] == pytest.approx(0.9)
    assert split["slide_opening"] == pytest.approx(0.9 * 0.97)
    assert split_opening(classifier, 1.0)["hinge_opening"] == pytest.approx(0.9 * 0.02)  # never certain
    neutral = {"slide_opening": 0.5, "hinge_opening": 0.5}
    assert max(join_skill_evidence(split, neutral, 2.0).items(), key=lambda kv: kv[1])[0] == "slide_opening"
    swing = {"hinge_opening": 1.0}  # "swing the door open" on a door that looks sliding
    assert max(join_skill_evidence(split_opening(classifier, 1.0), swing, 2.0).items(), key=lambda kv: kv[1])[0] == (
        "hinge_opening"
    )
    assert split_opening({"pushing": 1.0}, 0.9) == {"pushing": 1.0}  # a model without the opening skills


def test_a_neutral_opening_of_a_sliding_door_reads_as_sliding():
    from sadiff_core.eval.rollout import cached_planner
    from sadiff_core.planner import PlannerConfig
    from scenes.registry import make_episode
    from scenes.render import RenderConfig

    planner = cached_planner(str(ROOT / "checkpoints" / "sadiff_flow"))
    assert planner.articulation is not None
    ep = make_episode("open_sliding_door", 500002, "train")
    with ep.renderer(RenderConfig(width_px=128, height_px=128)) as r:
        obs = r.observe(ep.data)
    reading = planner.read(obs, "open the door", ep.layout.objects)
    assert reading.skill == "slide_opening" and reading.p_sliding > 0.5
    blind = planner.read(obs, "open the door", ep.layout.objects, config=PlannerConfig(read_articulation=False))
    assert blind.p_sliding is None
    swung = planner.read(obs, "swing the door open on its hinges", ep.layout.objects)
    assert swung.skill == "hinge_opening"  # the words said it; the closed loop then finds the door does not swing


def test_training_writes_a_checkpoint_that_loads(tmp_path):
    out = tmp_path / "art"
    assert (
        train_main(["--out", str(out), "--scenes-per-task", "1", "--epochs", "1", "--workers", "1", "--no-progress"])
        == 0
    )
    reader = ArticulationReader.load(out)
    assert reader.record["scenes"] == 12 and reader.record["sliding"] == 6  # each closed and opened part-way
    assert len(reader.record["epoch_losses"]) == 1
