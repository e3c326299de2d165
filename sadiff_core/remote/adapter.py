"""What an executor drives: an arm behind one small interface, headless MuJoCo by default.

An adapter for real hardware implements :class:`ExecutorAdapter` — the arm's current joints,
and the execution of a checked plan's joint trajectory tick by tick with progress reports
and a stop request — and is passed to :class:`~sadiff_core.remote.executor.Executor`. The
executor has already run the safety gate; the adapter only moves.

:class:`MujocoAdapter` rebuilds the plan's simulated scene (task, seed, variant) and replays
the trajectory in MuJoCo, judging the result by the task's physical predicate.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

import numpy as np

from sadiff_core.plan import Plan

__all__ = ["ExecutorAdapter", "MujocoAdapter", "AdapterError", "Interrupted"]


class AdapterError(RuntimeError):
    """The adapter cannot execute this plan (said before anything moved)."""


class Interrupted(RuntimeError):
    """Execution stopped on request before the trajectory ended."""


class ExecutorAdapter(Protocol):
    """The arm an executor drives."""

    robot: str
    """Robot name (``robot.robots.ROBOTS``); plans for another are rejected by the gate."""

    def current_q(self, plan: Plan | None = None) -> np.ndarray | None:
        """(n,) the arm's joints now, where ``plan`` would start from (None: unknown, not checked)."""

    def execute(self, plan: Plan, progress: Callable[[float], None], should_stop: Callable[[], bool]) -> dict:
        """Run ``plan``; call ``progress(fraction)`` now and then; raise :class:`Interrupted` when
        ``should_stop()`` turns true. Returns the result: ``success`` (bool or None when no
        verdict exists), ``progress`` (task measures), ``final_q_rad`` (list)."""


class MujocoAdapter:
    """Executes plans of simulated scenes in headless MuJoCo (each in a fresh episode).

    Args:
        robot: the arm. progress_every: ticks between progress reports.
        realtime: sleep so that simulated time runs no faster than wall time (a stand-in for a
            real arm's pace; off by default, the simulation runs as fast as it can).
    """

    def __init__(self, robot: str, progress_every: int = 50, realtime: bool = False) -> None:
        from robot.robots import robot_config

        self.robot = robot_config(robot).name
        self.progress_every = max(1, int(progress_every))
        self.realtime = realtime

    def _episode(self, plan: Plan):
        from scenes.registry import make_episode

        scene = plan.scene
        if not scene.get("task"):
            raise AdapterError(
                "the MuJoCo adapter replays plans of simulated scenes; this plan's scene has no task "
                "(it was planned on an observation of a real scene)"
            )
        try:
            ep = make_episode(scene["task"], int(scene["seed"]), scene.get("variant", "train"))
        except Exception as e:
            raise AdapterError(f"cannot build the plan's scene {scene}: {e}") from None
        if ep.robot.name != self.robot:
            raise AdapterError(
                f"the plan's scene {scene} has the {ep.robot.name}; this executor drives the {self.robot}"
            )
        return ep

    def current_q(self, plan: Plan | None = None) -> np.ndarray | None:
        if plan is None or not plan.scene.get("task"):
            return None
        try:
            return self._episode(plan).q_cmd.copy()
        except AdapterError:
            return None

    def execute(self, plan: Plan, progress: Callable[[float], None], should_stop: Callable[[], bool]) -> dict:
        from robot.commander import CONTROL_DT_S

        ep = self._episode(plan)
        grip = plan.gripper_per_tick(ep.robot.finger_open_m)
        K = len(plan.q_rad)
        t0 = time.perf_counter()
        for k in range(K):
            if should_stop():
                raise Interrupted(f"stopped at tick {k} of {K}")
            ep.q_cmd = plan.q_rad[k]
            ep.grip_cmd = float(grip[k])
            ep.tick()
            if (k + 1) % self.progress_every == 0:
                progress((k + 1) / K)
            if self.realtime:
                time.sleep(max(0.0, (k + 1) * CONTROL_DT_S - (time.perf_counter() - t0)))
        ep.wait(0.5)
        measures = ep.task.progress(ep) if hasattr(ep.task, "progress") else {}
        progress(1.0)
        return {
            "success": bool(ep.success()),
            "progress": {k: float(v) for k, v in measures.items()},
            "final_q_rad": [float(v) for v in ep.q_arm()],
            "ticks": K,
            "sim_time_s": float(ep.time_s),
        }
