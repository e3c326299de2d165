"""A Meta-World episode in a tab: opened, planned and run exactly as the benchmark runs it
(:mod:`sadiff_core.eval.metaworld_rollout`), with a recording of the Sawyer for the viewer.

The episode lives in a Meta-World worker process of the tab's own
(:class:`~scenes.metaworld.client.MetaWorldEnv`, in ``.venv-mw``), started when the tab first
opens one and closed with the tab. The flow model is the Meta-World checkpoint, shared by every
tab through a :class:`~app.planner_service.PlannerService` of its own.

The plan shown is the plan the benchmark's episode makes: the same first frame, the same
perception noise (:func:`~sadiff_core.eval.metaworld_rollout.episode_rng`) and the planner's
fixed sampling seed. A run is :func:`~sadiff_core.eval.metaworld_rollout.run_episode` itself,
from a fresh reset of the seed, so what the studio shows is what ``sadiff-metaworld eval``
counts.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, replace

import numpy as np

from app.config import StudioConfig
from app.planner_service import PlannerService
from sadiff_core.eval.metaworld_rollout import (
    MW_PERCEPTIONS,
    MetaWorldPlan,
    MetaWorldRolloutConfig,
    episode_rng,
    plan_from_frame,
    run_episode,
)
from sadiff_core.planner import PlanningError
from scenes.metaworld.client import Frame, MetaWorldEnv
from scenes.metaworld.protocol import CAMERAS, TASKS
from scenes.metaworld.tasks import task_spec

__all__ = ["MetaWorldScene", "MetaWorldRun", "MetaWorldSession", "MAX_REPLANS", "check_metaworld_choice"]

MAX_REPLANS = 10
"""Most replans a run may ask for (AVDC's protocol uses 0 and 5)."""


def check_metaworld_choice(task: str, camera: str, seed, perception: str, max_seed: int) -> int:
    """Refuse a Meta-World episode the studio cannot open, saying what it accepts.

    Returns: the seed as an int (an integral float, as a number box sends it, counts).
    Raises:
        ValueError: an unknown task, camera or perception, or a bad seed.
    """
    if task not in TASKS:
        raise ValueError(f"unknown Meta-World task {task!r}; the protocol's: {', '.join(TASKS)}")
    if camera not in CAMERAS:
        raise ValueError(f"unknown camera {camera!r}; the protocol's: {', '.join(CAMERAS)}")
    if perception not in MW_PERCEPTIONS:
        raise ValueError(f"unknown perception {perception!r}; accepted: {', '.join(MW_PERCEPTIONS)}")
    if isinstance(seed, float) and seed.is_integer():
        seed = int(seed)
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or not 0 <= seed <= max_seed:
        raise ValueError(f"seed must be an integer in 0…{max_seed}, got {seed!r}")
    return int(seed)


@dataclass(frozen=True)
class MetaWorldScene:
    """An opened Meta-World episode at its first frame.

    Attributes:
        task, seed, camera, perception: what was opened (perception: one of ``MW_PERCEPTIONS``).
        instruction: the task's instruction (the protocol names the objects, as AVDC's masks do).
        frame: the first frame at the model's size (world frame = the observation's base frame).
        display_rgb: (D, D, 3) uint8 the camera's view at the studio's display size.
        display_K: (3, 3) intrinsics of ``display_rgb``, pixels.
    """

    task: str
    seed: int
    camera: str
    perception: str
    instruction: str
    frame: Frame
    display_rgb: np.ndarray
    display_K: np.ndarray


@dataclass(frozen=True)
class MetaWorldRun:
    """One protocol episode run from the seed, recorded.

    Attributes:
        frames_rgb: (F, D, D, 3) uint8 the camera's view every ``frame_every`` steps, at each
            plan and at the end. frame_steps: (F,) the episode step of each frame.
        plan_steps: the step at which each plan (the first, then the replans) began.
        hand_world_m: (K + 1, 3) the hand after every step (the first row: at reset).
        plans: every plan executed. record: the benchmark's record of the episode
            (:func:`~sadiff_core.eval.metaworld_rollout.run_episode`; :attr:`success`,
            :attr:`steps` and :attr:`error` read it). wall_s: seconds the run took.
    """

    frames_rgb: np.ndarray
    frame_steps: np.ndarray
    plan_steps: list[int]
    hand_world_m: np.ndarray
    plans: list[MetaWorldPlan]
    record: dict
    wall_s: float

    @property
    def success(self) -> bool:
        """``info["success"]`` at any step."""
        return bool(self.record["success"])

    @property
    def steps(self) -> int:
        """Environment steps taken."""
        return int(self.record["steps"])

    @property
    def error(self) -> str:
        """Why the run stopped early ("" if it did not)."""
        return self.record["error"]


class MetaWorldSession:
    """A tab's Meta-World episode, its plan and its last run.

    Attributes (guarded by the session's lock, held for a whole action):
        scene: the opened episode (None before one). plan: the first frame's plan (None before
        planning). run: the last run (None before one, or once the episode changed).

    Args:
        config: studio settings (display size, largest seed, frame rate of the recording).
        planner: the Meta-World flow model, shared by every tab.
        rollout: the protocol's settings (default the benchmark's).
    """

    def __init__(
        self, config: StudioConfig, planner: PlannerService, rollout: MetaWorldRolloutConfig | None = None
    ) -> None:
        self.config = config
        self.planner = planner
        self.rollout = rollout or MetaWorldRolloutConfig()
        self.lock = threading.RLock()
        self.scene: MetaWorldScene | None = None
        self.plan: MetaWorldPlan | None = None
        self.run: MetaWorldRun | None = None
        self._env: MetaWorldEnv | None = None

    def _environment(self) -> MetaWorldEnv:
        """The tab's worker, started on first use.

        Raises:
            MetaWorldUnavailable: no Meta-World environment (the message says how to create it).
        """
        if self._env is None:
            self._env = MetaWorldEnv()
        return self._env

    def _cfg(self, perception: str, replans: int = 0) -> MetaWorldRolloutConfig:
        return replace(self.rollout, perception=perception, replans=replans)

    # ------------------------------------------------------------ actions
    def open(self, task: str, camera: str, seed, perception: str = "ground-truth") -> MetaWorldScene:
        """Reset episode (task, seed) seen from ``camera``; it replaces the tab's Meta-World
        episode (its plan and run are dropped).

        Raises:
            ValueError: a bad choice (the message lists what is accepted; nothing changes).
            MetaWorldError: the worker could not start or refused.
        """
        seed = check_metaworld_choice(task, camera, seed, perception, self.config.max_seed)
        with self.lock:
            env = self._environment()
            px, dpx = self.rollout.size_px, self.config.display_px
            frame = env.reset(task, seed, camera, px, px)
            rgb = env.rgb(dpx, dpx)
            K = frame.observation.K.copy()
            K[:2] *= dpx / px
            self.scene = MetaWorldScene(task, seed, camera, perception, task_spec(task).instruction, frame, rgb, K)
            self.plan = self.run = None
            return self.scene

    def plan_first_frame(self) -> MetaWorldPlan:
        """The first frame's plan: boxes, skill, flow samples, lifting and hand subgoals.

        Raises:
            PlanningError: no episode is open, the target was not detected, or the planner refused.
            FileNotFoundError: no Meta-World checkpoint (the message says where it was looked for).
        """
        with self.lock:
            scene = self._require()
            cfg = self._cfg(scene.perception)
            self.plan = plan_from_frame(self.planner, scene.frame, scene.task, cfg, episode_rng(scene.seed, cfg))
            return self.plan

    def execute(self, replans: int = 0) -> MetaWorldRun:
        """Run the protocol's episode from its seed with up to ``replans`` replans, recording
        the camera's view (``config.metaworld_frame_every`` steps apart, and at every plan).

        Raises:
            PlanningError: no episode is open. ValueError: ``replans`` outside 0…MAX_REPLANS.
            MetaWorldError: the worker died (a planning failure mid-run ends the run instead:
            its ``error`` says why, as the benchmark counts it).
        """
        if isinstance(replans, float) and replans.is_integer():
            replans = int(replans)
        if not isinstance(replans, (int, np.integer)) or not 0 <= replans <= MAX_REPLANS:
            raise ValueError(f"replans must be an integer in 0…{MAX_REPLANS}, got {replans!r}")
        with self.lock:
            scene = self._require()
            env = self._environment()
            dpx, every = self.config.display_px, self.config.metaworld_frame_every
            frames, frame_steps, plan_steps, plans = [], [], [], []
            hand = [scene.frame.hand_world_m]
            steps = [0]

            def grab(step: int) -> None:
                if not frame_steps or frame_steps[-1] != step:
                    frames.append(env.rgb(dpx, dpx))
                    frame_steps.append(step)

            def on_plan(plan: MetaWorldPlan) -> None:
                plans.append(plan)
                plan_steps.append(steps[0])
                grab(steps[0])

            def on_step(reply: dict) -> None:
                steps[0] = int(reply["steps"])
                hand.append(np.asarray(reply["hand_world_m"], float))
                if steps[0] % every == 0 or reply["success"]:
                    grab(steps[0])

            t0 = time.perf_counter()
            rec = run_episode(
                env,
                self.planner,
                scene.task,
                scene.seed,
                scene.camera,
                self._cfg(scene.perception, int(replans)),
                on_plan=on_plan,
                on_step=on_step,
            )
            grab(steps[0])
            self.run = MetaWorldRun(
                np.stack(frames),
                np.asarray(frame_steps, int),
                plan_steps,
                np.asarray(hand, float),
                plans,
                rec,
                time.perf_counter() - t0,
            )
            return self.run

    def close(self) -> None:
        """Stop the tab's worker (the tab closed)."""
        with self.lock:
            if self._env is not None:
                self._env.close()
                self._env = None

    def _require(self) -> MetaWorldScene:
        if self.scene is None:
            raise PlanningError("No Meta-World episode is open yet: pick a task, camera and seed and press Open.")
        return self.scene
