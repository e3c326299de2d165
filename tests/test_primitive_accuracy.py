"""The pour's aim and hold, the push's gain on a turning box: geometry, and the oracle's own flows
through the pipeline on development seeds (500000+) where the earlier primitives failed."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sadiff_core.actions import ActionConfig, ObjectGeometry
from sadiff_core.actions.primitives import _about_approach_axis, _mouth_over, _push_backs, _tilt_rad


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
