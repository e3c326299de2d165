"""The robot layer: the arm commander both the episode and the recorder are, and the grasp
planning the oracles and the planner's primitives share (robot/commander.py, robot/grasps.py)."""

from __future__ import annotations

import numpy as np
import pytest

from robot.commander import CONTROL_DT_S, ArmCommander
from robot.grasps import (
    MIN_WRIST_CLEARANCE_M,
    SIDE_GRASP_PITCH_RAD,
    grasp_rotations_from,
    hand_clears,
    plan_grasp,
    pre_grasps,
    side_grasp_plan,
    tilted_approach,
    wrist_flipped,
)
from robot.motion import pose, top_down
from sadiff_core.actions.recorder import MotionRecorder
from scenes.registry import get_task, make_episode
from scenes.task import Episode


def test_the_episode_and_the_recorder_are_one_commander():
    ep = make_episode("pick_block_plate", 1)
    rec = MotionRecorder.of(ep)
    assert isinstance(ep, ArmCommander) and isinstance(rec, ArmCommander)
    assert Episode.move_to is MotionRecorder.move_to is ArmCommander.move_to  # one implementation, not copies
    goal = ep.commanded_tcp()
    goal[:3, 3] += [0.05, -0.03, -0.04]
    ticks0 = len(ep.recording.t_s)
    for arm in (ep, rec):
        arm.move_to(goal, 0.5)
        arm.grip(close=True, duration_s=0.1)
    q_rec, g_rec = rec.trajectory()
    assert len(q_rec) == len(ep.recording.t_s) - ticks0 == round(0.5 / CONTROL_DT_S) + round(0.1 / CONTROL_DT_S)
    np.testing.assert_allclose(rec.q_cmd, ep.q_cmd)  # the same commands, tick for tick
    assert g_rec[-1] == ep.grip_cmd == 0.0
    np.testing.assert_allclose(rec.commanded_tcp()[:3, 3], goal[:3, 3], atol=2e-3)


def test_tilted_approach_is_horizontal_inward_pitched_down():
    a = tilted_approach(np.array([2.0, 0.0, 0.7]), np.deg2rad(30))
    np.testing.assert_allclose(np.linalg.norm(a), 1.0)
    np.testing.assert_allclose(a, [np.cos(np.deg2rad(30)), 0.0, -np.sin(np.deg2rad(30))], atol=1e-12)


def test_grasp_rotations_face_the_approach_and_close_across_the_bar():
    approach, close = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    R_now = top_down(0.0)
    rots = grasp_rotations_from(R_now, approach, close)
    assert len(rots) == 2
    for R in rots:
        np.testing.assert_allclose(R[:, 2], approach, atol=1e-12)
        assert abs(abs(R[:, 1] @ close) - 1.0) < 1e-12
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    angle = [np.arccos(np.clip((np.trace(R_now.T @ R) - 1) / 2, -1, 1)) for R in rots]
    assert angle[0] <= angle[1]  # nearest to the hand's orientation first


def test_wrist_flip_turns_the_last_joint_by_half_a_turn_within_limits():
    q = np.array([0.0, 0.1, 0.0, -2.0, 0.0, 2.0, 0.3])
    q2 = wrist_flipped(q, -2.9, 2.9)
    assert q2 is not None and np.allclose(q2[:-1], q[:-1]) and np.isclose(abs(q2[-1] - q[-1]), np.pi)
    assert wrist_flipped(q, -0.5, 0.5) is None  # no room for a half turn


def test_pre_grasps_come_down_from_above_and_short_of_the_grasp():
    T = pose(top_down(0.0), [0.5, 0.1, 0.05])
    d = np.array([1.0, 0.0, 0.0])
    above, beside = pre_grasps(T, d)
    np.testing.assert_allclose(beside[:3, 3], [0.47, 0.1, 0.05])
    np.testing.assert_allclose(above[:3, 3], [0.47, 0.1, 0.17])
    np.testing.assert_allclose(above[:3, :3], T[:3, :3])


