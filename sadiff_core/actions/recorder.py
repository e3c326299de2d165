"""A kinematic stand-in for an episode: it plans motions tick by tick without simulating physics.

The oracles' motion helpers (``scenes.tasks.*``: approach paths, IK branch choice, side grasps)
only use an episode's kinematic side — the commanded joints, the IK, ``move_to``, ``grip``,
``wait`` — and every one of those ends in :meth:`tick`. :class:`MotionRecorder` borrows the
episode's own methods (the very same functions, so planned and executed motions cannot
drift apart) and records each tick's commanded joints and gripper instead of stepping MuJoCo.
The recording is the plan's joint trajectory; :func:`sadiff_core.actions.execute.execute`
replays it in the simulator.
"""

from __future__ import annotations

import numpy as np

from scenes.robots import RobotConfig
from scenes.task import Episode

__all__ = ["MotionRecorder"]


class MotionRecorder:
    """Records commanded (q, gripper) per control tick.

    Args:
        robot: the arm's :class:`~scenes.robots.RobotConfig`. ik: its :class:`~sadiff_core.ik.ArmIK`.
        q0: (n,) commanded joints to start from. grip0: commanded finger opening, metres.
    """

    follow_joints = Episode.follow_joints
    follow = Episode.follow
    commanded_tcp = Episode.commanded_tcp
    move_to = Episode.move_to
    move_to_joint = Episode.move_to_joint
    grip = Episode.grip
    wait = Episode.wait

    def __init__(self, robot: RobotConfig, ik, q0: np.ndarray, grip0: float) -> None:
        self.robot, self.ik = robot, ik
        self.q_cmd = np.asarray(q0, float).copy()
        self.grip_cmd = float(grip0)
        self.q: list[np.ndarray] = []
        self.gripper_m: list[float] = []
        self.marks: dict[str, int] = {}

    @classmethod
    def of(cls, ep: Episode) -> "MotionRecorder":
        """A recorder starting from the episode's commanded state."""
        return cls(ep.robot, ep.ik, ep.q_cmd, ep.grip_cmd)

    def tick(self) -> None:
        self.q.append(self.q_cmd.copy())
        self.gripper_m.append(self.grip_cmd)

    def mark(self, name: str) -> None:
        """Remember the current tick under ``name`` (e.g. where the object motion starts)."""
        self.marks[name] = len(self.q)

    @property
    def n_ticks(self) -> int:
        return len(self.q)

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """(q (K, n), gripper (K,)) recorded so far."""
        if not self.q:
            return np.zeros((0, len(self.q_cmd))), np.zeros(0)
        return np.stack(self.q), np.asarray(self.gripper_m)
