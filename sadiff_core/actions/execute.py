"""Replay a planned joint trajectory in the MuJoCo episode and judge it by the task's predicate."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenes.task import Episode

__all__ = ["ExecutionResult", "execute"]


@dataclass
class ExecutionResult:
    """What happened.

    Attributes:
        success: the task's success predicate after the motion and a settling pause.
        progress: the task's progress measures (e.g. beads in the bowl, how far the drawer opened).
        ticks: control ticks executed. sim_time_s: simulated seconds. wall_s: wall time.
    """

    success: bool
    progress: dict
    ticks: int
    sim_time_s: float
    wall_s: float


def execute(ep: Episode, q_rad: np.ndarray, gripper_m: np.ndarray, settle_s: float = 0.5) -> ExecutionResult:
    """Command ``q_rad`` (K, n) and ``gripper_m`` (K,) one tick each, wait ``settle_s``, judge."""
    import time

    q = np.asarray(q_rad, float)
    g = np.asarray(gripper_m, float)
    if q.ndim != 2 or q.shape[1] != len(ep.q_cmd) or g.shape != (len(q),):
        raise ValueError(f"q_rad must be (K, {len(ep.q_cmd)}) and gripper_m (K,), got {q.shape} and {g.shape}")
    t0 = time.perf_counter()
    for qk, gk in zip(q, g):
        ep.q_cmd = qk
        ep.grip_cmd = float(gk)
        ep.tick()
    ep.wait(settle_s)
    progress = ep.task.progress(ep) if hasattr(ep.task, "progress") else {}
    return ExecutionResult(ep.success(), progress, len(q), ep.time_s, time.perf_counter() - t0)
