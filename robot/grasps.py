"""Grasp planning the oracles and the planner's primitives share.

Every function here drives an :class:`~robot.commander.ArmCommander` — the simulated episode
for an oracle, the kinematic recorder for a plan — so a scripted demonstration and a planned
execution grasp by the very same code:

- handle grasps (drawers, doors, lids): the approach tilted down toward a vertical face, both
  wrist branches tried in a dry run of the IK over the whole opening (:func:`plan_grasp`),
  the move in, the close, the release and the retreat;
- side grasps of upright vessels (:func:`side_grasp_plan`, :func:`pre_grasps`);
- the pushing fingertips' geometry.

Frames follow the Panda hand (:mod:`robot.motion`): TCP z is the approach direction, TCP y the
direction the fingers close along. Positions are metres in the base frame.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from robot.commander import CONTROL_DT_S, ArmCommander
from robot.ik import ArmIK, IKConfig
from robot.motion import facing, linear_path, min_jerk, pose
from robot.robots import home_q, robot_config, robot_urdf

__all__ = [
    "FACE_HALF_M",
    "FACE_HALF_WIDTH_M",
    "TIP_BELOW_TCP_M",
    "TIP_CLEARANCE_M",
    "HAND_ABOVE_TCP_M",
    "SIDE_GRASP_PITCH_RAD",
    "SIDE_GRASP_PITCHES_RAD",
    "SIDE_GRASP_GROUPS",
    "MIN_WRIST_CLEARANCE_M",
    "HAND_BODY_TCP_M",
    "HAND_CLEARANCE_M",
    "hand_clears",
    "tilted_approach",
    "grasp_rotations_from",
    "approach_paths",
    "wrist_flipped",
    "ORACLE_IK",
    "branch_ik",
    "GraspPlan",
    "plan_grasp",
    "joint_move",
    "grasp_handle",
    "release_and_retreat",
    "side_grasp_plan",
    "pre_grasps",
]

# ----------------------------------------------------------------- pushing fingertips
FACE_HALF_M = 0.0088
"""Half thickness of the closed fingertips along the push direction (TCP x), metres."""
FACE_HALF_WIDTH_M = 0.015
"""Half width of the fingertips' face across the push direction (TCP y), metres."""
TIP_BELOW_TCP_M = 0.0095
"""How far the fingertips reach below the TCP, metres."""
TIP_CLEARANCE_M = 0.003
"""Height of the fingertips above the table while pushing, metres."""
HAND_ABOVE_TCP_M = 0.037
"""Height of the palm's underside above the TCP: objects must be lower than the pushing palm."""


# ----------------------------------------------------------------- handle grasps
def tilted_approach(inward: np.ndarray, tilt_rad: float) -> np.ndarray:
    """(3,) unit approach direction: ``inward`` made horizontal, then pitched down by ``tilt_rad``."""
    h = np.array([inward[0], inward[1], 0.0])
    h /= np.linalg.norm(h)
    return np.cos(tilt_rad) * h + np.array([0.0, 0.0, -np.sin(tilt_rad)])


def _rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1.0) / 2.0, -1.0, 1.0)))


def grasp_rotations_from(R_now: np.ndarray, approach: np.ndarray, close_dir: np.ndarray) -> list[np.ndarray]:
    """Both (3, 3) TCP orientations with z along ``approach`` and y along ±``close_dir``.

    The two-finger hand is symmetric under a half turn about its approach axis, so both grasp
    the handle alike; they differ in where the wrist starts. Nearest to ``R_now`` first.
    """
    cands = [facing(approach, close_dir), facing(approach, -np.asarray(close_dir))]
    return sorted(cands, key=lambda R: _rotation_angle(R_now, R))


def approach_paths(
    T_now: np.ndarray, T_grasp: np.ndarray, pre_m: float = 0.1, approach_s: float = 0.9
) -> list[np.ndarray]:
    """TCP paths (each (K, 4, 4)) to a pre-grasp ``pre_m`` back along the approach, in, and a
    0.3 s dwell at the grasp (the IK, velocity-limited, catches up before the fingers close)."""
    T_pre = T_grasp.copy()
    T_pre[:3, 3] -= pre_m * T_grasp[:3, 2]
    travel = float(np.linalg.norm(T_pre[:3, 3] - T_now[:3, 3]))
    turn = _rotation_angle(T_now[:3, :3], T_pre[:3, :3])
    return [
        linear_path(T_now, T_pre, max(1.0, 0.5 + travel / 0.3 + turn / 1.2), CONTROL_DT_S),
        linear_path(T_pre, T_grasp, approach_s, CONTROL_DT_S),
        np.repeat(T_grasp[None], int(round(0.3 / CONTROL_DT_S)), axis=0),
    ]


