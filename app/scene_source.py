"""What a tab plans on: a seeded episode of the suite in MuJoCo, or an RGB-D observation of the
operator's own, with the camera's view of it.

The two kinds of scene answer the same questions (the observation, the objects an instruction
is grounded against, the moving parts, the arm's start), so everything downstream plans on
either without asking which. Only an episode can be run in MuJoCo or saved as an observation.

This module also holds the one check of a task and variant choice (:func:`check_episode_choice`):
the studio's config, the episode picker and :meth:`SceneSource.load_episode` all call it, so
they refuse the same choices with the same words.
"""

from __future__ import annotations

import threading

import numpy as np

from app.config import StudioConfig
from app.gl_thread import GLThread
from app.render_cache import RenderCache
from robot.camera import Observation
from robot.names import VARIANTS
from sadiff_core.perception.detect import DetectionError
from sadiff_core.perception.observation_files import LoadedObservation, load_observation
from sadiff_core.planner import PlanningError
from scenes.registry import compound_task_names, get_task, task_names
from scenes.render import RenderConfig
from scenes.task import Episode, TaskError

__all__ = ["SceneSource", "check_episode_choice", "episode_record", "episode_tasks"]


def episode_tasks() -> list[str]:
    """Every task a tab can open, in the picker's order: the skill suite's, then the
    long-horizon (compound) scenes."""
    return task_names() + compound_task_names()


def check_episode_choice(task: str, variant: str, seed=None, max_seed: int | None = None) -> int | None:
    """Refuse a task, variant (and seed) the studio cannot open, saying what it accepts.

    Args:
        seed: checked too when given (an integral float, as a number box sends it, counts as
            an integer), against 0…``max_seed``.
    Returns: the seed as an int (None when no seed was given).
    Raises:
        TaskError: an unknown task or variant, or a bad seed (a ``ValueError``).
    """
    known = episode_tasks()
    if task not in known:
        raise TaskError(f"unknown task {task!r}; known tasks: {', '.join(known)}")
    if variant not in VARIANTS:
        raise TaskError(f"unknown variant {variant!r}; accepted: {', '.join(VARIANTS)}")
    if seed is None:
        return None
    if isinstance(seed, float) and seed.is_integer():
        seed = int(seed)
    if not isinstance(seed, (int, np.integer)) or not 0 <= seed <= max_seed:
        raise TaskError(f"seed must be an integer in 0…{max_seed}, got {seed!r}")
    return int(seed)


def episode_record(ep: Episode) -> dict:
    """How a plan names the episode it was made in (``Plan.scene``; a planning worker rebuilds it
    from this)."""
    return {"task": ep.task.name, "seed": ep.seed, "variant": ep.variant}


