"""Pushing and wiping: layouts, the lift and coverage trackers, the success predicates, the oracles."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from robot.motion import pose, rot_z
from robot.names import UNSEEN_SKILLS
from sadiff_core.perception.detect import ground
from scenes.objects import yaw_quat
from scenes.registry import make_episode, tasks_for_skill
from scenes.render import RenderConfig
from scenes.tasks.common import Choice, RoleChoices
from scenes.tasks.pushing import (
    GOAL,
    MAX_LIFT_M,
    MAX_TILT_RAD,
    PUSH_DISTANCE_M,
    REACH_M,
    SUCCESS_RADIUS_M,
    LiftTracker,
    PushingConfig,
    support_distance,
)
from scenes.tasks.wiping import CONTACT_HEIGHT_M, COVERAGE_FRACTION, SPONGE, STAIN, CoverageTracker, WipingConfig

PUSH = ("push_puck", "push_book", "push_brick")
WIPE = ("wipe_stain",)


def _set_free_pose(ep, body: str, xyz, yaw: float = 0.0, quat=None) -> None:
    adr = ep.model.joint(f"{body}_free").qposadr[0]
    ep.data.qpos[adr : adr + 3] = xyz
    ep.data.qpos[adr + 3 : adr + 7] = yaw_quat(yaw) if quat is None else quat
    ep.data.qvel[:] = 0.0
    mujoco.mj_forward(ep.model, ep.data)


def test_registered_under_their_skills():
    assert {t.name for t in tasks_for_skill("pushing")} >= set(PUSH)
    assert [t.name for t in tasks_for_skill("wiping")] == list(WIPE)
    assert "wiping" in UNSEEN_SKILLS


# ---------------------------------------------------------------- trackers
def test_lift_tracker_flags_lifting_and_tipping():
    tr = LiftTracker(z0_m=0.02)
    tr.update(np.array([0.5, 0.0, 0.021]), np.array(yaw_quat(1.0)))
    assert tr.ok and tr.max_lift_m == pytest.approx(0.001) and tr.max_tilt_rad == pytest.approx(0.0, abs=1e-9)
    tr.update(np.array([0.5, 0.0, 0.02 + MAX_LIFT_M + 0.002]), np.array(yaw_quat(0.0)))
    assert not tr.ok, "a lift above 1 cm must fail"
    # The maximum sticks: coming back down does not undo a lift.
    tr.update(np.array([0.5, 0.0, 0.02]), np.array(yaw_quat(0.0)))
    assert not tr.ok and tr.ticks == 3
    tipped = LiftTracker(z0_m=0.02)
    a = MAX_TILT_RAD + 0.1
    tipped.update(np.array([0.5, 0.0, 0.02]), np.array([np.cos(a / 2), np.sin(a / 2), 0.0, 0.0]))
    assert tipped.max_tilt_rad == pytest.approx(a) and not tipped.ok


def test_coverage_tracker_counts_cells_under_the_footprint_in_contact():
    T_area = pose(rot_z(0.4), [0.5, 0.1, 0.0])
    tr = CoverageTracker(T_area, (0.06, 0.04), grid=(12, 8))
    assert tr.centres_m.shape == (96, 2) and tr.fraction == 0.0
    # A tool covering the area's left half (local x < 0), aligned with it, resting on the table.
    centre = T_area[:3, :3] @ np.array([-0.03, 0.0, 0.0]) + T_area[:3, 3]
    tool_half = (0.0301, 0.0401, 0.02)
    lifted = centre + [0.0, 0.0, tool_half[2] + CONTACT_HEIGHT_M + 0.002]
    assert tr.update(lifted, np.array(yaw_quat(0.4)), tool_half) == 0, "a tool off the table wipes nothing"
    assert tr.update(centre + [0.0, 0.0, tool_half[2]], np.array(yaw_quat(0.4)), tool_half) == 48
    assert tr.fraction == pytest.approx(0.5)
    # Turned a quarter turn it is 8 cm along the area's x and 6 cm across: it covers the middle.
    mid = T_area[:3, 3] + [0.0, 0.0, tool_half[2]]
    new = tr.update(mid, np.array(yaw_quat(0.4 + np.pi / 2)), tool_half)
    assert 0 < new < 48 and tr.fraction < 1.0
    with pytest.raises(ValueError, match="grid"):
        CoverageTracker(T_area, (0.06, 0.04), grid=(0, 8))


# ---------------------------------------------------------------- pushing
@pytest.mark.parametrize("variant", ["train", "instance", "category", "embodiment"])
def test_push_layouts(variant):
    for task in PUSH:
        for seed in range(3):
            ep = make_episode(task, seed, variant)
            obj, goal = ep.objects["obj"], ep.objects["goal"]
            assert (ep.layout.target, obj.role, goal.role) == ("obj", "source", "goal")
            assert goal.category == "target" and {"goal", "spot", "marker"} <= set(goal.synonyms)
            o, g = ep.body_pose("obj")[:2, 3], ep.body_pose("goal")[:2, 3]
            assert PUSH_DISTANCE_M[0] - 0.005 <= np.linalg.norm(g - o) <= PUSH_DISTANCE_M[1] + 0.005
            assert 0.33 <= g[0] <= 0.72 and abs(g[1]) <= 0.32
            start = np.asarray(ep.layout.params["push_start_xy_m"])
            assert REACH_M[0] <= np.hypot(*start) <= REACH_M[1], "the contact point behind the object must be reachable"
            assert np.dot(o - start, g - o) > 0, "the push starts on the far side of the object from the goal"
            # Distractors keep clear of the corridor from the push start to the goal.
            seg = g - start
            for d in (x for x in ep.layout.objects if x.role == "distractor"):
                p = ep.body_pose(d.body)[:2, 3]
                s = np.clip((p - start) @ seg / (seg @ seg), 0.0, 1.0)
                assert np.linalg.norm(p - (start + s * seg)) > ep.layout.params["corridor_radius_m"]
            # The goal marker collides with nothing.
            gid = ep.model.geom("goal_g").id
            assert ep.model.geom_contype[gid] == 0 and ep.model.geom_conaffinity[gid] == 0
            names = [x.name for x in ground(ep.instruction, ep.layout.objects)]
            assert names == ["obj", "goal"], ep.instruction


def test_push_objects_visible_and_categories_swap():
    for task in PUSH:
        ep = make_episode(task, 0)
        with ep.renderer(RenderConfig(width_px=64, height_px=64)) as r:
            obs = r.observe(ep.data)
        assert obs.mask("obj").sum() > 0 and obs.mask("goal").sum() > 0
        cat = make_episode(task, 0, "category").objects["obj"].category
        assert cat != ep.objects["obj"].category


def test_push_success_predicate():
    ep = make_episode("push_book", 2)
    assert not ep.success(), "the object starts 12-25 cm from the goal"
    g = ep.body_pose("goal")[:2, 3]
    z = ep.body_pose("obj")[2, 3]
    _set_free_pose(ep, "obj", [g[0] + 0.02, g[1], z], yaw=0.3)
    ep.task.on_tick(ep)
    assert ep.success() and ep.task.progress(ep)["goal_distance_m"] == pytest.approx(0.02, abs=1e-6)
    _set_free_pose(ep, "obj", [g[0] + SUCCESS_RADIUS_M + 0.005, g[1], z])
    assert not ep.success()
    # Carried there instead of pushed: lifted 2 cm on the way, success is lost for good.
    _set_free_pose(ep, "obj", [g[0], g[1], z + 0.02])
    ep.task.on_tick(ep)
    _set_free_pose(ep, "obj", [g[0], g[1], z])
    ep.task.on_tick(ep)
    assert not ep.success() and ep.task.progress(ep)["max_lift_m"] == pytest.approx(0.02, abs=1e-6)


def test_support_distance():
    ep = make_episode("push_brick", 0)
    obj = ep.objects["obj"]
    hx, hy, _ = obj.size_m
    assert support_distance(obj, 0.0, np.array([1.0, 0.0])) == pytest.approx(hx)
    assert support_distance(obj, np.pi / 2, np.array([1.0, 0.0])) == pytest.approx(hy)
    d = np.array([1.0, 1.0]) / np.sqrt(2)
    assert support_distance(obj, 0.0, d) == pytest.approx((hx + hy) / np.sqrt(2))
    puck = make_episode("push_puck", 0).objects["obj"]
    assert support_distance(puck, 1.0, d) == pytest.approx(puck.size_m[0])


def test_push_config_rejects_objects_taller_than_the_palm():
    tall = Choice("box", "box", (0.03, 0.03, 0.04), (0.03, 0.03, 0.05))
    with pytest.raises(ValueError, match="pushing palm"):
        PushingConfig("push_tall", RoleChoices(tall, tall, tall), GOAL)
    ball = Choice("ball", "sphere", (0.03, 0, 0), (0.03, 0, 0))
    with pytest.raises(ValueError, match="boxes or cylinders"):
        PushingConfig("push_ball", RoleChoices(ball, ball, ball), GOAL)


@pytest.mark.parametrize("task", PUSH)
def test_push_oracle(task):
    ep = make_episode(task, 5)
    assert ep.run_oracle(), ep.task.progress(ep)
    p = ep.task.progress(ep)
    assert p["goal_distance_m"] <= SUCCESS_RADIUS_M and p["max_lift_m"] <= MAX_LIFT_M
    # The object was pushed, not carried: it stayed on the table at every recorded tick.
    z = ep.recording.arrays()["pos/obj"][:, 2]
    assert z.max() - z[0] < 0.005
    assert ep.time_s <= ep.task.horizon_s


# ---------------------------------------------------------------- wiping
@pytest.mark.parametrize("variant", ["train", "instance", "category", "embodiment"])
def test_wipe_layouts(variant):
    for seed in range(3):
        ep = make_episode("wipe_stain", seed, variant)
        tool, area = ep.objects["tool"], ep.objects["area"]
        assert (ep.layout.target, tool.role, area.role) == ("tool", "source", "goal")
        assert ep.task.skill == "wiping"
        assert ep.coverage_tracker.fraction == 0.0, "the tool starts off the area"
        gid = ep.model.geom("area_g").id
        assert ep.model.geom_contype[gid] == 0 and ep.model.geom_conaffinity[gid] == 0
        assert sorted(x.name for x in ground(ep.instruction, ep.layout.objects)) == ["area", "tool"], ep.instruction
    assert make_episode("wipe_stain", 0, "category").objects["tool"].category != "sponge"


def test_wipe_objects_visible():
    ep = make_episode("wipe_stain", 1)
    with ep.renderer(RenderConfig(width_px=64, height_px=64)) as r:
        obs = r.observe(ep.data)
    assert obs.mask("tool").sum() > 0 and obs.mask("area").sum() > 0


def test_wipe_success_predicate():
    ep = make_episode("wipe_stain", 4)
    tool, area = ep.objects["tool"], ep.objects["area"]
    T = ep.body_pose(area.body)
    yaw = float(np.arctan2(T[1, 0], T[0, 0]))
    sx, _ = area.size_m[:2]
    hz = tool.size_m[2]
    # Slid across the area held 2 cm above the table: nothing counts.
    for s in np.linspace(-sx, sx, 9):
        _set_free_pose(ep, "tool", T[:3, :3] @ [s, 0.0, 0.0] + T[:3, 3] + [0, 0, hz + 0.02], yaw + np.pi / 2)
        ep.task.on_tick(ep)
    assert ep.task.progress(ep)["coverage"] == 0.0 and not ep.success()
    # One stroke along the middle, on the table, with the long side across: most of the area.
    for s in np.linspace(-sx, sx, 9):
        _set_free_pose(ep, "tool", T[:3, :3] @ [s, 0.0, 0.0] + T[:3, 3] + [0, 0, hz], yaw + np.pi / 2)
        ep.task.on_tick(ep)
    frac = ep.task.progress(ep)["coverage"]
    assert frac >= COVERAGE_FRACTION and ep.success()
    # A stroke over the first quarter only covers less than 70 %.
    ep2 = make_episode("wipe_stain", 4)
    for s in np.linspace(-sx, -0.5 * sx, 5):
        _set_free_pose(ep2, "tool", T[:3, :3] @ [s, 0.0, 0.0] + T[:3, 3] + [0, 0, hz], yaw + np.pi / 2)
        ep2.task.on_tick(ep2)
    assert 0 < ep2.task.progress(ep2)["coverage"] < COVERAGE_FRACTION and not ep2.success()


def test_wiping_config_rejects_a_tool_too_wide_to_grasp():
    wide = Choice("tray", "box", (0.1, 0.05, 0.01), (0.1, 0.05, 0.01))
    with pytest.raises(ValueError, match="open gripper"):
        WipingConfig("wipe_tray", RoleChoices(wide, wide, wide), STAIN)
    with pytest.raises(ValueError, match="press_m"):
        WipingConfig("wipe_hard", SPONGE, STAIN, press_m=0.05)


def test_wipe_oracle():
    ep = make_episode("wipe_stain", 7)
    assert ep.run_oracle(), ep.task.progress(ep)
    assert ep.task.progress(ep)["coverage"] >= COVERAGE_FRACTION
    # The sponge was carried (grasped, lifted) and ends lifted off the table.
    z = ep.recording.arrays()["pos/tool"][:, 2]
    assert z.max() > z[0] + 0.05 and z[-1] > z[0] + 0.05
    assert ep.time_s <= ep.task.horizon_s