def wrist_flipped(q: np.ndarray, lo: float, hi: float) -> np.ndarray | None:
    """(n_arm,) ``q`` with the last arm joint turned by a half turn, or None if out of [lo, hi].

    On both robots the last joint turns the hand about the TCP z axis, so the TCP keeps its
    position and the fingers swap sides: the other branch of the same grasp, with the wrist
    at the other end of its range.
    """
    for turn in (-np.pi, np.pi):
        q2 = np.asarray(q, float).copy()
        q2[-1] += turn
        if lo + 0.05 <= q2[-1] <= hi - 0.05:
            return q2
    return None


ORACLE_IK = IKConfig(velocity_scale=0.8)
"""IK settings of the opening oracles: a hand turning with a door near the base needs fast
shoulder motion; at the default half of the joint velocity limits the IK falls behind."""


@functools.cache
def branch_ik(robot: str, flipped: bool) -> ArmIK | None:
    """The robot's oracle IK resting at its ready pose, or at the ready pose with the wrist
    flipped (None if the wrist cannot turn so far).

    The IK's posture task pulls toward the rest pose; on the flipped branch it must pull
    toward the flipped rest, or the arm untwists the wrist with its other joints.
    """
    cfg = robot_config(robot)
    q_rest = home_q(robot)
    ik = ArmIK(robot_urdf(robot), cfg.arm_joints, cfg.tcp_frame, q_rest, np.asarray(cfg.max_vel_rad_s), ORACLE_IK)
    if not flipped:
        return ik
    q_rest = wrist_flipped(q_rest, ik.q_lower[-1], ik.q_upper[-1])
    if q_rest is None:
        return None
    return ArmIK(robot_urdf(robot), cfg.arm_joints, cfg.tcp_frame, q_rest, np.asarray(cfg.max_vel_rad_s), ORACLE_IK)


@dataclass
class GraspPlan:
    """A grasp and the IK branch that carries it through the whole opening.

    Attributes:
        T_grasp: (4, 4) TCP pose of the grasp.
        ik: the IK to track every Cartesian path with (:func:`branch_ik`).
        q_pre: (n_arm,) joint positions at the pre-grasp on the flipped branch (the arm
            moves there in joint space), else None.
        err_m: the dry run's largest TCP tracking error, metres.
        stride, substeps: the IK's for every tracked path (:meth:`ArmIK.track`; 1, 2 = every
            tick, two steps each).
    """

    T_grasp: np.ndarray
    ik: ArmIK
    q_pre: np.ndarray | None
    err_m: float
    stride: int = 1
    substeps: int = 2

    def follow(self, arm: ArmCommander, T_path: np.ndarray) -> float:
        """Track (K, 4, 4) TCP targets with this plan's IK; returns the max error, m."""
        q_path, err = self.ik.track(arm.q_cmd, T_path, stride=self.stride, substeps=self.substeps)
        arm.follow_joints(q_path)
        return float(err.max()) if len(err) else 0.0


def plan_grasp(
    arm: ArmCommander,
    position: np.ndarray,
    approach: np.ndarray,
    close_dir: np.ndarray,
    opening_path,
    tol_m: float = 0.003,
    stride: int = 1,
    substeps: int = 2,
) -> GraspPlan:
    """Choose the wrist branch whose whole motion the IK tracks within ``tol_m`` (else the best);
    ``stride``, ``substeps``: the IK's (:meth:`ArmIK.track`), for the dry run and the plan's paths.

    A dry run of the IK (no physics) over the approach and the opening stroke
    ``opening_path(T_grasp) -> (K, 4, 4)``, from the commanded joints and from the same
    joints with the wrist flipped: a hand that turns with a door by ~90° must start its
    wrist at the right end of the range.
    """
    branches = [(branch_ik(arm.robot.name, False), arm.q_cmd.copy(), False)]
    ik2 = branch_ik(arm.robot.name, True)
    q2 = wrist_flipped(arm.q_cmd, arm.ik.q_lower[-1], arm.ik.q_upper[-1])
    if ik2 is not None and q2 is not None:
        branches.append((ik2, q2, True))
    best: GraspPlan | None = None
    for ik, q0, is_flipped in branches:
        T0 = ik.fk(q0)
        R = grasp_rotations_from(T0[:3, :3], approach, close_dir)[0]
        T = pose(R, position)
        segs = approach_paths(T0, T)
        q, err = ik.track(q0, np.concatenate(segs + [opening_path(T)]), stride=stride, substeps=substeps)
        plan = GraspPlan(T, ik, q[len(segs[0]) - 1].copy() if is_flipped else None, float(err.max()), stride, substeps)
        if plan.err_m < tol_m:
            return plan
        if best is None or plan.err_m < best.err_m:
            best = plan
    return best


