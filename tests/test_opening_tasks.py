"""The opening skills: fixtures and parts as objects, placement, the success predicate, oracles."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from scenes.registry import make_episode, tasks_for_skill
from scenes.render import RenderConfig
from scenes.tasks.articulated import FIXTURE, PART, SUCCESS_FRACTION, joint_fraction

SLIDE = ("open_drawer", "open_sliding_door", "open_sliding_lid")
HINGE = ("open_cabinet_door", "open_microwave", "open_chest_lid")


def test_registered_under_their_skills():
    assert set(SLIDE) <= {t.name for t in tasks_for_skill("slide_opening")}
    assert set(HINGE) <= {t.name for t in tasks_for_skill("hinge_opening")}


@pytest.mark.parametrize("task", SLIDE + HINGE)
def test_fixture_and_part_are_separate_objects(task):
    ep = make_episode(task, 0)
    part, fixture = ep.objects[PART], ep.objects[FIXTURE]
    assert ep.layout.target == PART
    assert (part.role, fixture.role) == ("source", "fixture")
    assert part.body == f"{FIXTURE}_part" and part.joint == f"{FIXTURE}_joint"
    assert fixture.phrase in ep.instruction
    # The part's geoms segment as the part, the carcass's as the fixture.
    gmap = ep.geom_object_map()
    names = [o.name for o in ep.layout.objects]
    part_geoms = [g for g in range(ep.model.ngeom) if ep.model.body(ep.model.geom_bodyid[g]).name == part.body]
    assert part_geoms and all(names[gmap[g]] == PART for g in part_geoms)
    with ep.renderer(RenderConfig(width_px=64, height_px=64)) as r:
        obs = r.observe(ep.data)
    assert obs.mask(PART).sum() > 0, "the camera must see the part in the first frame"
    assert obs.mask(FIXTURE).sum() > 0


@pytest.mark.parametrize("task", SLIDE + HINGE)
def test_success_is_the_joint_fraction(task):
    ep = make_episode(task, 3)
    joint = ep.objects[PART].joint
    assert abs(joint_fraction(ep, joint)) < 0.02 and not ep.success()
    lo, hi = ep.joint_range(joint)
    adr = ep.model.joint(joint).qposadr[0]
    for frac, expected in ((SUCCESS_FRACTION - 0.05, False), (SUCCESS_FRACTION + 0.05, True)):
        ep.data.qpos[adr] = lo + frac * (hi - lo)
        mujoco.mj_forward(ep.model, ep.data)
        assert ep.success() is expected
        assert ep.task.progress(ep)["open_fraction"] == pytest.approx(frac)


@pytest.mark.parametrize("variant", ["train", "instance", "category", "embodiment"])
def test_fixtures_face_the_robot_on_the_table(variant):
    for task in SLIDE + HINGE:
        for seed in range(4):
            ep = make_episode(task, seed, variant)
            T = ep.body_pose(FIXTURE)
            yaw = np.arctan2(T[1, 0], T[0, 0])
            assert abs(yaw) <= np.deg2rad(25) + 1e-9
            hx, hy, _ = ep.objects[FIXTURE].size_m
            corners = T[:2, 3] + (T[:2, :2] @ np.array([[hx, hx, -hx, -hx], [hy, -hy, hy, -hy]])).T
            assert corners[:, 0].max() < 0.75, f"{task} seed {seed}: fixture off the table's far edge"
            # Distractors keep clear of the fixture's footprint.
            for o in ep.layout.objects:
                if o.role == "distractor":
                    assert np.hypot(*(ep.body_pose(o.body)[:2, 3] - T[:2, 3])) > np.hypot(hx, hy)


def test_category_variant_swaps_the_fixture():
    train = {make_episode(t, 0).objects[FIXTURE].category for t in SLIDE + HINGE}
    category = {make_episode(t, 0, "category").objects[FIXTURE].category for t in SLIDE + HINGE}
    assert not train & category


@pytest.mark.parametrize("task", SLIDE + HINGE)
def test_oracle_opens_the_part(task):
    ep = make_episode(task, 1)
    assert ep.run_oracle(), ep.task.progress(ep)
    assert ep.task.progress(ep)["open_fraction"] > 0.8
