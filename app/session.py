"""One tab's state: its episode, what the camera sees, the last instruction, its detections,
its plan (proposal, lifting, motion) and the plan's playback in MuJoCo.

A :class:`Session` holds no viser objects, so its behaviour is tested without a browser;
the tab's panels (:mod:`app.panels`) call it and draw what it holds. Viser runs callbacks on
a thread pool, so every method takes the session's lock; MuJoCo rendering goes through the
studio's single GL thread.
"""

from __future__ import annotations

import dataclasses
import threading
from dataclasses import dataclass

import numpy as np

from app.config import StudioConfig
from app.gl_thread import GLThread
from app.planner_service import PlannerService
from sadiff_core.perception.boxes import Box
from sadiff_core.perception.detect import DetectionError, Detector, GroundingDetector, detection_points_base
from sadiff_core.lifting.lift import LiftedFlows, LiftSettings
from robot.camera import Observation
from sadiff_core.perception.observation_files import LoadedObservation, load_observation
from sadiff_core.plan import Plan
from sadiff_core.planner import PlannerConfig, PlanningError, Proposal
from scenes.render import RenderConfig
from scenes.registry import compound_task_names, get_task, task_names
from robot.names import VARIANTS
from scenes.task import Episode, TaskError

__all__ = ["Detection", "LowConfidenceError", "Playback", "Session", "Stage"]


class LowConfidenceError(PlanningError):
    """The instruction fits no known skill well enough to plan without the operator choosing one."""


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


@dataclass
class Stage:
    """One subtask of a decomposed instruction, as planned (and run) in sequence.

    Attributes:
        subtask: what the decomposer made of it.
        proposal, lifted, plan: its planning, on the observation the previous stage left
            (None where it was not reached or failed before).
        error: why it could not be planned or run ("" when it was).
        executed: whether its motion ran in MuJoCo.
        goal_met: the scene's own verdict on this stage's goal after it ran (None where the
            scene has no per-stage verdict, or it did not run).
        frames: (start, stop) of its frames in the sequence's playback.
        display_rgb: the camera's view at display size when the stage was planned.
    """

    subtask: object
    proposal: Proposal | None = None
    lifted: LiftedFlows | None = None
    plan: Plan | None = None
    error: str = ""
    executed: bool = False
    goal_met: bool | None = None
    frames: tuple[int, int] = (0, 0)
    display_rgb: np.ndarray | None = None


@dataclass(frozen=True)
class Detection:
    """One detected object with its 3D extent, as a robot would measure it.

    Attributes:
        box: the detector's box, pixels of the model-resolution observation.
        label: how the scene names the object ("red block").
        points_base: (N, 3) observed depth points inside the box and on the object's mask,
            base frame, metres.
        lo_m, hi_m: (3,) corners of the axis-aligned box around ``points_base`` (trimmed),
            base frame, metres; None when no depth point was observed.
    """

    box: Box
    label: str
    points_base: np.ndarray
    lo_m: np.ndarray | None
    hi_m: np.ndarray | None

    @property
    def centre_m(self) -> np.ndarray | None:
        return None if self.lo_m is None else (self.lo_m + self.hi_m) / 2.0