def joint_move(arm: ArmCommander, q_goal: np.ndarray, velocity_frac: float = 0.8) -> None:
    """Oracle: a minimum-jerk joint-space move to ``q_goal`` within ``velocity_frac`` of the limits."""
    dq = np.asarray(q_goal, float) - arm.q_cmd
    v = velocity_frac * np.asarray(arm.robot.max_vel_rad_s)
    t = max(1.0, float(np.max(1.875 * np.abs(dq) / v)))  # min-jerk peak speed = 1.875 × mean
    s = min_jerk(int(round(t / CONTROL_DT_S)) + 1)
    arm.follow_joints(arm.q_cmd + s[:, None] * dq)


def grasp_handle(arm: ArmCommander, plan: GraspPlan, *, opening_m: float | None = None) -> None:
    """Oracle: move to the pre-grasp, go in along the approach, close.

    ``opening_m`` (per finger) narrows the open gripper first, so the far finger fits between
    a handle and its face.
    """
    if opening_m is not None:
        arm.grip_cmd = float(opening_m)
    if plan.q_pre is not None:
        joint_move(arm, plan.q_pre)
        segs = approach_paths(arm.commanded_tcp(), plan.T_grasp)[1:]
    else:
        segs = approach_paths(arm.commanded_tcp(), plan.T_grasp)
    for path in segs:
        plan.follow(arm, path)
    arm.grip(close=True, duration_s=0.6)


def release_and_retreat(
    arm: ArmCommander, plan: GraspPlan, back_m: float = 0.1, duration_s: float = 0.8, opening_m: float | None = None
) -> None:
    """Oracle: open the gripper (to ``opening_m`` per finger, default fully) and back off along the approach.

    A narrow opening keeps the far finger from pushing the part back as it lets go.
    """
    if opening_m is None:
        arm.grip(close=False, duration_s=0.4)
    else:
        arm.grip_cmd = float(opening_m)
        arm.wait(0.4)
    T = arm.commanded_tcp()
    T1 = T.copy()
    T1[:3, 3] -= back_m * T[:3, 2]
    plan.follow(arm, linear_path(T, T1, duration_s, CONTROL_DT_S))


# ----------------------------------------------------------------- side grasps of vessels
SIDE_GRASP_PITCH_RAD = np.deg2rad(15.0)
"""How far a side grasp's approach is pitched down from level (lifts the wrist off the table)."""
SIDE_GRASP_PITCHES_RAD = (SIDE_GRASP_PITCH_RAD, np.deg2rad(30.0), np.deg2rad(45.0))
"""The pitches :func:`side_grasp_plan` tries in turn, until the wrist clears the table."""
MIN_WRIST_CLEARANCE_M = 0.08
"""How high above the table a side grasp keeps the joints from the elbow on (their origins)."""


SIDE_GRASP_GROUPS: tuple[tuple[float, tuple[float, ...]], ...] = (
    *((p, (0.0, -0.25, 0.25, -0.5, 0.5)) for p in SIDE_GRASP_PITCHES_RAD),
    *((p, (np.pi, np.pi - 0.25, np.pi + 0.25, 0.5 * np.pi, -0.5 * np.pi)) for p in SIDE_GRASP_PITCHES_RAD),
)
"""(pitch, approach yaws off the radial direction from the base) in the order
:func:`side_grasp_plan` tries them: each pitch outward (within ±30° of the radial direction),
then each pitch from beyond the object back toward the base (within ±15°) or from either side.
A long arm reaching an object near its base from the near side folds its elbow under the table;
from the far side or beside it the elbow stands clear."""


HAND_BODY_TCP_M = np.array(
    [[-0.03 * i, 0.05 * j, -0.03 * k] for i in (-1, 0, 1) for j in (-2, -1, 0, 1, 2) for k in (1, 2, 3, 4)], float
)
"""(60, 3) points sampling the Panda hand's body in the TCP frame (z out of the fingers, y the
way they close): 3 to 12 cm behind the fingertips, 20 cm across, 6 cm thick; what must not
touch another object on the way to a side grasp."""
HAND_CLEARANCE_M = 0.015
"""How near the hand's body (:data:`HAND_BODY_TCP_M`) may come to a point kept clear."""


