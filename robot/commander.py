"""The arm commander: position commands for the arm and the gripper, one control tick at a time.

Both the simulated episode (:class:`scenes.task.Episode`, which steps MuJoCo each tick) and
the planner's kinematic recorder (:class:`sadiff_core.actions.recorder.MotionRecorder`, which
records each tick's commands) are commanders: every motion helper — straight TCP moves,
free-space joint moves, grasps — is written once against this class and ends in
:meth:`ArmCommander.tick`, so a planned motion and an executed one cannot drift apart.
"""

from __future__ import annotations

import abc

import numpy as np

from robot.ik import ArmIK
from robot.motion import linear_path, min_jerk
from robot.robots import RobotConfig

__all__ = ["CONTROL_DT_S", "ArmCommander"]

CONTROL_DT_S = 0.01
"""Control period, seconds (5 physics steps of 2 ms in the simulator)."""


class ArmCommander(abc.ABC):
    """Commands an arm by joint position targets, one per control tick.

    Attributes a subclass sets before its first motion:
        robot: the arm's :class:`~robot.robots.RobotConfig`. ik: its :class:`~robot.ik.ArmIK`.
        q_cmd: (n_arm,) commanded joint positions, radians. grip_cmd: commanded finger opening, metres.
    """

    robot: RobotConfig
    ik: ArmIK
    q_cmd: np.ndarray
    grip_cmd: float

    @abc.abstractmethod
    def tick(self) -> None:
        """Apply (or record) the current commands for one control period."""

    def follow_joints(self, q_path: np.ndarray) -> None:
        """Command the arm along (K, n_arm) joint positions, one per control tick."""
        for q in q_path:
            self.q_cmd = np.asarray(q, float)
            self.tick()

    def follow(self, T_path: np.ndarray) -> float:
        """Track (K, 4, 4) TCP targets, one per tick, by IK; returns the max tracking error, m."""
        q_path, err = self.ik.track(self.q_cmd, T_path)
        self.follow_joints(q_path)
        return float(err.max()) if len(err) else 0.0

    def commanded_tcp(self) -> np.ndarray:
        """T_base_tcp (4, 4) of the commanded joint positions."""
        return self.ik.fk(self.q_cmd)

    def move_to(self, T_target: np.ndarray, duration_s: float) -> float:
        """Move the TCP from its commanded pose to ``T_target`` along a straight minimum-jerk path."""
        return self.follow(linear_path(self.commanded_tcp(), T_target, duration_s, CONTROL_DT_S))

    def move_to_joint(
        self, T_target: np.ndarray, duration_s: float | None = None, q_seed: np.ndarray | None = None
    ) -> bool:
        """Free-space move: IK for the goal (multi-start), then a minimum-jerk joint path.

        ``q_seed`` (n_arm,) picks the IK branch: the goal is first solved from it (e.g. the
        grasp configuration, so that the Cartesian approach that follows stays on the same
        branch). The duration stretches so that no joint exceeds half its velocity limit.
        Returns whether IK converged (if not, the arm goes to the best pose IK found).
        """
        ok = False
        if q_seed is not None:
            q_goal, ok = self.ik.solve(q_seed, T_target)
        if not ok:
            q_goal, ok = self.ik.solve_multi(self.q_cmd, T_target)
        dq = q_goal - self.q_cmd
        # Peak speed of a minimum-jerk profile is 1.875 × the mean speed.
        v_max = 0.5 * np.asarray(self.robot.max_vel_rad_s)
        t_min = float(np.max(1.875 * np.abs(dq) / v_max))
        t = max(t_min, duration_s or 0.0, 0.3)
        s = min_jerk(int(round(t / CONTROL_DT_S)) + 1)
        self.follow_joints(self.q_cmd + s[:, None] * dq)
        return ok

    def grip(self, close: bool, duration_s: float = 0.5, squeeze_to_m: float = 0.0) -> None:
        """Close or open the gripper, then wait.

        Closing drives each finger toward ``squeeze_to_m`` (0 = fully shut); the grip force is
        about 1000 N/m × (contact opening − squeeze_to_m), so a target just inside a thin-walled
        object's surface holds it without crushing through its walls.
        """
        self.grip_cmd = float(squeeze_to_m) if close else self.robot.finger_open_m
        self.wait(duration_s)

    def wait(self, duration_s: float) -> None:
        """Hold the commands for ``duration_s`` seconds (at least one tick)."""
        for _ in range(max(1, int(round(duration_s / CONTROL_DT_S)))):
            self.tick()
