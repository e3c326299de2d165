"""Replay a planned joint trajectory in the MuJoCo episode and judge it by the task's predicate."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robot.commander import CONTROL_DT_S
from scenes.task import Episode

__all__ = ["ExecutionResult", "execute"]


@dataclass
class ExecutionResult:
    """What happened.

    Attributes:
        success: the task's success predicate after the motion and a settling pause.
        progress: the task's progress measures (e.g. beads in the bowl, how far the drawer opened).
        ticks: control ticks executed. sim_time_s: simulated seconds. wall_s: wall time.
        body_poses: (F, nbody, 7) every body's position (m) and quaternion (w, x, y, z), base
            frame, at every ``record_every``-th tick and at the end (None unless recorded) — what
            a viewer plays back. frame_time_s: (F,) simulated time of each recorded frame.
        qpos: (F, nq) the joint positions at those frames (to render them), or None.
    """

    success: bool
    progress: dict
    ticks: int
    sim_time_s: float
    wall_s: float
    body_poses: np.ndarray | None = None
    frame_time_s: np.ndarray | None = None
    qpos: np.ndarray | None = None


def execute(
    ep: Episode, q_rad: np.ndarray, gripper_m: np.ndarray, settle_s: float = 0.5, record_every: int = 0
) -> ExecutionResult:
    """Command ``q_rad`` (K, n) and ``gripper_m`` (K,) one tick each, wait ``settle_s``, judge.

    ``record_every``: keep every body's pose each this many ticks (0: none).
    """
    import time

    q = np.asarray(q_rad, float)
    g = np.asarray(gripper_m, float)
    if q.ndim != 2 or q.shape[1] != len(ep.q_cmd) or g.shape != (len(q),):
        raise ValueError(f"q_rad must be (K, {len(ep.q_cmd)}) and gripper_m (K,), got {q.shape} and {g.shape}")
    if record_every < 0:
        raise ValueError(f"record_every must be ≥ 0 ticks, got {record_every}")
    frames: list[np.ndarray] = []
    times: list[float] = []
    qpos: list[np.ndarray] = []

    def keep() -> None:
        frames.append(np.concatenate([ep.data.xpos, ep.data.xquat], axis=1).copy())
        times.append(ep.time_s)
        qpos.append(ep.data.qpos.copy())

    t0 = time.perf_counter()
    if record_every:
        keep()
    for k, (qk, gk) in enumerate(zip(q, g), 1):
        ep.q_cmd = qk
        ep.grip_cmd = float(gk)
        ep.tick()
        if record_every and k % record_every == 0:
            keep()
    for k in range(1, max(1, int(round(settle_s / CONTROL_DT_S))) + 1):  # Episode.wait, recorded
        ep.tick()
        if record_every and k % record_every == 0:
            keep()
    if record_every and times[-1] != ep.time_s:
        keep()
    progress = ep.task.progress(ep) if hasattr(ep.task, "progress") else {}
    poses = np.stack(frames) if frames else None
    return ExecutionResult(
        ep.success(),
        progress,
        len(q),
        ep.time_s,
        time.perf_counter() - t0,
        poses,
        np.asarray(times) if frames else None,
        np.stack(qpos) if frames else None,
    )
