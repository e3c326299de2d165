"""A wipe read as a push sweeps its stain: the strokes' geometry, the words that ask for it, and one
rollout of the model's own flow on a development seed."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sadiff_core.actions import ObjectGeometry
from sadiff_core.actions.sweep import AreaCells, SweepConfig, plan_strokes
from sadiff_core.language.lexicon import asks_to_cover


def _flat_points(centre, half_x, half_y, yaw_rad=0.0, n=900, seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    local = rng.uniform([-half_x, -half_y, 0.0], [half_x, half_y, 0.0008], size=(n, 3))
    return local @ Rotation.from_euler("z", yaw_rad).as_matrix().T + np.asarray(centre, float)


def _stain(yaw_rad=0.3) -> ObjectGeometry:
    return ObjectGeometry.from_points(_flat_points([0.5, 0.1, 0.0], 0.07, 0.045, yaw_rad))


def test_a_push_onto_the_middle_covers_part_and_the_strokes_cover_the_rest_inside_the_area():
    stain = _stain()
    cells = AreaCells.of(stain, 0.005)
    # The sponge (9.4 × 6 cm) pushed along +x onto the stain's middle, its long side across the push.
    path = np.c_[np.linspace(0.30, 0.5, 41), np.full(41, 0.1)]
    cfg = SweepConfig()
    strokes, after_push, after = plan_strokes(stain, path, np.array([1.0, 0.0]), 0.03, 0.047, cfg)
    assert 0.25 < after_push < 0.7, "the push alone covers part of the stain"
    assert after >= cfg.cover_goal and len(strokes) <= cfg.max_strokes
    assert strokes[0].start_xy == pytest.approx(path[-1])
    for s, t in zip(strokes, strokes[1:]):
        assert t.start_xy == pytest.approx(s.end_xy), "each stroke starts where the last left the tool"
    for s in strokes:
        assert cells.contains(s.end_xy), "the tool's centre stays on the area"
        d = s.direction
        assert min(abs(d @ [1, 0]), abs(d @ [0, 1])) == pytest.approx(0.0, abs=1e-9), "strokes keep to the push's axes"
    assert strokes[0].approach == (not np.allclose(strokes[0].direction, [1.0, 0.0]))
    # The predicted coverage is what the cells swept by the footprint, less its margin, say.
    frame = np.array([[1.0, 0.0], [0.0, 1.0]])
    half = np.array([0.03, 0.047]) - cfg.margin_m
    covered = np.zeros(len(cells.centres_xy), bool)
    for p, q in zip(path[:-1], path[1:]):
        covered |= cells.swept(p, q, frame, half, cfg.sample_m)
    for s in strokes:
        covered |= cells.swept(s.start_xy, s.end_xy, frame, half, cfg.sample_m)
    assert covered.mean() == pytest.approx(after)


def test_a_tool_that_already_covers_the_area_makes_no_strokes_and_a_zero_budget_none():
    stain = _stain()
    path = np.c_[np.linspace(0.30, 0.5, 41), np.full(41, 0.1)]
    strokes, after_push, after = plan_strokes(stain, path, np.array([1.0, 0.0]), 0.12, 0.12)
    assert after_push == after == pytest.approx(1.0) and strokes == []
    strokes, after_push, after = plan_strokes(
        stain, path, np.array([1.0, 0.0]), 0.03, 0.047, SweepConfig(max_strokes=0)
    )
    assert strokes == [] and after == after_push < 1.0
    with pytest.raises(ValueError, match="cover_goal"):
        SweepConfig(cover_goal=0.0)


@pytest.mark.parametrize(
    "text, covers",
    [
        ("wipe the black stain with the yellow sponge", True),
        ("could you scrub that spill using the sponge?", True),
        ("mop up the mark with the rag", True),
        ("push the puck onto the red marker", False),
        ("sweep the puck onto the target", False),
        ("put the block on the plate", False),
    ],
)
def test_the_words_that_ask_for_a_surface_to_be_gone_over(text, covers):
    assert asks_to_cover(text) is covers


@pytest.mark.slow
def test_the_models_wipe_read_as_a_push_sweeps_the_stain():
    """Development seed 500001: the push onto the stain's middle alone covered under the
    suite's 70 %; with the sweep's strokes it is wiped."""
    from sadiff_core.eval.rollout import RolloutSpec, run_rollout

    r = run_rollout(RolloutSpec(task="wipe_stain", seed=5, variant="train", checkpoint="checkpoints/sadiff_flow"))
    assert r["error"] == "", r.get("traceback")
    assert r["skill"] == "pushing"
    assert r["feasible"], r["problems"]
    assert r["success"] and r["progress"]["coverage"] >= 0.7, r["progress"]


@pytest.mark.slow
def test_the_studio_says_a_wipe_sweeps_its_stain():
    from remote_helpers import free_port

    from app.config import StudioConfig
    from app.studio import StudioApp

    with StudioApp(StudioConfig(port=free_port(), task="wipe_stain", seed=5, warm_up=False)) as app:
        tab = app.new_tab(app.server.gui, app.server.scene)
        assert tab.plan("please wipe the stain off the table with the sponge"), tab.error_md.content
        plan = tab.session.plan
        assert plan.skill == "pushing" and plan.sweeps_area and plan.feasible, plan.problems
        assert "strokes sweep it" in tab.planning.verdict_md.content, tab.planning.verdict_md.content
        objects = tab.session.episode.objects
        tool, area = objects["tool"], objects["area"]
        assert tab.plan(f"push the {tool.phrase} onto the {area.colour} {area.category}"), tab.error_md.content
        assert not tab.session.plan.sweeps_area, "a push onto the stain, not a wipe of it"
        assert "strokes sweep it" not in tab.planning.verdict_md.content
