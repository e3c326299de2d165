"""Every registered task builds, resets and steps; the registry and episodes behave."""

from __future__ import annotations

import numpy as np
import pytest

from robot.names import SKILLS, UNSEEN_SKILLS, VARIANTS
from scenes.registry import get_task, make_episode, task_names, tasks_for_skill
from scenes.task import TaskError


@pytest.mark.parametrize("task", task_names())
def test_task_builds_resets_and_steps(task: str) -> None:
    ep = make_episode(task, seed=3)
    assert ep.instruction.strip()
    assert ep.layout.target in ep.objects
    assert ep.task.skill in SKILLS + UNSEEN_SKILLS
    q0 = ep.q_arm()
    ep.wait(0.2)
    assert np.isfinite(ep.data.qpos).all() and np.isfinite(ep.data.qvel).all()
    # Holding the ready pose: the arm does not drift and nothing explodes.
    assert np.abs(ep.q_arm() - q0).max() < 0.02
    assert len(ep.recording) == 1 + 20
    assert isinstance(ep.success(), bool)


@pytest.mark.parametrize("variant", VARIANTS)
def test_variants_build(variant: str) -> None:
    ep = make_episode("pick_block_plate", seed=1, variant=variant)
    assert ep.robot.name == ("ur10" if variant == "embodiment" else "panda")
    ep.wait(0.05)
    assert np.isfinite(ep.data.qpos).all()


def test_same_seed_same_episode_other_seed_other_layout() -> None:
    a, b, c = (make_episode("pick_can_basket", s) for s in (5, 5, 6))
    assert a.instruction == b.instruction
    np.testing.assert_array_equal(a.data.qpos, b.data.qpos)
    assert (
        not np.allclose(a.data.qpos[: c.data.qpos.size], c.data.qpos[: a.data.qpos.size])
        or a.instruction != c.instruction
    )


def test_every_trained_skill_has_three_tasks_and_unseen_skills_exist() -> None:
    for skill in SKILLS:
        assert len(tasks_for_skill(skill)) == 3, skill
    for skill in UNSEEN_SKILLS:
        assert tasks_for_skill(skill), skill


def test_bad_names_say_what_is_accepted() -> None:
    with pytest.raises(TaskError, match="known tasks"):
        get_task("juggle")
    with pytest.raises(TaskError, match="accepted"):
        make_episode("pick_block_plate", 0, variant="night")
    with pytest.raises(TaskError, match="non-negative"):
        make_episode("pick_block_plate", -1)
    with pytest.raises(TaskError, match="known skills"):
        tasks_for_skill("juggling")


def test_distractors_never_share_colour_and_category_with_task_objects() -> None:
    for seed in range(8):
        ep = make_episode("pick_block_plate", seed)
        task_objs = [o for o in ep.layout.objects if o.role != "distractor"]
        for d in (o for o in ep.layout.objects if o.role == "distractor"):
            for t in task_objs:
                assert d.phrase not in t.descriptors


def test_oracle_pick_place_succeeds_and_records() -> None:
    ep = make_episode("pick_block_plate", seed=0)
    assert ep.run_oracle()
    arrays = ep.recording.arrays()
    k = len(ep.recording)
    assert arrays["q_rad"].shape == (k, 7)
    assert arrays["T_base_tcp"].shape == (k, 4, 4)
    assert arrays[f"pos/{ep.objects['obj'].body}"].shape == (k, 3)
    # The object moved from where it started to the plate.
    pos = arrays[f"pos/{ep.objects['obj'].body}"]
    assert np.linalg.norm(pos[-1, :2] - pos[0, :2]) > 0.1


def test_success_predicate_fails_without_acting() -> None:
    for task in ("pick_block_plate", "pour_cup_bowl"):
        ep = make_episode(task, seed=0)
        ep.wait(0.3)
        assert not ep.success(), task
