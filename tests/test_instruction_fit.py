"""The instruction-fit check: object phrases masked alike on both sides, paraphrases of the
trained skills pass and requests no skill does are refused (the real MiniLM encoder), and the
planner refuses before sampling any flow, unless the skill is given."""

from __future__ import annotations

import numpy as np
import pytest

from sadiff_core.eval.instruction_fit import TEST, TUNE, best_threshold, evaluate
from sadiff_core.language.scope import FitConfig, InstructionFit, action_text, suite_templates, template_actions

SKILLS = ["pouring", "pick_place", "pushing", "slide_opening", "hinge_opening"]


@pytest.fixture(scope="module")
def fit():
    return InstructionFit(suite_templates(SKILLS))


@pytest.mark.parametrize("instruction, phrases, action", [
    ("Look at the green block", ["green block"], "look at it"),
    ("could you put the red block on the blue plate, please?", ["red block", "blue plate"], "put it on it"),
    ("open the cabinet's drawer", ["cabinet", "drawer"], "open it it"),
    ("push the red puck to the red puck's left", ["red puck"], "push it to it left"),
    ("pick up the blocks", ["block", "blocks"], "pick up it"),  # the longer phrase first
])
def test_action_text_masks_the_objects_and_the_politeness(instruction, phrases, action):
    assert action_text(instruction, phrases) == action


def test_templates_mask_like_grounded_instructions():
    assert template_actions("pick up the {obj} and place it {prep} the {dest}") == "pick up it and place it on it"
    assert template_actions("open the {fixture}'s {part}") == "open it it"
    assert template_actions("put the {item} in the {pos} drawer") == "put it in the top drawer"


def test_every_trained_skill_has_known_instructions(fit):
    assert fit.skills == SKILLS
    assert {s for s, _ in fit.known} == set(SKILLS) and len(fit.known) >= 25
    assert all("{" not in a for _, a in fit.known)


def test_the_held_out_sets_are_told_apart(fit):
    for items in (TUNE, TEST):
        r = evaluate(fit, items)
        assert r["paraphrases_accepted"] >= r["paraphrases"] - 1, r
        assert r["requests_refused"] >= r["requests"] - 1, r
    t, acc = best_threshold(fit, TUNE)
    assert acc >= 0.95 and abs(t - fit.config.min_similarity) < 0.05  # the default is TUNE's choice


def test_a_question_and_an_empty_request_do_not_fit(fit):
    for text, phrases in [("is the drawer open?", ["drawer"]), ("please, the red block", ["red block"])]:
        f = fit.score(text, phrases)
        assert not f.fits and f.similarity == -1.0 and f.skill == ""
    assert "question" in fit.score("where is the red block", ["red block"]).describe()


def test_the_threshold_is_checked():
    with pytest.raises(ValueError, match="cosine similarity"):
        FitConfig(min_similarity=1.5)
    with pytest.raises(ValueError, match="at least one skill"):
        InstructionFit({})


def test_the_planner_refuses_before_sampling_unless_the_skill_is_given():
    from pathlib import Path

    from sadiff_core.planner import InstructionFitError, Planner, PlannerConfig
    from sadiff_core.render import RenderConfig
    from scenes.registry import make_episode

    ckpt = Path(__file__).resolve().parents[1] / "checkpoints" / "sadiff_flow"
    planner = Planner.from_checkpoint(ckpt)
    assert planner.fit is not None and planner.fit.skills == SKILLS
    ep = make_episode("pick_block_plate", 4)
    with ep.renderer(RenderConfig(width_px=128, height_px=128)) as r:
        obs = r.observe(ep.data)
    calls = []
    generate = planner.generator.generate
    planner.generator.generate = lambda *a, **k: calls.append(1) or generate(*a, **k)  # count the samplings
    o = ep.objects["obj"].phrase
    with pytest.raises(InstructionFitError, match='"look at it" is closest to') as e:
        planner.propose(obs, f"look at the {o}", ep.layout.objects)
    assert not e.value.fit.fits and calls == []
    prop = planner.propose(obs, f"look at the {o}", ep.layout.objects, skill="pick_place")  # the operator's choice
    assert prop.skill == "pick_place" and calls == [1]
    prop = planner.propose(obs, f"look at the {o}", ep.layout.objects, config=PlannerConfig(check_fit=False))
    assert len(calls) == 2 and np.isfinite(prop.flows_px).all()
    prop = planner.propose(obs, ep.instruction, ep.layout.objects)
    assert prop.timings_s["instruction_fit"] < 1.0 and len(calls) == 3
