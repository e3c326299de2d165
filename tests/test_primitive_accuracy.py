"""The pour's aim and hold, the push's gain on a turning box: geometry, and the oracle's own flows
through the pipeline on development seeds (500000+) where the earlier primitives failed."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robot.motion import top_down
from sadiff_core.actions import ActionConfig, ObjectGeometry
from sadiff_core.actions.primitives import (
    _about_approach_axis,
    _leaning,
    _mouth_over,
    _open_top,
    _over_the_top,
    _push_backs,
    _push_end,
    _push_height,
    _solid_top,
    _tilt_rad,
)


def _box_points(centre, half_x, half_y, height, yaw_rad=0.0, n=400, seed=0) -> np.ndarray:
    """(n, 3) points filling a box's volume (a stand-in for its observed depth points)."""
    rng = np.random.default_rng(seed)
    local = rng.uniform([-half_x, -half_y, 0.0], [half_x, half_y, height], size=(n, 3))
    R = Rotation.from_euler("z", yaw_rad).as_matrix()
    return local @ R.T + np.asarray(centre, float)


def _disc_points(centre, radius, height, n=400, seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    r, a = radius * np.sqrt(rng.random(n)), rng.uniform(0, 2 * np.pi, n)
    return np.c_[r * np.cos(a), r * np.sin(a), rng.uniform(0.0, height, n)] + np.asarray(centre, float)


def _turn_about_line(axis, point, angle: float, T: int = 20) -> np.ndarray:
    """(T, 4, 4) a turn from 0 to ``angle`` (rad, evenly stepped) about the line through
    ``point`` (3,) along the unit ``axis`` (3,): the point stays put."""
    out = np.tile(np.eye(4), (T, 1, 1))
    for k, a in enumerate(np.linspace(0.0, angle, T)):
        R = Rotation.from_rotvec(a * np.asarray(axis, float)).as_matrix()
        out[k, :3, :3], out[k, :3, 3] = R, np.asarray(point, float) - R @ np.asarray(point, float)
    return out


def test_a_box_turned_toward_the_push_is_pushed_on_until_its_side_lies_flush():
    cfg = ActionConfig()
    u = np.array([1.0, 0.0, 0.0])
    square_on = ObjectGeometry.from_points(_box_points([0.5, 0.0, 0.0], 0.03, 0.06, 0.04))
    b0, b1 = _push_backs(square_on, u, cfg)
    assert b0 == pytest.approx(b1) and b0 == pytest.approx(0.03, abs=0.004)

    corner_first = ObjectGeometry.from_points(_box_points([0.5, 0.0, 0.0], 0.03, 0.06, 0.04, yaw_rad=np.deg2rad(40)))
    b0, b1 = _push_backs(corner_first, u, cfg)
    # The corner reaches 3·cos40° + 6·sin40° ≈ 6.1 cm back (the points' 98th percentile a little
    # less: few lie near a corner); the side that turns flush (the short one, 40° away) is 3 cm:
    # the face must gain well over a centimetre on the centre.
    assert b0 > b1 + 0.015
    assert b1 == pytest.approx(0.03, abs=0.004)

    puck = ObjectGeometry.from_points(_disc_points([0.5, 0.0, 0.0], 0.03, 0.025))
    assert puck.footprint_fill < cfg.box_min_fill < corner_first.footprint_fill
    b0, b1 = _push_backs(puck, u, cfg)
    assert b0 == b1


def test_a_push_ends_where_the_object_meets_a_standing_reference_and_runs_on_over_a_flat_one():
    cfg = ActionConfig()
    cup = ObjectGeometry.from_points(_disc_points([0.40, 0.0, 0.0], 0.03, 0.10))
    c_path = np.c_[np.linspace(0.40, 0.60, 41), np.zeros(41), np.full(41, 0.05)]  # into the bowl's middle
    u = np.array([1.0, 0.0, 0.0])
    bowl = ObjectGeometry.from_points(_disc_points([0.60, 0.0, 0.0], 0.08, 0.06))
    end = _push_end(c_path, 0, 40, cup, bowl, u, cfg)
    # The cup's front (3 cm ahead of its centre) stops at the bowl's wall (x = 0.52), not in it.
    front = c_path[end, 0] + 0.03
    assert 0.52 - 0.015 <= front <= 0.52 + 0.005 and end < 40
    marker = ObjectGeometry.from_points(_disc_points([0.60, 0.0, 0.0], 0.04, 0.002))
    assert _push_end(c_path, 0, 40, cup, marker, u, cfg) == 40  # a marker is pushed onto
    assert _push_end(c_path, 0, 40, cup, None, u, cfg) == 40
    touching = ObjectGeometry.from_points(_disc_points([0.50, 0.0, 0.0], 0.07, 0.06))
    assert _push_end(c_path, 0, 40, cup, touching, u, cfg) == 1  # already against it: the shortest push
    # A tall cup is pushed at its wall, 2 cm up; a puck just over the table.
    assert _push_height(cup, cfg) == pytest.approx(0.2 * cup.height_m) and 0.015 < _push_height(cup, cfg) <= 0.025
    puck = ObjectGeometry.from_points(_disc_points([0.40, 0.0, 0.0], 0.035, 0.025))
    assert _push_height(puck, cfg) == pytest.approx(0.003)


def test_a_block_to_stack_on_is_solid_and_a_basket_or_drawer_is_walled():
    cfg = ActionConfig()
    rng = np.random.default_rng(0)
    block = _box_points([0.5, 0.0, 0.0], 0.025, 0.025, 0.05)
    block[:, 2] = np.where(rng.random(len(block)) < 0.6, 0.05, block[:, 2])  # its top face seen, and a side
    assert _solid_top(ObjectGeometry.from_points(block), cfg)
    a = rng.uniform(0, 2 * np.pi, 600)
    rim = np.c_[0.5 + 0.08 * np.cos(a), 0.07 * np.sin(a), rng.uniform(0.0, 0.06, 600)]  # walls and their tops
    floor = np.c_[rng.uniform(0.45, 0.55, 200), rng.uniform(-0.04, 0.04, 200), np.zeros(200)]
    assert not _solid_top(ObjectGeometry.from_points(np.r_[rim, floor]), cfg)
    plate = _disc_points([0.5, 0.0, 0.0], 0.08, 0.012)
    assert not _solid_top(ObjectGeometry.from_points(plate), cfg)  # too low to stand up: a floor anyway


def test_the_tipped_mouth_is_aimed_short_of_the_destinations_middle():
    cfg = ActionConfig()
    cup = ObjectGeometry.from_points(_disc_points([0.45, -0.15, 0.0], 0.028, 0.10))
    bowl = ObjectGeometry.from_points(_disc_points([0.55, 0.10, 0.0], 0.085, 0.06))
    T_grasp = np.eye(4)
    T_grasp[:3, :3] = Rotation.from_euler("y", 90, degrees=True).as_matrix()  # approach along +x
    T_grasp[:3, 3] = [0.45, -0.15, 0.06]
    # A lifted pour: up 14 cm and over by a rough 20 cm, tipping to 145°, then back upright.
    n = 32
    ang = np.deg2rad(145) * np.r_[np.zeros(8), np.linspace(0, 1, 16), np.linspace(1, 0.2, 8)]
    T_rel = np.tile(np.eye(4), (n, 1, 1))
    T_rel[:, :3, :3] = Rotation.from_rotvec(ang[:, None] * np.array([1.0, 0.0, 0.0])).as_matrix()
    T_rel[:, :3, 3] = np.clip(np.arange(n) / 12, 0, 1)[:, None] * np.array([0.05, 0.20, 0.14])
    mouth = np.array([0.45, -0.15, cup.top_z_m])
    for sign in (1.0, -1.0):
        aimed = _mouth_over(_about_approach_axis(T_rel, T_grasp, sign), mouth, bowl, cfg)
        k = int(np.argmax(_tilt_rad(aimed)))
        R, t = aimed[k, :3, :3], aimed[k, :3, 3]
        m = R @ mouth + t
        out_of_mouth = R[:, 2].copy()
        out_of_mouth[2] = 0
        out_of_mouth /= np.linalg.norm(out_of_mouth)
        r_bowl = min(bowl.half_major_m, bowl.half_minor_m)
        want = bowl.centre_base_m[:2] - cfg.pour_aim_short * r_bowl * out_of_mouth[:2]
        assert np.linalg.norm(m[:2] - want) < 1e-6
        assert m[2] >= bowl.top_z_m + cfg.pour_mouth_clearance_m - 1e-9
        assert np.allclose(aimed[0], np.eye(4))  # the shift grows from nothing at the grasp


def test_a_ball_is_found_by_its_sphere_and_a_box_is_not():
    rng = np.random.default_rng(1)
    d = rng.normal(size=(300, 3))
    d[:, 0] = -np.abs(d[:, 0])  # the half toward a camera at −x
    d[:, 2] = np.abs(d[:, 2])  # and above the equator
    centre = np.array([0.5, 0.1, 0.03])
    ball = ObjectGeometry.from_points(centre + 0.03 * d / np.linalg.norm(d, axis=1, keepdims=True))
    c, r, rms = ball.sphere_fit()
    assert np.allclose(c, centre, atol=1e-6) and r == pytest.approx(0.03)
    assert ball.centre_base_m[2] > centre[2] + 0.01  # the extents' middle is well above the centre
    box = ObjectGeometry.from_points(_box_points([0.5, 0.0, 0.0], 0.03, 0.06, 0.04))
    _, r_box, rms_box = box.sphere_fit()
    assert rms < ActionConfig().ball_fit_rms * r < rms_box / r_box * r


@pytest.mark.parametrize(
    "task, seed",
    [
        ("pour_cup_bowl", 500006),  # the lifted mouth ended 7.6 cm off a bowl of 8.3 cm: no bead in
        ("pour_mug_pot", 500007),  # the turn toward the pot ran the wrist out of travel
        ("push_brick", 500023),  # pushed corner first, the brick turned flush and stopped 2.9 cm short
        ("pick_apple_box", 500032),  # closed a centimetre above the ball's equator: it popped out
        ("open_cabinet_door", 500012),  # seen by its top edge only: grasped at the edge's middle, it stalled at 41 %
    ],
)
def test_the_oracles_own_flows_now_succeed_where_the_primitive_failed(task, seed):
    from sadiff_core.eval.rollout import RolloutSpec, run_rollout

    r = run_rollout(
        RolloutSpec(task=task, seed=seed, variant="train", checkpoint="checkpoints/sadiff_flow", flows="ground_truth")
    )
    assert r["error"] == "", r.get("traceback")
    assert r["feasible"], r["problems"]
    assert r["success"], r.get("progress")


def test_a_block_is_stacked_on_the_lower_blocks_top():
    """The model's own flow on a development seed where the walled placement had lowered the
    block into the lower one (stacking read as pick-and-place, as the paper explains it)."""
    from sadiff_core.eval.rollout import RolloutSpec, run_rollout

    r = run_rollout(
        RolloutSpec(task="stack_blocks", seed=500002, variant="train", checkpoint="checkpoints/sadiff_flow")
    )
    assert r["error"] == "", r.get("traceback")
    assert r["skill"] == "pick_place" and r["success"], r.get("progress")


def _drawer_points(front_x=0.40, half_depth=0.075, half_width=0.065, wall=0.07, front=0.10, seed=0) -> np.ndarray:
    """(n, 3) what the camera sees of an open drawer from behind its cabinet: the inside of its
    front (x = ``front_x``) down to the floor's edge, its side walls' tops reaching back toward
    the carcass (+x), and a handle standing 6 cm off the front's far side. No floor."""
    rng = np.random.default_rng(seed)
    face = np.c_[
        np.full(300, front_x), rng.uniform(-half_width - 0.015, half_width + 0.015, 300), rng.uniform(0.005, front, 300)
    ]
    tops = np.c_[
        rng.uniform(front_x, front_x + half_depth, 120), np.repeat([-half_width, half_width], 60), np.full(120, wall)
    ]
    handle = np.c_[np.full(40, front_x - 0.06), rng.uniform(-0.04, 0.04, 40), np.full(40, 0.07)]
    return np.concatenate([face, tops, handle])


def test_a_walled_destination_takes_the_object_inside_its_walls_lowered_in_with_the_palm_along_it():
    """The lifted end misses an open drawer seen only by its front's inside and its walls' tops:
    the object goes between the walls, clear of them and off the handle's side, is lowered
    straight in to 2 cm over the floor, and the palm turns along the drawer's width."""
    from robot.motion import pose, top_down
    from sadiff_core.actions.primitives import _release_over

    cfg = ActionConfig()
    drawer = ObjectGeometry.from_points(_drawer_points())
    block = ObjectGeometry.from_points(_box_points([0.55, 0.30, 0.0], 0.02, 0.02, 0.04))
    c0 = block.centre_base_m
    T = 32
    T_rel = np.repeat(np.eye(4)[None], T, axis=0)
    T_rel[:, :3, 3] = np.linspace([0, 0, 0], [0.40 - 0.10 - c0[0], -c0[1], 0.0], T)  # ends 10 cm short of the front
    T_grasp = pose(top_down(np.deg2rad(30.0)), c0)  # fingers 30° off the drawer's width
    out = _release_over(T_rel, T_grasp, block, drawer, cfg)
    c = np.einsum("tij,j->ti", out[:, :3, :3], c0) + out[:, :3, 3]
    end = c[-1]
    assert 0.40 + 0.02 + 0.01 <= end[0] <= 0.40 + 0.075, end  # inside: behind the front, not by the handle
    assert abs(end[1]) <= 0.065 - 0.02 - 0.01 + 1e-9, end  # clear of the side walls
    assert end[2] - (c0[2] - block.bottom_z_m) == pytest.approx(drawer.bottom_z_m + cfg.place_lower_m, abs=1e-6)
    over = len(c) - 1 - int(np.argmax(c[::-1, 2] >= c[:, 2].max() - 1e-9))  # the last frame over the walls
    assert c[over, 2] - (c0[2] - block.bottom_z_m) >= drawer.top_z_m
    assert np.ptp(c[over:, :2], axis=0).max() < 1e-6  # from there straight down
    finger = (out[-1] @ T_grasp)[:3, 1]
    assert abs(finger[1]) == pytest.approx(1.0, abs=1e-3)  # the palm along the drawer's width (base y)


def test_a_placement_whose_lifted_end_lies_on_the_destination_is_left_as_it_is():
    from robot.motion import pose, top_down
    from sadiff_core.actions.primitives import _release_over

    basket = ObjectGeometry.from_points(_box_points([0.5, 0.0, 0.0], 0.08, 0.08, 0.10))
    block = ObjectGeometry.from_points(_box_points([0.5, 0.3, 0.0], 0.02, 0.02, 0.04))
    T_rel = np.repeat(np.eye(4)[None], 16, axis=0)
    T_rel[:, :3, 3] = np.linspace([0, 0, 0], [0.0, -0.3, 0.0], 16)
    out = _release_over(T_rel, pose(top_down(0.0), block.centre_base_m), block, basket, ActionConfig())
    np.testing.assert_array_equal(out, T_rel)


def _door_edge_points(hinge_y=-0.10, width=0.20, top=0.25, height=0.02, thick=0.018, seed=0) -> np.ndarray:
    """(n, 3) a closed door's top edge as the camera behind its cabinet sees it: a strip
    ``width`` long (base y, from the hinge at ``hinge_y``), ``thick`` deep (x about 0.5), ``height`` high."""
    rng = np.random.default_rng(seed)
    n = 200
    return np.c_[
        rng.uniform(0.5 - thick / 2, 0.5 + thick / 2, n),
        rng.uniform(hinge_y, hinge_y + width, n),
        rng.uniform(top - height, top, n),
    ]


def test_a_door_seen_by_its_top_edge_is_pinched_there_at_the_end_away_from_its_hinge():
    from sadiff_core.actions.primitives import _edge_pinch, _turn_about

    cfg = ActionConfig()
    door = ObjectGeometry.from_points(_door_edge_points())
    hinge = np.array([0.5, -0.10, 0.0])
    R = Rotation.from_rotvec(np.linspace(0.0, 1.4, 32)[:, None] * np.array([0.0, 0.0, 1.0])).as_matrix()
    point, approach, close = _edge_pinch(door, _turn_about(R, hinge), cfg)
    assert point[1] == pytest.approx(0.10 - cfg.edge_inset_m, abs=0.01)  # in from the free end
    assert point[2] == pytest.approx(door.top_z_m - cfg.edge_depth_m)
    np.testing.assert_allclose(approach, [0.0, 0.0, -1.0])
    assert abs(close[0]) == pytest.approx(1.0, abs=0.02)  # across the panel, not along it
    # The same door hinged at its other edge is pinched at the other end.
    other = _edge_pinch(door, _turn_about(R.transpose(0, 2, 1), np.array([0.5, 0.10, 0.0])), cfg)
    assert other[0][1] == pytest.approx(-0.10 + cfg.edge_inset_m, abs=0.01)
    # A door seen whole (20 cm of it high) keeps the handle grasp.
    assert _edge_pinch(ObjectGeometry.from_points(_door_edge_points(height=0.20)), _turn_about(R, hinge), cfg) is None


def _vessel_points(centre, radius, height, lid: bool, n=600, seed=0) -> np.ndarray:
    """(n, 3) a cylinder's outer wall facing the camera (−x half), and a filled top disc where it
    has a ``lid`` (a can), only the rim where it is open (a cup)."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(np.pi / 2, 3 * np.pi / 2, n)
    wall = np.c_[radius * np.cos(a), radius * np.sin(a), rng.uniform(0.0, height, n)]
    b = rng.uniform(0, 2 * np.pi, n // 2)
    r = radius * (np.sqrt(rng.random(n // 2)) if lid else rng.uniform(0.85, 1.0, n // 2))
    top = np.c_[r * np.cos(b), r * np.sin(b), np.full(n // 2, height)]
    return np.concatenate([wall, top]) + np.asarray(centre, float)


def test_an_open_vessel_is_told_from_a_can_by_its_seen_middle():
    cfg = ActionConfig()
    cup = ObjectGeometry.from_points(_vessel_points([0.5, 0.0, 0.0], 0.028, 0.10, lid=False))
    can = ObjectGeometry.from_points(_vessel_points([0.5, 0.0, 0.0], 0.03, 0.09, lid=True))
    short_cup = ObjectGeometry.from_points(_vessel_points([0.5, 0.0, 0.0], 0.03, 0.06, lid=False))
    assert _open_top(cup, cfg) and not _open_top(can, cfg) and not _open_top(short_cup, cfg)


def test_a_vessel_held_from_the_side_ends_over_the_destinations_top_and_the_push_of_a_tall_one_leans():
    cfg = ActionConfig()
    cup = ObjectGeometry.from_points(_vessel_points([0.45, 0.1, 0.0], 0.028, 0.10, lid=False))
    bowl = ObjectGeometry.from_points(_disc_points([0.60, -0.1, 0.0], 0.08, 0.06))
    T_rel = np.tile(np.eye(4), (21, 1, 1))
    T_rel[:, :3, 3] = np.linspace([0, 0, 0], [0.15, -0.2, 0.0], 21)  # onto the bowl's middle, down on its floor
    out = _over_the_top(T_rel, cup, bowl, cfg)
    bottom_end = out[-1, 2, 3] + cup.bottom_z_m
    assert bottom_end == pytest.approx(bowl.top_z_m + cfg.place_drop_m, abs=1e-6)
    assert out[0, 2, 3] == 0.0 and np.allclose(out[:, :2, 3], T_rel[:, :2, 3]), "it rises on the way, not sideways"
    lifted = T_rel.copy()
    lifted[:, 2, 3] += 0.2
    assert np.allclose(_over_the_top(lifted, cup, bowl, cfg), lifted), "an end high enough stands"

    u = np.array([np.cos(0.7), np.sin(0.7), 0.0])
    for R in (top_down(0.7), top_down(0.7 - np.pi)):  # either way the face is turned
        Rl = _leaning(R, u, cfg.push_lean_rad)
        assert float(Rl[:, 2] @ u) == pytest.approx(np.sin(cfg.push_lean_rad)), "the fingertips lead the push"
        assert np.allclose(Rl[:, 1], R[:, 1]), "the lean is about the fingers' closing axis"
    assert np.allclose(_leaning(top_down(0.7), u, 0.0), top_down(0.7))


@pytest.mark.slow
@pytest.mark.parametrize(
    "task, seed, skill",
    [
        ("pour_glass_tray", 500005, "pick_place"),  # grasped from above, the glass swung over in the hand
        ("pour_mug_pot", 500004, "pushing"),  # pushed upright, the mug tipped over
    ],
)
def test_a_pouring_scene_instructed_to_place_or_push_its_vessel_succeeds(task, seed, skill):
    from sadiff_core.eval.rollout import RolloutSpec, run_rollout
    from sadiff_core.model.counterfactual import adaptation_instruction

    r = run_rollout(
        RolloutSpec(
            task=task,
            seed=seed,
            variant="train",
            checkpoint="checkpoints/sadiff_flow",
            judge_skill=skill,
            instruction=adaptation_instruction(task, seed, "train", skill),
        )
    )
    assert r["error"] == "", r.get("traceback")
    assert r["skill"] == skill and r["feasible"], r["problems"]
    assert r["success"], r.get("progress")


def test_a_box_wider_than_the_open_hand_is_not_picked_and_the_plan_says_why():
    from robot.robots import robot_config
    from sadiff_core.actions import MotionRecorder, plan_motion

    class _NoIK:  # the check comes before any motion: nothing may be solved
        def __getattr__(self, name):
            raise AssertionError(f"the IK was asked to {name}")

    book = ObjectGeometry.from_points(_box_points([0.5, 0.0, 0.0], 0.09, 0.06, 0.03))
    panda = robot_config("panda")
    rec = MotionRecorder(panda, _NoIK(), np.zeros(len(panda.arm_joints)), 0.04)
    motion = plan_motion(rec, "pick_place", book, np.tile(np.eye(4), (5, 1, 1)), cfg=ActionConfig(smoothing=None))
    assert not motion.feasible and "cannot be picked up" in motion.problems[0] and "11." in motion.problems[0]


def test_a_door_seen_by_its_top_edge_turns_about_an_upright_line_not_a_lids_level_one():
    from sadiff_core.actions.primitives import turn_fits_part

    rng = np.random.default_rng(0)
    strip = np.c_[rng.uniform(0.51, 0.524, 300), rng.uniform(-0.11, 0.11, 300), rng.uniform(0.225, 0.245, 300)]
    door = ObjectGeometry.from_points(strip)
    lid = ObjectGeometry.from_points(_box_points([0.5, 0.0, 0.12], 0.08, 0.16, 0.01))

    upright = _turn_about_line([0, 0, 1], [0.517, 0.11, 0.0], 1.4)
    level = _turn_about_line([0, 1, 0], [0.61, 0.0, 0.235], 1.4)  # a lid's, about a line behind the door at its top
    assert turn_fits_part(upright, door) and not turn_fits_part(level, door)
    assert turn_fits_part(level, lid), "a lid, seen whole from above, may turn about a level line"
    assert turn_fits_part(np.tile(np.eye(4), (5, 1, 1)), door), "no turn: nothing to rule out"


def test_a_lid_the_flow_turns_like_a_door_is_turned_about_its_far_side_front_up():
    from sadiff_core.actions.primitives import _lid_turn, turn_fits_part

    cfg = ActionConfig()
    rng = np.random.default_rng(1)
    # A toolbox lid seen from above: 12 cm deep toward the robot (−x), 32 cm wide, at 12 cm.
    lid_pts = np.c_[rng.uniform(0.44, 0.56, 900), rng.uniform(-0.16, 0.16, 900), rng.uniform(0.12, 0.128, 900)]
    lid = ObjectGeometry.from_points(lid_pts)
    door_like = _turn_about_line([0.0, 0.0, 1.0], [0.44, 0.16, 0.0], 1.3)
    assert not turn_fits_part(door_like, lid, cfg)
    T = _lid_turn(door_like, lid, cfg)
    assert turn_fits_part(T, lid, cfg)
    front = np.array([0.44, 0.0, 0.124, 1.0])
    back = np.array([0.56, 0.0, 0.128, 1.0])
    assert (T[-1] @ front)[2] > 0.124 + 0.08, "the front rises"
    assert np.allclose((T[-1] @ back)[:3], back[:3], atol=0.01), "the far side is the hinge"
    assert Rotation.from_matrix(T[-1, :3, :3]).magnitude() == pytest.approx(1.3, abs=0.01)


def test_a_door_the_flow_turns_like_a_lid_is_swung_out_about_its_left_end():
    """A safe's door seen by its top edge, which the flow turned like a lid in every sample
    (development seeds 500007, 500010, 500013): it is swung out toward the robot about an
    upright line at its left end as seen from the robot (or its right, as configured)."""
    from dataclasses import replace

    from sadiff_core.actions.primitives import _door_turn, turn_fits_part

    cfg = ActionConfig()
    rng = np.random.default_rng(2)
    # The robot at the origin looks along +x; the door's top edge at x ≈ 0.52, 22 cm wide.
    strip = np.c_[rng.uniform(0.51, 0.524, 300), rng.uniform(-0.11, 0.11, 300), rng.uniform(0.225, 0.245, 300)]
    door = ObjectGeometry.from_points(strip)
    lid_like = _turn_about_line([0.0, -1.0, 0.0], [0.61, 0.0, 0.235], 1.5)
    assert not turn_fits_part(lid_like, door, cfg)
    for left in (True, False):
        T = _door_turn(lid_like, door, replace(cfg, door_hinge_left=left))
        assert turn_fits_part(T, door, cfg)
        hinge_y, free_y = (0.11, -0.11) if left else (-0.11, 0.11)  # the robot's left is +y
        hinge = np.array([0.51, hinge_y, 0.235, 1.0])
        free = np.array([0.51, free_y, 0.235, 1.0])
        assert np.allclose((T[-1] @ hinge)[:3], hinge[:3], atol=0.01), "the hinge end stays"
        assert (T[-1] @ free)[0] < 0.51 - 0.15, "the free end swings out toward the robot"
        assert Rotation.from_matrix(T[-1, :3, :3]).magnitude() == pytest.approx(1.5, abs=0.01)


def test_a_knobbed_lid_slides_along_its_runners_however_askew_the_lifted_slide():
    """A lid turned 30° with a knob on top and runners reaching 11 cm past it on one side:
    the knob is found, and a lifted slide 45° off the runners (toward the robot, as the flow
    gave unseen lids) is turned onto them, as far as the lifted path went, sinking included."""
    from sadiff_core.actions.primitives import _knob, _squared_slide

    cfg = ActionConfig()
    yaw = np.deg2rad(30.0)
    along = np.array([np.cos(yaw), np.sin(yaw), 0.0])  # the runners' direction, the lid's long side
    across = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    rng = np.random.default_rng(3)
    u, v = rng.uniform(-0.11, 0.11, 1500), rng.uniform(-0.08, 0.08, 1500)
    centre = np.array([0.45, 0.05, 0.06])
    lid_pts = centre + u[:, None] * along + v[:, None] * across
    knob_at = centre - 0.06 * along + np.array([0.0, 0.0, 0.026])
    ku, kv = rng.uniform(-0.012, 0.012, 60), rng.uniform(-0.012, 0.012, 60)
    knob_pts = knob_at + ku[:, None] * along + kv[:, None] * across
    lid = ObjectGeometry.from_points(np.r_[lid_pts, knob_pts])
    # The box under the lid and its runners, 1 cm wide at the lid's sides, on 11 cm past it along +along.
    ru = rng.uniform(-0.11, 0.22, 600)
    rails = [centre + ru[:, None] * along + s * 0.085 * across - [0, 0, 0.001] for s in (-1, 1)]
    box = ObjectGeometry.from_points(np.r_[lid_pts - [0, 0, 0.03], *rails])

    k = _knob(lid, cfg)
    assert k is not None and np.linalg.norm(k[:2] - knob_at[:2]) < 0.01
    assert _knob(ObjectGeometry.from_points(lid_pts), cfg) is None, "no knob: none is made up"
    lifted = np.tile(np.eye(4), (20, 1, 1))
    skew = (along + np.array([-1.0, 0.0, 0.0])) / np.linalg.norm(along + np.array([-1.0, 0.0, 0.0]))
    lifted[:, :3, 3] = np.linspace(0.0, 0.08, 20)[:, None] * skew + np.linspace(0.0, -0.06, 20)[:, None] * [0, 0, 1]
    T = _squared_slide(lifted, lid, box, cfg)
    end = T[-1, :3, 3]
    assert np.allclose(end / np.linalg.norm(end), along, atol=0.02), "along the runners, on the side they reach past"
    assert np.linalg.norm(end) == pytest.approx(0.1, abs=0.002), "as far as the lifted path went (8 cm along, 6 down)"
    assert np.allclose(T[:, :3, :3], np.eye(3)) and np.allclose(T[:, 2, 3], 0.0)
    flipped = lifted.copy()
    flipped[:, :3, 3] *= -1.0  # the flow slid it the other way: the runners still decide
    assert float(_squared_slide(flipped, lid, box, cfg)[-1, :3, 3] @ along) > 0.09


def test_a_hinged_parts_handle_is_the_middle_of_its_bar_even_askew_to_the_robot():
    """A chest turned to the robot: its lid's handle, a bar along the lid's front, is found at
    the bar's middle, not at the end of it that stands out most toward the robot (development
    seed 500023, whose lid the oracle's own flow then never moved)."""
    from sadiff_core.actions.primitives import _handle
    from scenes.registry import make_episode
    from scenes.render import RenderConfig

    ep = make_episode("open_chest_lid", 500023)
    with ep.renderer(RenderConfig(width_px=128, height_px=128)) as r:
        obs = r.observe(ep.data)
    xyz, _ = obs.pixel_points_base()
    geom = ObjectGeometry.from_points(xyz.reshape(*obs.depth_m.shape, 3)[obs.mask(ep.layout.target)])
    bar = ep.data.geom_xpos[ep.model.geom(ep.objects[ep.layout.target].extra["handle_geom"]).id]
    cfg = ActionConfig()
    seen, axis = _handle(geom, cfg, hinged=True)

    def off_along_bar_m(p: np.ndarray) -> float:
        return abs(float((p - bar)[:2] @ axis[:2]))

    assert off_along_bar_m(seen) < 0.015
    assert off_along_bar_m(_handle(geom, cfg)[0]) > 0.03  # measured toward the robot: the bar's near end


def test_a_tall_bottle_the_arm_cannot_tip_the_lifted_way_is_poured_shallower():
    """An unseen category (development seed 500012): a bottle held 60 % up and tipped the lifted
    140° swings the hand out of reach either way, so the plan was refused; tipped at most 120° it
    pours every bead."""
    from sadiff_core.eval.rollout import RolloutSpec, run_rollout

    spec = dict(task="pour_cup_bowl", seed=500012, variant="category", checkpoint="checkpoints/sadiff_flow")
    rec = run_rollout(RolloutSpec(**spec))
    assert not rec["error"], rec.get("traceback")
    assert rec["feasible"] and rec["success"], rec["problems"]


def test_an_opening_whose_end_is_out_of_reach_is_followed_as_far_as_the_arm_reaches():
    from sadiff_core.actions import MotionRecorder
    from sadiff_core.actions.primitives import _follow_path
    from scenes.registry import make_episode

    ep = make_episode("open_chest_lid", 0)
    T0 = ep.ik.fk(ep.q_cmd)
    path = np.tile(T0, (200, 1, 1))
    path[:, 0, 3] += np.linspace(0.0, 0.9, 200)  # the last stretch runs far past the Panda's reach
    cfg = ActionConfig(smoothing=None)
    for min_share, followed in [(1.0, False), (0.2, True)]:
        rec, problems, notes = MotionRecorder(ep.robot, ep.ik, ep.q_cmd, 0.04), [], []
        _follow_path(rec, lambda f: path, "opening", problems, cfg, slowdowns=(1.0,), min_share=min_share, notes=notes)
        if followed:
            assert not problems and len(notes) == 1 and "as far as the arm reaches" in notes[0]
            reached = rec.ik.fk(rec.q_cmd)[0, 3] - T0[0, 3]
            # stopped where it left the path (within the tracking tolerance), past the share asked
            assert 0.2 * 0.9 - cfg.max_follow_error_m <= reached < 0.9 - 0.1
        else:
            assert not notes and "cannot follow" in problems[0]
