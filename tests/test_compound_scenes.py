"""Compound scenes: outside the suite, visible objects, the stepped cabinet, the decomposition, the oracles."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from robot.names import COMPOUND_SKILL, SKILLS, UNSEEN_SKILLS
from sadiff_core.perception.boxes import Box
from sadiff_core.perception.detect import is_part_of
from sadiff_core.planner import skill_misfit
from scenes.registry import compound_task_names, get_task, make_episode, task_names, tasks_for_skill
from scenes.render import RenderConfig
from scenes.task import Episode, TaskError
from scenes.tasks.articulated import SUCCESS_FRACTION
from scenes.tasks.compound import CABINET, LOWER_WORDS, UPPER_WORDS, drawer_interior

COMPOUND = ("put_away_drawer", "door_then_place")
MIN_VISIBLE_PX = 30


def test_compound_tasks_stay_out_of_the_suite():
    assert set(compound_task_names()) == set(COMPOUND)
    assert not set(COMPOUND) & set(task_names()) and not set(COMPOUND) & set(task_names(include_unseen=False))
    for skill in SKILLS + UNSEEN_SKILLS:
        assert not {t.name for t in tasks_for_skill(skill)} & set(COMPOUND)
    for name in COMPOUND:
        task = get_task(name)
        assert task.name == name and task.skill == COMPOUND_SKILL
    ep = Episode(get_task("put_away_drawer"), 0)
    assert ep.describe()["skill"] == COMPOUND_SKILL
    with pytest.raises(TaskError, match="put_away_drawer"):
        get_task("juggle")  # the error lists the compound tasks too


@pytest.mark.parametrize("task", COMPOUND)
@pytest.mark.parametrize("seed", [0, 1])
def test_every_task_object_is_visible_at_reset(task, seed):
    ep = make_episode(task, seed)
    with ep.renderer(RenderConfig(width_px=128, height_px=128)) as r:
        obs = r.observe(ep.data)
    for o in ep.layout.objects:
        if o.role != "distractor":
            assert obs.mask(o.name).sum() >= MIN_VISIBLE_PX, f"{task} seed {seed}: {o.name} hardly visible"


@pytest.mark.parametrize("seed", range(4))
def test_stepped_cabinet_has_an_upper_and_a_lower_drawer(seed):
    ep = make_episode("put_away_drawer", seed)
    p = ep.layout.params
    cabinet = ep.objects[CABINET]
    upper, lower = ep.objects[p["upper_drawer"]], ep.objects[p["lower_drawer"]]
    assert {upper.name, lower.name} == {"drawer_a", "drawer_b"}
    assert ep.body_pose(upper.body)[2, 3] >= ep.body_pose(lower.body)[2, 3] + 0.05
    # Their floors too: the drawers themselves stand apart, not only their bodies' origins.
    assert drawer_interior(ep, upper)[0][2, 3] >= drawer_interior(ep, lower)[0][2, 3] + 0.1
    for d in (upper, lower):
        assert is_part_of(d, cabinet) and not is_part_of(cabinet, d)
        j = ep.model.joint(d.joint)
        assert j.type[0] == mujoco.mjtJoint.mjJNT_SLIDE and ep.model.body(j.bodyid[0]).name == d.body
        assert abs(ep.joint_pos(d.joint)) < 1e-3, "drawers start closed"
        assert skill_misfit("slide_opening", Box(d.name, (0, 0, 1, 1)), ep.layout.objects) == ""
        assert not {"upper", "lower", "top", "bottom"} & {w for s in d.descriptors for w in s.split()}
    assert upper.descriptors == lower.descriptors and upper.role == lower.role
    assert not is_part_of(upper, lower)
    assert all(not is_part_of(o, cabinet) for o in ep.layout.objects if o.category != "drawer")


@pytest.mark.parametrize("seed", range(8))
def test_subtasks_follow_the_instruction(seed):
    ep = make_episode("put_away_drawer", seed)
    p = ep.layout.params
    words = set(ep.instruction.split())
    says_upper, says_lower = bool(words & set(UPPER_WORDS)), bool(words & set(LOWER_WORDS))
    assert says_upper != says_lower
    drawer = p["upper_drawer"] if says_upper else p["lower_drawer"]
    item = ep.objects[p["item"]]
    assert item.phrase in ep.instruction
    assert p["subtasks"] == [
        {"skill": "slide_opening", "target": drawer, "reference": ""},
        {"skill": "pick_place", "target": item.name, "reference": drawer},
    ]
    assert ep.layout.target == drawer and p["drawer"] == drawer

    ep = make_episode("door_then_place", seed)
    assert ep.objects["block"].phrase in ep.instruction and ep.objects["plate"].phrase in ep.instruction
    assert ep.layout.params["subtasks"] == [
        {"skill": "hinge_opening", "target": "door", "reference": ""},
        {"skill": "pick_place", "target": "block", "reference": "plate"},
    ]
    assert is_part_of(ep.objects["door"], ep.objects[CABINET])


@pytest.mark.parametrize("task", COMPOUND)
def test_nothing_holds_at_reset(task):
    for seed in range(3):
        ep = make_episode(task, seed)
        assert not ep.success() and ep.task.stage_success(ep) == [False, False]
        assert len(ep.task.progress(ep)) == len(ep.layout.params["subtasks"])


def test_stage_success_follows_the_state():
    ep = make_episode("put_away_drawer", 2)
    p = ep.layout.params
    drawer, item = ep.objects[p["drawer"]], ep.objects[p["item"]]
    lo, hi = ep.joint_range(drawer.joint)
    ep.data.qpos[ep.model.joint(drawer.joint).qposadr[0]] = lo + (SUCCESS_FRACTION + 0.1) * (hi - lo)
    mujoco.mj_forward(ep.model, ep.data)
    assert ep.task.stage_success(ep) == [True, False] and not ep.success()
    # Drop the item onto the part of the floor that stands out of the carcass.
    T, half, _ = drawer_interior(ep, drawer)
    out = ep.joint_pos(drawer.joint)
    p_drop = T[:3, 3] + T[:3, 0] * (-half[0] + out / 2) + np.array([0, 0, item.size_m[2] + 0.01])
    adr = ep.model.joint(f"{item.body}_free").qposadr[0]
    ep.data.qpos[adr : adr + 3] = p_drop
    ep.data.qvel[ep.model.joint(f"{item.body}_free").dofadr[0] :][:6] = 0
    mujoco.mj_forward(ep.model, ep.data)
    ep.wait(0.6)
    assert ep.task.stage_success(ep) == [True, True] and ep.success(), ep.task.progress(ep)


@pytest.mark.parametrize(
    "task, seed", [("put_away_drawer", 0), ("put_away_drawer", 1), ("door_then_place", 0), ("door_then_place", 1)]
)
def test_oracle_reaches_every_stage(task, seed):
    ep = make_episode(task, seed)
    assert not ep.success()
    assert ep.run_oracle(), ep.task.progress(ep)
    assert all(ep.task.stage_success(ep)), ep.task.progress(ep)
    assert ep.time_s <= ep.task.horizon_s