def test_side_grasp_of_a_cup_is_reachable_and_pitched_down():
    ep = make_episode("pour_cup_bowl", 2)
    cup = ep.objects["src"]
    c = ep.body_pose(cup.body)[:3, 3]
    p = c + [0.0, 0.0, 0.6 * 2 * cup.size_m[2]]
    R, d, q_pre = side_grasp_plan(MotionRecorder.of(ep), p)
    assert np.isclose(np.linalg.norm(d), 1.0) and abs(d[2]) < 1e-12
    assert np.isclose(np.arcsin(-R[2, 2]), SIDE_GRASP_PITCH_RAD)  # the approach z pitched 15° down
    above, _ = pre_grasps(pose(R, p), d)
    np.testing.assert_allclose(ep.ik.fk(q_pre)[:3, 3], above[:3, 3], atol=2e-3)


def test_the_ur10s_side_grasp_pitches_down_until_its_wrist_clears_the_table():
    """Level with a cup's side 6 cm up, the UR10's wrist lies on the table (development seed
    500003: 1.9 cm); the grasp pitches down further until it clears it."""
    ep = make_episode("pour_cup_bowl", 500003, "embodiment")
    cup = ep.objects["src"]
    c = ep.body_pose(cup.body)[:3, 3]
    p = c + [0.0, 0.0, 0.6 * 2 * cup.size_m[2]]
    R, d, q_pre = side_grasp_plan(MotionRecorder.of(ep), p)
    assert np.arcsin(-R[2, 2]) > SIDE_GRASP_PITCH_RAD + 1e-6
    q, ok = ep.ik.solve_multi(q_pre, pose(R, p), n_random=4)
    assert ok and ep.ik.joint_positions(q)[2:, 2].min() >= MIN_WRIST_CLEARANCE_M


def _pour_grasp(ep, keep_clear=None):
    cup = ep.objects["src"]
    p = ep.body_pose(cup.body)[:3, 3] + [0.0, 0.0, 0.6 * 2 * cup.size_m[2]]
    return p, side_grasp_plan(MotionRecorder.of(ep), p, keep_clear)


def test_the_ur10_reaches_a_cup_near_its_base_from_beyond_it():
    """A cup 42 cm from the UR10's base (development seed 500000): from the near side every grasp
    folds the elbow under the table top; from beyond the cup it stands well clear of it."""
    ep = make_episode("pour_cup_bowl", 500000, "embodiment")
    p, (R, d, q_pre) = _pour_grasp(ep)
    assert d[:2] @ p[:2] < 0  # the approach heads back toward the base
    assert ep.ik.joint_positions(q_pre)[2:, 2].min() >= MIN_WRIST_CLEARANCE_M


def test_a_side_grasp_keeps_the_hand_off_the_points_it_is_told_to():
    """The mug of development seed 500007 is best reached from beyond it, where its pot stands:
    told to keep clear of the pot's points, the hand comes from the side instead."""
    ep = make_episode("pour_mug_pot", 500007, "embodiment")
    pot = ep.objects["dest"]
    c = ep.body_pose(pot.body)[:3, 3]
    r = min(pot.size_m[:2])  # half extents
    ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = np.concatenate([np.c_[c[0] + r * np.cos(ang), c[1] + r * np.sin(ang), np.full(24, z)] for z in (0.02, 0.06)])
    _, (R_free, _, _) = _pour_grasp(ep)
    p, (R, d, _) = _pour_grasp(ep, ring)
    assert hand_clears(pose(R, p), ring) and not hand_clears(pose(R_free, p), ring)


@pytest.mark.parametrize("task", ["open_drawer", "open_cabinet_door"])
def test_handle_grasp_plan_tracks_the_whole_opening(task):
    ep = make_episode(task, 4)
    spec = get_task(task)
    position, approach, close, _ = spec.grasp_spec(ep)
    joint = ep.objects["part"].joint
    target_q = ep.joint_range(joint)[0] + 0.8 * np.diff(ep.joint_range(joint))[0]
    rec = MotionRecorder.of(ep)
    plan = plan_grasp(
        rec, position, approach, close / np.linalg.norm(close), lambda T: spec.opening_path(ep, T, target_q)
    )
    assert plan.err_m < 0.003  # the IK follows approach and stroke within 3 mm on the chosen branch
    np.testing.assert_allclose(plan.T_grasp[:3, 3], position)
    np.testing.assert_allclose(plan.T_grasp[:3, 2], approach / np.linalg.norm(approach), atol=1e-9)
    assert rec.n_ticks == 0  # planning is a dry run: nothing commanded yet
