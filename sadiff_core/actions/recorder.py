"""A kinematic stand-in for an episode: it plans motions tick by tick without simulating physics.

The oracles' motion helpers (approach paths, IK branch choice, side grasps: :mod:`robot.grasps`)
drive an :class:`~robot.commander.ArmCommander` — the commanded joints, the IK, ``move_to``,
``grip``, ``wait`` — and every one of those ends in :meth:`~robot.commander.ArmCommander.tick`.
:class:`MotionRecorder` is a commander like the simulated episode (the very same methods, so
planned and executed motions cannot drift apart) that records each tick's commanded joints and
gripper instead of stepping MuJoCo. The recording is the plan's joint trajectory;
:func:`scenes.execute.execute` replays it in the simulator.
"""

from __future__ import annotations

import numpy as np

from robot.commander import ArmCommander
from robot.robots import RobotConfig

__all__ = ["MotionRecorder"]


class MotionRecorder(ArmCommander):
    """Records commanded (q, gripper) per control tick.

    Args:
        robot: the arm's :class:`~robot.robots.RobotConfig`. ik: its :class:`~robot.ik.ArmIK`.
        q0: (n,) commanded joints to start from. grip0: commanded finger opening, metres.
    """

    def __init__(self, robot: RobotConfig, ik, q0: np.ndarray, grip0: float) -> None:
        self.robot, self.ik = robot, ik
        self.q_cmd = np.asarray(q0, float).copy()
        self.grip_cmd = float(grip0)
        self.q: list[np.ndarray] = []
        self.gripper_m: list[float] = []
        self.marks: dict[str, int] = {}

    @classmethod
    def of(cls, arm: ArmCommander) -> "MotionRecorder":
        """A recorder starting from another commander's commanded state (e.g. an episode's)."""
        return cls(arm.robot, arm.ik, arm.q_cmd, arm.grip_cmd)

    def fork(self) -> "MotionRecorder":
        """A recorder from this one's commanded state, with nothing recorded: a motion tried on it
        is kept with :meth:`absorb` or dropped."""
        return MotionRecorder(self.robot, self.ik, self.q_cmd, self.grip_cmd)

    def absorb(self, other: "MotionRecorder") -> None:
        """Append what ``other`` (a :meth:`fork` of this recorder) recorded, marks included, and
        take on its commanded state."""
        n = len(self.q)
        self.q.extend(other.q)
        self.gripper_m.extend(other.gripper_m)
        self.marks.update({k: v + n for k, v in other.marks.items()})
        self.q_cmd, self.grip_cmd = other.q_cmd.copy(), other.grip_cmd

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