class SceneSource:
    """The scene of one tab: an episode, or an observation of the operator's own (never both).

    Attributes (all guarded by the source's lock; they change together, so a reader of several
    takes :meth:`snapshot`):
        episode: the simulated episode (None for an observation of one's own, or before any).
        loaded: the operator's observation (None for an episode).
        observation: the model-resolution observation the pipeline sees (``model_px``).
        display_rgb: (display_px, display_px, 3) uint8 camera image at display resolution.
        display_K: (3, 3) intrinsics of ``display_rgb``, pixels.

    The lock is held only to read or write these attributes, never while building an episode,
    rendering or decoding files, so other parts never wait on it for long.

    Args:
        config: studio settings (image sizes, largest seed).
        gl: the thread every MuJoCo renderer runs on.
        render_cache: fresh episodes' views shared by the studio's tabs (None: every opening renders).
    """

    def __init__(self, config: StudioConfig, gl: GLThread, render_cache: RenderCache | None = None) -> None:
        self.config = config
        self.gl = gl
        self.render_cache = render_cache
        self._lock = threading.Lock()
        self.episode: Episode | None = None
        self.loaded: LoadedObservation | None = None
        self.observation: Observation | None = None
        self.display_rgb: np.ndarray | None = None
        self.display_K: np.ndarray | None = None
        self._frames = 0  # frames rendered (each observed frame draws its own detector errors)

    # ------------------------------------------------------------ opening a scene
    def load_episode(self, task: str, seed: int, variant: str) -> Episode:
        """Build episode (task, seed, variant) and render its camera; it replaces the scene.

        Raises:
            TaskError: an unknown task or variant, or a bad seed (the message lists what is accepted).
        """
        seed = check_episode_choice(task, variant, seed, self.config.max_seed)
        ep = Episode(get_task(task), seed, variant)
        obs, rgb = self.observe(ep, fresh=True)
        K = ep.camera(self.config.display_px, self.config.display_px)[0]
        with self._lock:
            self.episode, self.loaded = ep, None
            self.observation, self.display_rgb, self.display_K = obs, rgb, K
        return ep

    def load_observation(self, rgb: bytes, depth: bytes, camera: bytes) -> LoadedObservation:
        """Open an RGB-D observation of one's own (the three files' bytes, see
        :mod:`sadiff_core.perception.observation_files`); it replaces the episode.

        Raises:
            ObservationError: what is wrong with which file (the current scene is kept).
        """
        loaded = load_observation(rgb, depth, camera, model_px=self.config.model_px, display_px=self.config.display_px)
        with self._lock:
            self.episode, self.loaded = None, loaded
            self.observation, self.display_rgb, self.display_K = (
                loaded.observation,
                loaded.display_rgb,
                loaded.display_K,
            )
        return loaded

    def export_observation(self) -> bytes:
        """The episode's camera view as an observation zip (rgb.png, depth.png, camera.json at
        display resolution, every visible object boxed from the segmentation render): a
        sample of the format to edit, or to open again as one's own.

        Raises:
            PlanningError: the scene is an observation of one's own (there is nothing to render).
        """
        from sadiff_core.perception.boxes import boxes_from_segmentation
        from sadiff_core.perception.depth_mask import DepthMaskConfig
        from sadiff_core.perception.detect import is_part_of
        from sadiff_core.perception.observation_files import encode_observation, observation_zip

        ep = self.episode
        if ep is None:
            raise PlanningError("Only a simulated episode can be saved as an observation; this one came from files.")
        px = self.config.display_px

        def render():
            with ep.renderer(RenderConfig(width_px=px, height_px=px)) as r:
                return r.observe(ep.data)

        obs = self.gl.run(render)
        boxes = boxes_from_segmentation(obs)
        objs = ep.layout.objects
        kinds = ep.joint_kinds()
        entries = []
        for o in objs:
            if o.name not in boxes:
                continue
            e = {"name": o.name, "phrases": list(o.descriptors), "box_xyxy_px": list(boxes[o.name].xyxy_px)}
            if 2 * o.size_m[2] < DepthMaskConfig().min_height_m:  # nothing of it stands above the table
                e["flat"] = True
            owner = next((f for f in objs if is_part_of(o, f)), None)
            if owner is not None and owner.name in boxes and o.name in kinds:
                e["part_of"], e["joint"] = owner.name, kinds[o.name]
            entries.append(e)
        files = encode_observation(obs.rgb, obs.depth_m, obs.K, obs.T_base_cam, entries, robot=ep.robot.name)
        return observation_zip(files)

    # ------------------------------------------------------------ what the scene answers
    def snapshot(self) -> tuple:
        """(episode, loaded, observation, display_rgb, display_K) as one consistent set."""
        with self._lock:
            return self.episode, self.loaded, self.observation, self.display_rgb, self.display_K

    @property
    def objects(self) -> list:
        """What instructions are grounded against: the episode's objects or the loaded observation's."""
        with self._lock:
            ep, loaded = self.episode, self.loaded
        if ep is not None:
            return ep.layout.objects
        return list(loaded.objects) if loaded is not None else []

    def joint_kinds(self) -> dict[str, str]:
        """name → "slide" / "hinge" of every moving part of the scene."""
        with self._lock:
            ep, loaded = self.episode, self.loaded
        if loaded is not None:
            return {o.name: o.joint for o in loaded.objects if o.joint}
        return ep.joint_kinds() if ep is not None else {}

    def require(self, what: str) -> None:
        """Refuse to ``what`` ("detect" or "plan") before any scene is open.

        Raises:
            DetectionError (for "detect") or PlanningError: no scene yet.
        """
        with self._lock:
            missing = self.observation is None or (self.episode is None and self.loaded is None)
        if missing:
            raise (DetectionError if what == "detect" else PlanningError)(
                "No scene is loaded yet: pick a task and seed, or open an observation of your own."
            )

    def arm_start(self, ep: Episode | None) -> tuple:
        """(robot, ik, q0, grip0, scene record) a motion starts from: episode ``ep``'s commanded
        state, or (``ep`` None) the loaded observation's robot at home with the gripper open."""
        if ep is not None:
            return ep.robot, ep.ik, ep.q_cmd.copy(), ep.grip_cmd, episode_record(ep)
        return self.loaded.arm_start()

    def rebuilt_episode(self) -> Episode | None:
        """A fresh copy of the episode from its seed (None for an observation of one's own):
        runs and sequences start from the seed, not from a state an earlier run left."""
        ep = self.episode
        return Episode(ep.task, ep.seed, ep.variant) if ep is not None else None

    def observe(self, ep: Episode, fresh: bool = False) -> tuple[Observation, np.ndarray]:
        """The model-resolution observation of ``ep``'s state and its (display_px, display_px, 3)
        uint8 display image, rendered on the GL thread. ``fresh``: ``ep`` was just built from
        its seed, so its view may come from the render cache (read-only arrays)."""
        key = (ep.task.name, ep.seed, ep.variant, self.config.model_px, self.config.display_px)
        view = self.render_cache.get(key) if fresh and self.render_cache is not None else None
        if view is None:
            view = self.gl.run(self._render_exact, ep)
            if fresh and self.render_cache is not None:
                self.render_cache.put(key, *view)
        return self._perceived(ep, *view)

    def describe(self) -> dict:
        """Plain data: the episode's names, or the observation's source, robot and objects."""
        ep, loaded = self.snapshot()[:2]
        return {
            "episode": None if ep is None else {"task": ep.task.name, "seed": ep.seed, "variant": ep.variant,
                                                "skill": ep.task.skill, "robot": ep.robot.name},
            "observation": None if loaded is None else {**loaded.source, "robot": loaded.robot,
                                                        "objects": [o.name for o in loaded.objects]},
        }  # fmt: skip

    def _render_exact(self, ep: Episode) -> tuple[Observation, np.ndarray]:
        """On the GL thread: the model-resolution observation and the display image."""
        px, dpx = self.config.model_px, self.config.display_px
        with ep.renderer(RenderConfig(width_px=px, height_px=px)) as r:
            obs = r.observe(ep.data)
        with ep.renderer(RenderConfig(width_px=dpx, height_px=dpx)) as r:
            rgb = r.rgb(ep.data)
        return obs, rgb

    def _perceived(self, ep: Episode, obs: Observation, rgb: np.ndarray) -> tuple[Observation, np.ndarray]:
        """The exact view as the studio's perception sees it. With ``perception="observed"`` the
        observation's boxes and masks are a detector's (noisy boxes, masks from depth;
        :mod:`sadiff_core.eval.observed_perception`), drawn afresh for each frame from the
        episode's seed, task and the frame's number."""
        if self.config.perception == "observed":
            import zlib

            from sadiff_core.eval.observed_perception import observed_view

            with self._lock:
                self._frames += 1
                k = self._frames
            rng = np.random.default_rng([ep.seed, zlib.crc32(ep.task.name.encode()), k])
            obs = observed_view(obs, ep.layout.objects, rng)
        return obs, rgb
