"""Plans run in MuJoCo and recorded for the viewer: every body's pose per frame, the camera's
view, and the task's physical verdict.

A run starts from a fresh copy of the episode (its seed), so a plan can be tuned and run again;
consecutive plans (a compound instruction's steps) run in one episode into one recording. The
3D view replays the recorded body poses and the camera images are sent once and toggled, so the
browser never waits on the simulator while it plays.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from app.config import StudioConfig
from app.gl_thread import GLThread
from sadiff_core.plan import Plan
from sadiff_core.planner import PlanningError
from scenes.render import RenderConfig
from scenes.task import Episode

__all__ = ["Execution", "Playback"]


@dataclass(frozen=True)
class Playback:
    """A plan executed in MuJoCo, for the viewer.

    Attributes:
        body_poses: (F, nbody, 7) every body's position (m) and quaternion (w, x, y, z), base frame.
        frame_time_s: (F,) simulated time of each frame.
        success: the task's predicate at the end. progress: the task's progress measures.
        wall_s: seconds the simulation took.
        camera_rgb: (C, H, W, 3) uint8 the camera's view of every ``camera_every``-th frame
            (display size). camera_every: playback frames per camera frame.
    """

    body_poses: np.ndarray
    frame_time_s: np.ndarray
    success: bool
    progress: dict
    wall_s: float
    camera_rgb: np.ndarray | None = None
    camera_every: int = 1


class Execution:
    """Runs a tab's plans in MuJoCo and keeps the last recording.

    Attributes:
        playback: the last run's recording (None before a run, or once the plan it ran changed).
            Guarded by the execution lock, held only while it is read or written, never while
            the simulator or the renderer runs.

    Args:
        config: studio settings (recording rate, camera frames, display size).
        gl: the thread every MuJoCo renderer runs on.
    """

    def __init__(self, config: StudioConfig, gl: GLThread) -> None:
        self.config = config
        self.gl = gl
        self._lock = threading.Lock()
        self.playback: Playback | None = None

    def clear(self) -> None:
        """The shown plan changed: its recording no longer matches it."""
        self.keep(None)

    def keep(self, playback: Playback | None) -> Playback | None:
        with self._lock:
            self.playback = playback
        return playback

    def execute(self, plan: Plan | None, episode: Episode | None, plans: list[Plan]) -> Playback:
        """Run ``plans`` (the shown ``plan``, or a sequence's executed steps) from a fresh copy of
        ``episode``, recorded as :attr:`playback`.

        Raises:
            PlanningError: no plan, no simulated scene, or an infeasible plan (its problems are the message).
        """
        if plan is not None and episode is None:
            raise PlanningError(
                "this plan was made on an observation of your own: there is no simulated "
                "scene to run it in; download it to run it on your robot"
            )
        if plan is None or episode is None:
            raise PlanningError("Nothing to execute yet: plan an instruction first.")
        if not plan.feasible:
            raise PlanningError("the plan is not executable: " + "; ".join(plan.problems))
        return self.keep(self.run(Episode(episode.task, episode.seed, episode.variant), plans))

    def run(self, ep: Episode, plans: list[Plan]) -> Playback:
        """Execute ``plans`` one after the other in ``ep``, recorded into one playback (not kept)."""
        return self.record(ep, [self.execute_one(ep, plan) for plan in plans])

    def execute_one(self, ep: Episode, plan: Plan):
        """Run ``plan`` in ``ep`` from its current state; returns the simulator's result."""
        from scenes.execute import execute

        return execute(
            ep, plan.q_rad, plan.gripper_per_tick(ep.robot.finger_open_m), record_every=self.config.playback_every_ticks
        )

    def record(self, ep: Episode, results: list) -> Playback:
        """One playback of consecutive executions in ``ep`` (not kept); the verdict is the last one's."""
        every = self.config.camera_every_frames
        frames = self.gl.run(self._render_frames, ep, np.concatenate([r.qpos for r in results])[::every])
        last = results[-1]
        return Playback(
            np.concatenate([r.body_poses for r in results]),
            np.concatenate([r.frame_time_s for r in results]),
            bool(last.success),
            last.progress,
            sum(r.wall_s for r in results),
            frames,
            every,
        )

    def _render_frames(self, ep: Episode, qpos: np.ndarray) -> np.ndarray:
        """On the GL thread: the display-size camera image at each of ``qpos`` (F, nq); the
        episode's state is restored afterwards."""
        import mujoco

        m, d = ep.model, ep.data
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        saved = np.empty(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, saved, spec)
        px = self.config.display_px
        out = np.empty((len(qpos), px, px, 3), np.uint8)
        try:
            with ep.renderer(RenderConfig(width_px=px, height_px=px)) as r:
                for k, q in enumerate(qpos):
                    d.qpos[:] = q
                    mujoco.mj_forward(m, d)
                    out[k] = r.rgb(d)
        finally:
            mujoco.mj_setState(m, d, saved, spec)
            mujoco.mj_forward(m, d)
        return out
