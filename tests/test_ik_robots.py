"""Robots load in MuJoCo and pinocchio alike; IK reaches targets inside the limits."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from robot.ik import arm_ik
from robot.robots import ROBOTS, home_q, robot_config
from scenes.registry import make_episode
from scenes.workcell import WorkcellConfig, build_workcell, camera_intrinsics, camera_pose

ROBOT_NAMES = sorted(ROBOTS)


@pytest.mark.parametrize("robot", ROBOT_NAMES)
def test_pinocchio_fk_matches_mujoco(robot: str) -> None:
    model = build_workcell(WorkcellConfig(robot=robot)).compile()
    data = mujoco.MjData(model)
    cfg = robot_config(robot)
    ik = arm_ik(robot)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(ik.q_lower, ik.q_upper)
        for name, v in zip(cfg.arm_joints, q):
            data.qpos[model.joint(name).qposadr[0]] = v
        mujoco.mj_kinematics(model, data)
        b = model.body(cfg.tcp_frame).id
        T = ik.fk(q)
        np.testing.assert_allclose(T[:3, 3], data.xpos[b], atol=1e-9)
        np.testing.assert_allclose(T[:3, :3], data.xmat[b].reshape(3, 3), atol=1e-9)


@pytest.mark.parametrize("robot", ROBOT_NAMES)
def test_ik_reaches_a_top_down_target_within_limits(robot: str) -> None:
    ik = arm_ik(robot)
    target = np.eye(4)
    target[:3, :3] = np.diag([1.0, -1.0, -1.0])
    target[:3, 3] = [0.55, 0.12, 0.12]
    q, ok = ik.solve_multi(home_q(robot), target)
    assert ok
    dp, dr = ik.pose_error(ik.fk(q), target)
    assert dp < 1e-3 and dr < 1e-2
    assert np.all(q >= ik.q_lower - 1e-9) and np.all(q <= ik.q_upper + 1e-9)


def test_ik_tracking_respects_velocity_limits() -> None:
    ik = arm_ik("panda")
    q0 = home_q("panda")
    T0 = ik.fk(q0)
    far = T0.copy()
    far[:3, 3] += [0.1, 0.25, -0.2]
    path = np.repeat(far[None], 50, axis=0)  # a step target: IK must ramp, not jump
    q, _ = ik.track(q0, path)
    dq = np.diff(np.vstack([q0, q]), axis=0) / ik.cfg.dt_s
    assert np.all(np.abs(dq) <= ik.model.velocityLimit + 1e-6)


def test_unreachable_target_is_reported() -> None:
    ik = arm_ik("panda")
    target = np.eye(4)
    target[:3, 3] = [2.0, 0.0, 0.5]  # two metres away
    _, ok = ik.solve_multi(home_q("panda"), target, n_random=2)
    assert not ok


def test_camera_projection_matches_the_render() -> None:
    ep = make_episode("pick_can_basket", seed=1)
    with ep.renderer() as r:
        obs = r.observe(ep.data)
    K, T = camera_intrinsics(ep.workcell.camera, 128, 128), camera_pose(ep.workcell.camera)
    np.testing.assert_allclose(obs.K, K)
    from robot.camera import project_points

    for name in ("obj", "dest"):
        ys, xs = np.nonzero(obs.mask(name))
        uv, z = project_points(K, T, ep.body_pose(ep.objects[name].body)[:3, 3])
        # The projected centre falls within a few pixels of the mask's centroid (which leans
        # toward the visible top faces).
        assert abs(uv[0] - (xs.mean() + 0.5)) < 2.5 and abs(uv[1] - (ys.mean() + 0.5)) < 3.5, name
        assert 0.5 < z < 2.5


def test_gripper_grasps_physically() -> None:
    """No weld: the block rises with the closed fingers only through contact friction."""
    ep = make_episode("pick_block_plate", seed=2)
    obj = ep.objects["obj"]
    from scenes.tasks.common import pick

    z0 = ep.body_pose(obj.body)[2, 3]
    pick(ep, obj, lift_m=0.12)
    assert ep.body_pose(obj.body)[2, 3] - z0 > 0.1
    assert ep.model.neq == 1  # the finger mimic coupling is the only equality
    ep.grip(close=False, duration_s=0.8)
    assert ep.body_pose(obj.body)[2, 3] - z0 < 0.02  # released, it falls back


def test_track_with_a_stride_interpolates_within_a_millimetre_of_every_tick():
    """Solving every 3rd tick and interpolating the joints tracks a curved 10 ms path almost as
    well as solving every tick (the planner's default, ActionConfig.ik_stride)."""
    ik = arm_ik("panda")
    q0 = home_q("panda")
    T0 = ik.fk(q0)
    s = np.linspace(0.0, 1.0, 400)
    path = np.repeat(T0[None], len(s), 0)
    path[:, 0, 3] += 0.2 * s
    path[:, 2, 3] -= 0.2 * np.sin(np.pi * s)
    q1, e1 = ik.track(q0, path)
    q3, e3 = ik.track(q0, path, stride=3)
    assert q3.shape == q1.shape and e3.shape == e1.shape
    assert e1.max() < 1e-4 and e3.max() < 2e-3
    assert np.abs(q3 - q1).max() < 0.01
    assert np.allclose(q3[-1], q1[-1], atol=2e-3)  # the last target is always solved
    with pytest.raises(ValueError, match="stride"):
        ik.track(q0, path, stride=0)


@pytest.mark.parametrize("robot", ROBOT_NAMES)
def test_direct_qp_step_equals_pink_solve_ik(robot: str) -> None:
    """The closed-form QP (the default backend) gives pink.solve_ik's step, limits active or not."""
    from robot.ik import ArmIK, IKConfig
    from robot.robots import robot_urdf

    cfg = robot_config(robot)

    def make(backend: str) -> ArmIK:
        return ArmIK(
            robot_urdf(robot),
            cfg.arm_joints,
            cfg.tcp_frame,
            home_q(robot),
            np.asarray(cfg.max_vel_rad_s),
            IKConfig(backend=backend),
        )

    direct, ref = make("direct"), make("pink")
    rng = np.random.default_rng(0)
    moved = 0.0
    for i in range(60):
        q = np.clip(direct.q_rest + rng.normal(0, 0.4, direct.nq), direct.q_lower, direct.q_upper)
        if i % 5 == 0:
            q = direct.q_lower + 1e-3  # the position limits bind
        target = direct.fk(np.clip(direct.q_rest + rng.normal(0, 0.5, direct.nq), direct.q_lower, direct.q_upper))
        dt = [0.01, 0.03, 0.05][i % 3]  # the velocity limits bind at the larger steps
        a, b = direct.step(q, target, dt), ref.step(q, target, dt)
        np.testing.assert_allclose(a, b, atol=1e-8)
        moved = max(moved, float(np.abs(a - q).max()))
    assert moved > 1e-2  # the steps compared are real motions