def hand_clears(T_tcp: np.ndarray, keep_clear_base_m: np.ndarray) -> bool:
    """Whether the hand's body at TCP pose ``T_tcp`` (4, 4) stays :data:`HAND_CLEARANCE_M` from
    every point of ``keep_clear_base_m`` (N, 3)."""
    if len(keep_clear_base_m) == 0:
        return True
    body = HAND_BODY_TCP_M @ T_tcp[:3, :3].T + T_tcp[:3, 3]
    d2 = ((body[:, None, :] - keep_clear_base_m[None, :, :]) ** 2).sum(-1)
    return bool(d2.min() > HAND_CLEARANCE_M**2)


def side_grasp_plan(
    arm: ArmCommander, p_grasp: np.ndarray, keep_clear_base_m: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Near-level side grasp at ``p_grasp`` and its approach.

    Candidates (:data:`SIDE_GRASP_GROUPS`): approach directions within ±30° of the radial
    direction from the base (and, failing those, within ±15° of the way back toward it or
    from either side),
    each with the hand rolled either way, pitched down by each of
    :data:`SIDE_GRASP_PITCHES_RAD` in turn. A candidate is feasible when IK reaches the
    grasp, the pre-grasp above it (on the same branch) and the straight approach between
    them. The first feasible candidate that keeps every joint from the third on (the elbow on)
    :data:`MIN_WRIST_CLEARANCE_M` above the table is taken, and the search stops there (a level
    hand this low can drag the forearm over the table): the Panda's 15° always has one (11 cm
    and more on the development seeds), while the UR10's wrist, level with a grasp 6 cm up,
    lies on the table (1–2 cm) and needs 30–45°.
    Where no outward pitch does, the same pitches from beyond the object or beside it: a
    UR10 reaching a cup 42 cm from its base from the near side folds its elbow 10 cm under the
    table top (and stops on the table 20 cm above the grasp), from the far side its elbow
    stands 71 cm up. Where none does, the clearest candidate of all. (Until issue 19 the search
    tried every candidate of a pitch and took the clearest; stopping at the first that clears
    cut a pour's plan by about a third.) A candidate whose hand
    would touch one of ``keep_clear_base_m`` (N, 3: other objects' observed points, such as the
    pot a mug is poured into) at the grasp or beside it is not feasible.

    Returns:
        R: (3, 3) TCP orientation; d: (3,) horizontal approach direction;
        q_pre: (n,) joint positions at the pre-grasp.
    """
    radial = np.arctan2(p_grasp[1], p_grasp[0])
    keep_clear = np.zeros((0, 3)) if keep_clear_base_m is None else np.asarray(keep_clear_base_m, float).reshape(-1, 3)
    best = None
    for pitch, dyaws in SIDE_GRASP_GROUPS:
        for dyaw in dyaws:
            d = np.array([np.cos(radial + dyaw), np.sin(radial + dyaw), 0.0])
            for roll in (1.0, -1.0):
                close = roll * np.cross([0.0, 0.0, 1.0], d)
                R = facing(d * np.cos(pitch) - np.array([0.0, 0.0, np.sin(pitch)]), close)
                T_grasp = pose(R, p_grasp)
                pre, pre2 = pre_grasps(T_grasp, d)
                if not (hand_clears(T_grasp, keep_clear) and hand_clears(pre2, keep_clear)):
                    continue
                q_grasp, ok = arm.ik.solve_multi(arm.q_cmd, T_grasp, n_random=4)
                if not ok:
                    continue
                q_pre, ok = arm.ik.solve(q_grasp, pre)
                if not ok:
                    continue
                q_path, err = arm.ik.track(
                    q_pre, np.concatenate([linear_path(pre, pre2, 0.8, 0.01), linear_path(pre2, T_grasp, 0.8, 0.01)])
                )
                if err.max() > 0.004:
                    continue
                clearance = float(min(arm.ik.joint_positions(q)[2:, 2].min() for q in q_path[::10]))
                if clearance >= MIN_WRIST_CLEARANCE_M:
                    return R, d, q_pre  # the first candidate that keeps the joints clear
                if best is None or clearance > best[0] + 0.01:
                    best = (clearance, R, d, q_pre)
    if best is None:
        raise RuntimeError("no reachable side grasp")
    return best[1], best[2], best[3]


def pre_grasps(T_grasp: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(above, beside): 12 cm above and 3 cm short of the grasp, then 3 cm short of it."""
    beside = T_grasp.copy()
    beside[:3, 3] -= 0.03 * d
    above = beside.copy()
    above[2, 3] += 0.12
    return above, beside