class Session:
    """Per-tab state of the studio.

    Args:
        config: studio settings (image sizes, detector).
        gl: the thread every MuJoCo renderer runs on.
        detector: the detector to use (default: the grounding detector with ``config.detector``).
    """

    def __init__(self, config: StudioConfig, gl: GLThread, detector: Detector | None = None,
                 planner: PlannerService | None = None) -> None:
        self.config = config
        self.gl = gl
        self.detector: Detector = detector or GroundingDetector(config.detector)
        self.planner = planner or PlannerService(config.checkpoint)
        self.decomposer = _decomposer(config)
        self.stages: list[Stage] = []
        """The subtasks of the last compound instruction (empty for a single-skill one)."""
        self.shown_stage: int | None = None
        """The stage whose plan is shown (None: a single-skill plan)."""
        self.proposal: Proposal | None = None
        self.lifted: LiftedFlows | None = None
        self.plan_config: PlannerConfig = PlannerConfig(return_intermediates=True)
        self.plan: Plan | None = None
        self.playback: Playback | None = None
        self.lock = threading.RLock()
        self.episode: Episode | None = None
        self.loaded: LoadedObservation | None = None
        """An observation of the operator's own (then there is no episode and nothing to run)."""
        self.observation: Observation | None = None
        self.display_rgb: np.ndarray | None = None
        """(display_px, display_px, 3) uint8 camera image at display resolution."""
        self.display_K: np.ndarray | None = None
        self.instruction: str = ""
        self.detections: list[Detection] = []
        self.error: str = ""
        """Text of the last failed action ('' after a success)."""

    # ------------------------------------------------------------ episode
    def load(self, task: str, seed: int, variant: str) -> Episode:
        """Build episode (task, seed, variant), render its camera and reset detections.

        Raises:
            TaskError: an unknown task or variant, or a bad seed (the message lists what is accepted).
        """
        known = task_names() + compound_task_names()
        if task not in known:
            raise TaskError(f"unknown task {task!r}; known tasks: {', '.join(known)}")
        if variant not in VARIANTS:
            raise TaskError(f"unknown variant {variant!r}; accepted: {', '.join(VARIANTS)}")
        if isinstance(seed, float) and seed.is_integer():
            seed = int(seed)
        if not isinstance(seed, (int, np.integer)) or not 0 <= seed <= self.config.max_seed:
            raise TaskError(f"seed must be an integer in 0…{self.config.max_seed}, got {seed!r}")
        with self.lock:
            ep = Episode(get_task(task), int(seed), variant)
            obs, rgb = self.gl.run(self._render, ep)
            self.episode = ep
            self.loaded = None
            self.observation = obs
            self.display_rgb = rgb
            self.display_K = ep.camera(self.config.display_px, self.config.display_px)[0]
            self.instruction = ep.instruction
            self.detections = []
            self.error = ""
            self._clear_plan()
            return ep

    def load_observation(self, rgb: bytes, depth: bytes, camera: bytes) -> LoadedObservation:
        """Open an RGB-D observation of one's own (the three files' bytes, see
        :mod:`sadiff_core.perception.observation_files`); it replaces the episode. Plans made on it can
        be tuned and exported but not run: there is no simulated scene behind it.

        Raises:
            ObservationError: what is wrong with which file (the current scene is kept).
        """
        with self.lock:
            loaded = load_observation(rgb, depth, camera, model_px=self.config.model_px,
                                      display_px=self.config.display_px)
            self.episode = None
            self.loaded = loaded
            self.observation = loaded.observation
            self.display_rgb = loaded.display_rgb
            self.display_K = loaded.display_K
            self.instruction = ""
            self.detections = []
            self.error = ""
            self._clear_plan()
            return loaded

    def export_observation(self) -> bytes:
        """The episode's camera view as an observation zip (rgb.png, depth.png, camera.json at
        display resolution, every visible object boxed from the segmentation render): a
        sample of the format to edit, or to open again as one's own."""
        from sadiff_core.perception.boxes import boxes_from_segmentation
        from sadiff_core.perception.depth_mask import DepthMaskConfig
        from sadiff_core.perception.detect import is_part_of
        from sadiff_core.perception.observation_files import encode_observation, observation_zip

        with self.lock:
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
            kinds = self.joint_kinds()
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

    @property
    def objects(self) -> list:
        """What instructions are grounded against: the episode's objects or the loaded observation's."""
        if self.episode is not None:
            return self.episode.layout.objects
        return list(self.loaded.objects) if self.loaded is not None else []

    def _require_scene(self, what: str) -> None:
        if self.observation is None or (self.episode is None and self.loaded is None):
            raise (DetectionError if what == "detect" else PlanningError)(
                "No scene is loaded yet: pick a task and seed, or open an observation of your own.")

    @property
    def view_rgb(self) -> np.ndarray | None:
        """The camera image the shown plan was made on (a stage's, or the scene's)."""
        if self.shown_stage is not None and self.stages[self.shown_stage].display_rgb is not None:
            return self.stages[self.shown_stage].display_rgb
        return self.display_rgb

    def _clear_plan(self) -> None:
        self.stages = []
        self.shown_stage = None
        self.proposal = None
        self.lifted = None
        self.plan = None
        self.playback = None

    def _render(self, ep: Episode) -> tuple[Observation, np.ndarray]:
        """On the GL thread: the model-resolution observation and the display image."""
        px, dpx = self.config.model_px, self.config.display_px
        with ep.renderer(RenderConfig(width_px=px, height_px=px)) as r:
            obs = r.observe(ep.data)
        with ep.renderer(RenderConfig(width_px=dpx, height_px=dpx)) as r:
            rgb = r.rgb(ep.data)
        return obs, rgb

    # ------------------------------------------------------------ detection
    def detect(self, instruction: str) -> list[Detection]:
        """Detect the objects ``instruction`` refers to in the current observation.

        On failure the detections are cleared, :attr:`error` holds the message and the
        :class:`DetectionError` propagates.
        """
        with self.lock:
            self._require_scene("detect")
            self.instruction = instruction
            try:
                boxes = self.detector.detect(self.observation, instruction, self.objects)
            except DetectionError as e:
                self.detections = []
                self.error = str(e)
                raise
            self.detections = [self._lift(b) for b in boxes]
            self.error = ""
            return list(self.detections)

    def detect_named(self, names: list[str]) -> list[Detection]:
        """Detections of the named objects (a decomposition's), boxed from the segmentation."""
        from sadiff_core.perception.boxes import boxes_from_segmentation

        with self.lock:
            self._require_scene("detect")
            boxes = boxes_from_segmentation(self.observation, [n for n in dict.fromkeys(names)
                                                               if n in self.observation.object_names])
            self.detections = [self._lift(b) for b in boxes.values()]
            self.error = ""
            return list(self.detections)

    # ------------------------------------------------------------ planning
    def plan_instruction(self, instruction: str, config: PlannerConfig | None = None,
                         skill: str | None = None, on_lifted=None) -> Plan:
        """Detect, sample flows, lift them and plan the motion for ``instruction``.

        Args:
            config: sampling, lifting and motion settings (default: the last used).
            skill: force this skill (None: the classifier's, refused below the studio's
                ``min_skill_prob``).
            on_lifted: called (no arguments, lock held) once the flows are lifted, before the
                motion is planned — a viewer draws them meanwhile.
        Raises:
            DetectionError: nothing the instruction names is in view.
            LowConfidenceError: no skill reaches ``min_skill_prob`` (the proposal is kept, so
                its probabilities can be shown).
            PlanningError: the flows cannot be lifted or planned.
        On failure :attr:`error` holds the message and the previous plan is gone.
        """
        with self.lock:
            self._require_scene("plan")
            cfg = config or self.plan_config
            self.instruction = instruction
            self._clear_plan()
            try:
                prop = self.planner.propose(self.observation, instruction, self.objects, config=cfg,
                                            skill=skill)
                self.detections = [self._lift(b) for b in prop.boxes]
                self.proposal = prop
                best = max(prop.skill_probs.values(), default=1.0)
                if skill is None and best < self.config.min_skill_prob:
                    ranked = sorted(prop.skill_probs.items(), key=lambda kv: -kv[1])
                    raise LowConfidenceError(
                        f"the instruction fits no known skill well (best: {ranked[0][0]} at {ranked[0][1]:.0%}, "
                        f"below {self.config.min_skill_prob:.0%}); rephrase it, or choose the skill yourself")
                self.plan_config = cfg
                self.lifted = self.planner.planner.lift(prop, cfg.lift)
                if on_lifted is not None:
                    on_lifted()
                self.plan = self._solve(None)
            except Exception as e:
                if not isinstance(e, LowConfidenceError):
                    self.proposal = None
                if isinstance(e, DetectionError):
                    self.detections = []
                elif getattr(e, "boxes", None):  # refused after grounding: show what was understood
                    self.detections = [self._lift(b) for b in e.boxes]
                self.error = str(e)
                raise
            self.error = ""
            return self.plan

    def relift(self, lift: LiftSettings) -> LiftedFlows:
        """Re-solve the lifting of the current flows with ``lift`` (no re-sampling); the motion
        is stale until :meth:`resolve_motion`. This is the live-tuning path: tens of ms."""
        with self.lock:
            if self.proposal is None:
                raise PlanningError("Nothing to re-solve yet: plan an instruction first.")
            self.lifted = self.planner.planner.lift(self.proposal, lift)
            self.plan_config = dataclasses.replace(self.plan_config, lift=lift)
            self.playback = None
            return self.lifted

    def resolve_motion(self, sample: int | None = None) -> Plan:
        """The motion (primitive + IK) of the current lifting; ``sample`` picks the flow sample
        to execute (None: the best-lifting one, falling back when it cannot be followed)."""
        with self.lock:
            if self.proposal is None or self.lifted is None:
                raise PlanningError("Nothing to plan yet: plan an instruction first.")
            self.plan = self._solve(sample)
            self.playback = None
            return self.plan

    def _arm(self, ep: Episode | None) -> tuple:
        """(robot, ik, q0, grip0, scene record) the motion starts from: the episode's commanded
        state, or for an observation of one's own its robot at home with the gripper open."""
        if ep is not None:
            return (ep.robot, ep.ik, ep.q_cmd.copy(), ep.grip_cmd,
                    {"task": ep.task.name, "seed": ep.seed, "variant": ep.variant})
        return self.loaded.arm_start()

    def _solve(self, sample: int | None) -> Plan:
        robot, ik, q0, grip0, scene = self._arm(self.episode)
        return self.planner.planner.solve(self.proposal, robot=robot, ik=ik, q0=q0, grip0=grip0, scene=scene,
                                          config=self.plan_config, lifted=self.lifted, sample=sample)

    def execute(self) -> Playback:
        """Run the plan in MuJoCo from the episode's state, recorded for playback.

        The episode is rebuilt from its seed, so a plan can be run again after tuning. After a
        compound instruction every executed stage's plan is replayed in order from the seed.
        Raises:
            PlanningError: no plan, or an infeasible one (its problems are the message).
        """
        with self.lock:
            plan, ep0 = self.plan, self.episode
            if plan is not None and ep0 is None:
                raise PlanningError("this plan was made on an observation of your own: there is no simulated "
                                    "scene to run it in; download it to run it on your robot")
            if plan is None or ep0 is None:
                raise PlanningError("Nothing to execute yet: plan an instruction first.")
            if not plan.feasible:
                raise PlanningError("the plan is not executable: " + "; ".join(plan.problems))
            plans = [st.plan for st in self.stages if st.executed] if self.stages else [plan]
            self.playback = self._run(Episode(ep0.task, ep0.seed, ep0.variant), plans)
            return self.playback

    def _run(self, ep: Episode, plans: list[Plan]) -> Playback:
        """Execute ``plans`` one after the other in ``ep``, recorded into one playback."""
        return self._playback(ep, [self._execute_one(ep, plan) for plan in plans])

    def _execute_one(self, ep: Episode, plan: Plan):
        from scenes.execute import execute

        return execute(ep, plan.q_rad, plan.gripper_per_tick(ep.robot.finger_open_m),
                       record_every=self.config.playback_every_ticks)

    def _playback(self, ep: Episode, results: list) -> Playback:
        """One playback of consecutive executions in ``ep``; the verdict is the last one's."""
        every = self.config.camera_every_frames
        frames = self.gl.run(self._render_frames, ep, np.concatenate([r.qpos for r in results])[::every])
        last = results[-1]
        return Playback(np.concatenate([r.body_poses for r in results]),
                        np.concatenate([r.frame_time_s for r in results]), bool(last.success), last.progress,
                        sum(r.wall_s for r in results), frames, every)

    # ------------------------------------------------------------ compound instructions
    def joint_kinds(self) -> dict[str, str]:
        """name → "slide" / "hinge" of every moving part of the scene."""
        if self.loaded is not None:
            return {o.name: o.joint for o in self.loaded.objects if o.joint}
        return self.episode.joint_kinds() if self.episode is not None else {}

    def decompose(self, instruction: str) -> list:
        """The subtasks of ``instruction`` in this scene (one for a single-skill instruction).

        Raises:
            DecompositionError, DetectionError: what cannot be read, and why.
        """
        from sadiff_core.language.decompose import SceneFacts

        with self.lock:
            self._require_scene("plan")
            facts = SceneFacts.from_observation(self.observation, self.joint_kinds(), self.config.box_trim_frac)
            return self.decomposer.decompose(instruction, self.objects, facts)

    def plan_sequence(self, instruction: str, subtasks: list, config: PlannerConfig | None = None,
                      on_stage=None) -> list[Stage]:
        """Plan and run ``subtasks`` in order, each on the state the previous one left.

        The episode is rebuilt from its seed; each stage is observed, planned (its objects
        boxed by name, its skill the decomposer's or the classifier's), and executed in
        MuJoCo, recorded into one playback. A stage that cannot be planned, or whose motion the
        arm cannot follow, ends the sequence there (its error says why). On an observation of
        one's own only the first stage is planned: the rest needs the state after it.

        Args:
            on_stage: called with the stage index (lock held) after each stage, for a viewer.
        Returns: the stages (also :attr:`stages`); the last planned one is :attr:`plan`.
        """
        with self.lock:
            self._require_scene("plan")
            cfg = config or self.plan_config
            self.instruction = instruction
            self._clear_plan()
            self.plan_config = cfg
            stages = [Stage(st) for st in subtasks]
            self.stages = stages
            ep0 = self.episode
            ep = Episode(ep0.task, ep0.seed, ep0.variant) if ep0 is not None else None
            results = []
            for k, stage in enumerate(stages):
                if ep is None and k > 0:
                    stage.error = "not planned: it needs the state the previous step leaves, and there is no simulated scene"
                    continue
                obs, stage.display_rgb = self.gl.run(self._render, ep) if ep is not None else (self.observation,
                                                                                                self.display_rgb)
                try:
                    self._plan_stage(stage, obs, cfg, ep)
                except Exception as e:
                    stage.error = str(e)
                if stage.plan is not None and stage.plan.feasible and ep is not None:
                    start = sum(len(r.body_poses) for r in results)
                    results.append(self._execute_one(ep, stage.plan))
                    stage.executed = True
                    stage.frames = (start, start + len(results[-1].body_poses))
                    goals = ep.task.stage_success(ep) if hasattr(ep.task, "stage_success") else None
                    stage.goal_met = bool(goals[k]) if goals is not None and k < len(goals) else None
                elif stage.plan is not None and not stage.plan.feasible:
                    stage.error = "the arm cannot follow it: " + "; ".join(stage.plan.problems)
                if on_stage is not None:
                    on_stage(k)
                if stage.error:
                    break
            done = [k for k, st in enumerate(stages) if st.plan is not None]
            if done:
                self.show_stage(done[-1])
            if results:
                self.playback = self._playback(ep, results)
            return stages

    def _plan_stage(self, stage: Stage, obs: Observation, cfg: PlannerConfig, ep: Episode | None) -> None:
        from sadiff_core.perception.boxes import boxes_from_segmentation

        st = stage.subtask
        names = [n for n in (st.target, st.reference) if n]
        found = boxes_from_segmentation(obs, [n for n in names if n in obs.object_names])
        missing = [n for n in names if n not in found]
        if missing:
            raise PlanningError(f"the {missing[0]} is not visible in the camera image at this step")
        boxes = [Box(n, found[n].xyxy_px, n) for n in names]
        planner = self.planner.planner
        prop = self.planner.propose(obs, st.instruction, self.objects, config=cfg, skill=st.skill, boxes=boxes)
        stage.proposal = prop
        stage.lifted = planner.lift(prop, cfg.lift)
        robot, ik, q0, grip0, scene = self._arm(ep)
        stage.plan = planner.solve(prop, robot=robot, ik=ik, q0=q0, grip0=grip0, scene=scene, config=cfg,
                                   lifted=stage.lifted)

    def show_stage(self, k: int) -> Stage:
        """Make stage ``k``'s proposal, lifting and plan the shown ones (the panels draw them)."""
        with self.lock:
            if not 0 <= k < len(self.stages):
                raise PlanningError(f"there is no step {k + 1}; this sequence has {len(self.stages)}")
            st = self.stages[k]
            if st.plan is None:
                raise PlanningError(f"step {k + 1} was not planned: {st.error}")
            self.proposal, self.lifted, self.plan = st.proposal, st.lifted, st.plan
            self.shown_stage = k
            self.detections = [self._lift(b, st.proposal.observation) for b in st.proposal.boxes]
            return st

    def load_plan(self, plan: Plan) -> Plan:
        """Open a saved plan: rebuild its episode from ``plan.scene`` and its proposal from the
        plan's own boxes and flows (so it can be re-tuned), and keep the plan as saved (so it
        executes exactly as recorded). A plan made on an observation of one's own opens on the
        observation shown, if it is that one (a planning worker's answer).

        Raises:
            TaskError: the plan's scene is not one of this suite's (it names what is accepted).
            PlanningError: the plan's target is not among its boxes.
        """
        from sadiff_core.planner import choose_target

        sc = plan.scene
        with self.lock:
            if not sc.get("task"):
                # Made on an observation of one's own: it opens on that observation if it is the
                # one shown (a planning worker's answer to this tab's request), never on another.
                if self.loaded is None or self.loaded.source != sc.get("observation"):
                    raise PlanningError("this plan was made on an observation of one's own, not on an episode of the "
                                        "suite; open that observation and plan its instruction again")
                robot = self.loaded.robot
            else:
                self.load(str(sc.get("task", "")), sc.get("seed", -1), str(sc.get("variant", "")))
                robot = self.episode.robot.name
            if robot != plan.robot:
                raise PlanningError(f"the plan is for the {plan.robot} but this scene has the {robot}")
            boxes = [Box(b["name"], tuple(float(v) for v in b["xyxy_px"]), b.get("phrase", ""), b.get("role", "")) for b in plan.boxes]
            target = next((b for b in boxes if b.name == plan.target), None)
            if target is None:
                raise PlanningError(f"the plan's target {plan.target!r} is not among its boxes "
                                    f"({', '.join(b.name for b in boxes) or 'none'})")
            _, reference = choose_target([target] + [b for b in boxes if b is not target], self.objects)
            obs = self.observation
            ref_pts = detection_points_base(obs, reference) if reference is not None else np.zeros((0, 3))
            self.instruction = plan.instruction
            self.detections = [self._lift(b) for b in boxes]
            self.proposal = Proposal(obs, plan.instruction, boxes, target, reference, plan.keypoints_px, plan.flows_px,
                                     dict(plan.skill_probs), plan.skill, None, detection_points_base(obs, target),
                                     ref_pts, {})
            self.plan_config = PlannerConfig(n_samples=len(plan.flows_px), return_intermediates=True,
                                             lift=LiftSettings(lam=plan.lam if plan.lam > 0 else 1.0,
                                                               use_prior=plan.use_prior and plan.lam > 0))
            self.lifted = self.planner.planner.lift(self.proposal, self.plan_config.lift)
            self.plan = plan
            self.error = ""
            return plan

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

    def _lift(self, box: Box, observation: Observation | None = None) -> Detection:
        obs = observation if observation is not None else self.observation
        assert obs is not None
        obj = next((o for o in self.objects if o.name == box.name), None)
        label = obj.phrase if obj is not None else box.name
        pts = detection_points_base(obs, box)
        if len(pts) == 0:
            return Detection(box, label, pts, None, None)
        q = self.config.box_trim_frac
        lo, hi = np.quantile(pts, [q, 1.0 - q], axis=0) if len(pts) >= 10 else (pts.min(0), pts.max(0))
        return Detection(box, label, pts, np.asarray(lo), np.asarray(hi))

    def describe(self) -> dict:
        """Plain-data summary of the state (for tests, logs and exports)."""
        with self.lock:
            ep = self.episode
            return {
                "episode": None if ep is None else {"task": ep.task.name, "seed": ep.seed, "variant": ep.variant,
                                                    "skill": ep.task.skill, "robot": ep.robot.name},
                "observation": None if self.loaded is None else {**self.loaded.source, "robot": self.loaded.robot,
                                                                 "objects": [o.name for o in self.loaded.objects]},
                "instruction": self.instruction,
                "detections": [
                    {**d.box.to_dict(), "label": d.label, "n_points": int(len(d.points_base)),
                     "centre_m": None if d.centre_m is None else [round(float(v), 4) for v in d.centre_m]}
                    for d in self.detections
                ],
                "error": self.error,
            }  # fmt: skip


def _decomposer(config: StudioConfig):
    """The rule-based decomposer, or the OpenAI-compatible one where the config names an endpoint."""
    from sadiff_core.language.decompose import RuleDecomposer

    if not config.decomposer_url:
        return RuleDecomposer(config.detector)
    from sadiff_core.language.decompose_llm import LLMDecomposer, LLMDecomposerConfig

    return LLMDecomposer(LLMDecomposerConfig(config.decomposer_url, config.decomposer_model))
