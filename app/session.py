"""One tab's state: its scene, what its instruction names, its plan, a compound instruction's
steps and the plan's playback in MuJoCo — composed from one part per concept.

A :class:`Session` holds no viser objects, so its behaviour is tested without a browser; the
tab's panels (:mod:`app.panels`) call it and draw what it holds. It is a thin facade over:

====================  ===========================  ==============================================
part                  module                       state it guards with its own lock
====================  ===========================  ==============================================
``source``            :mod:`app.scene_source`      episode or loaded observation, camera images
``perception``        :mod:`app.perception`        instruction, detections
``planning``          :mod:`app.planning`          proposal, lifting, plan, planner settings
``sequence``          :mod:`app.sequence`          a compound instruction's stages, shown stage
``execution``         :mod:`app.execution`         the MuJoCo playback
``plan_files``        :mod:`app.plan_files`        none (opens a plan record into the others)
====================  ===========================  ==============================================

Locking: viser runs callbacks on a thread pool. A part's lock is held only while that part's
own attributes are read or written, never while it calls another part, the planner or the GL
thread, so parts never wait on one another. An action of the tab spans parts (a new plan
clears the sequence and the playback; a plan file reloads the scene), so every public method
of the session also takes :attr:`Session.lock` (re-entrant) for its whole duration: one action
at a time, and callbacks such as ``on_lifted`` run inside it. MuJoCo rendering goes through the
studio's single GL thread; flow sampling through the planner service's lock.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np

from app.closed_loop import Attempt, ClosedLoop
from app.config import StudioConfig
from app.execution import Execution, Playback
from app.gl_thread import GLThread
from app.perception import Detection, Perception
from app.plan_files import PlanFiles
from app.planner_service import PlannerService
from app.planning import LowConfidenceError, Planning
from app.render_cache import RenderCache
from app.scene_source import SceneSource
from app.sequence import Sequence, Stage, step_object_names
from robot.camera import Observation
from sadiff_core.lifting.lift import LiftedFlows, LiftSettings
from sadiff_core.perception.detect import DetectionError, Detector, GroundingDetector
from sadiff_core.perception.observation_files import LoadedObservation
from sadiff_core.plan import Plan
from sadiff_core.planner import PlannerConfig, PlanningError, Proposal
from scenes.task import Episode

__all__ = ["Attempt", "Detection", "LowConfidenceError", "Playback", "Session", "Stage"]


class Session:
    """Per-tab state of the studio.

    Args:
        config: studio settings (image sizes, detector).
        gl: the thread every MuJoCo renderer runs on.
        detector: the detector to use (default: the grounding detector with ``config.detector``).
        planner: the flow model (default: loaded from ``config.checkpoint``; the studio shares one).
        render_cache: fresh episodes' views, shared by the studio's tabs (None: each renders its own).
        tab: the tab's key in the sampler's queue (the studio numbers its tabs; None: a session
            of its own, queued per plan).
    """

    def __init__(
        self,
        config: StudioConfig,
        gl: GLThread,
        detector: Detector | None = None,
        planner: PlannerService | None = None,
        render_cache: RenderCache | None = None,
        tab: int | None = None,
    ) -> None:
        self.config = config
        self.gl = gl
        self.detector: Detector = detector or GroundingDetector(config.detector)
        self.planner = planner or PlannerService(config.checkpoint)
        self.lock = threading.RLock()
        """One action of the tab at a time (see the module docstring); guards :attr:`error`."""
        self.source = SceneSource(config, gl, render_cache)
        self.perception = Perception(config, self.source, self.detector)
        self.planning = Planning(config, self.planner, self.source, self.perception, tab)
        self.execution = Execution(config, gl)
        self.sequence = Sequence(config, self.planner, self.source, self.perception, self.planning, self.execution)
        self.plan_files = PlanFiles(self.source, self.perception, self.planning)
        self.closed_loop = ClosedLoop(self.planner, self.source, self.planning, self.execution)
        self.error: str = ""
        """Text of the last failed action ('' after a success)."""

    # ------------------------------------------------------------ what the parts hold
    @property
    def episode(self) -> Episode | None:
        return self.source.episode

    @property
    def loaded(self) -> LoadedObservation | None:
        """An observation of the operator's own (then there is no episode and nothing to run)."""
        return self.source.loaded

    @property
    def observation(self) -> Observation | None:
        return self.source.observation

    @property
    def display_rgb(self) -> np.ndarray | None:
        """(display_px, display_px, 3) uint8 camera image at display resolution."""
        return self.source.display_rgb

    @property
    def display_K(self) -> np.ndarray | None:
        return self.source.display_K

    @property
    def objects(self) -> list:
        """What instructions are grounded against: the episode's objects or the loaded observation's."""
        return self.source.objects

    @property
    def instruction(self) -> str:
        return self.perception.instruction

    @property
    def detections(self) -> list[Detection]:
        return self.perception.detections

    @property
    def proposal(self) -> Proposal | None:
        return self.planning.proposal

    @property
    def lifted(self) -> LiftedFlows | None:
        return self.planning.lifted

    @property
    def plan(self) -> Plan | None:
        return self.planning.plan

    @property
    def plan_config(self) -> PlannerConfig:
        return self.planning.plan_config

    @property
    def playback(self) -> Playback | None:
        return self.execution.playback

    @property
    def stages(self) -> list[Stage]:
        """The subtasks of the last compound instruction (empty for a single-skill one)."""
        return self.sequence.stages

    @property
    def shown_stage(self) -> int | None:
        """The stage whose plan is shown (None: a single-skill plan)."""
        return self.sequence.shown_stage

    @property
    def decomposer(self):
        return self.sequence.decomposer

    @property
    def view_rgb(self) -> np.ndarray | None:
        """The camera image the shown plan was made on (a stage's, or the scene's)."""
        rgb = self.sequence.shown_rgb()
        return rgb if rgb is not None else self.source.display_rgb

    # ------------------------------------------------------------ scene
    def close(self) -> None:
        """The tab closed: its plan waiting for the sampler leaves the queue; no more start."""
        self.planning.close()

    def load(self, task: str, seed: int, variant: str) -> Episode:
        """Build episode (task, seed, variant), render its camera and reset detections and plan.

        Raises:
            TaskError: an unknown task or variant, or a bad seed (the message lists what is accepted).
        """
        with self.lock:
            ep = self.source.load_episode(task, seed, variant)
            self.perception.reset(ep.instruction)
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
            loaded = self.source.load_observation(rgb, depth, camera)
            self.perception.reset("")
            self.error = ""
            self._clear_plan()
            return loaded

    def export_observation(self) -> bytes:
        """The episode as an observation zip (:meth:`SceneSource.export_observation`)."""
        with self.lock:
            return self.source.export_observation()

    def joint_kinds(self) -> dict[str, str]:
        """name → "slide" / "hinge" of every moving part of the scene."""
        return self.source.joint_kinds()

    def _clear_plan(self) -> None:
        self.sequence.clear()
        self.planning.clear()
        self._clear_run()

    def _clear_run(self) -> None:
        """The shown plan changed: its playback and closed-loop attempts no longer match it."""
        self.execution.clear()
        self.closed_loop.clear()

    # ------------------------------------------------------------ detection
    def detect(self, instruction: str) -> list[Detection]:
        """Detect the objects ``instruction`` refers to in the current observation.

        On failure the detections are cleared, :attr:`error` holds the message and the
        :class:`DetectionError` propagates.
        """
        with self.lock:
            self.source.require("detect")
            try:
                dets = self.perception.detect(instruction)
            except DetectionError as e:
                self.error = str(e)
                raise
            self.error = ""
            return dets

    def detect_named(self, names: list[str]) -> list[Detection]:
        """Detections of the named objects (a decomposition's), boxed from the segmentation."""
        with self.lock:
            dets = self.perception.detect_named(names)
            self.error = ""
            return dets

    def detect_steps(self, instruction: str) -> tuple[list[Detection], list | None]:
        """What the Detect button shows: the detections of ``instruction`` and, for a compound
        one, its subtasks (None for a single instruction). A compound instruction the detector
        cannot ground at once is detected by the objects its steps name.

        Raises:
            DetectionError: nothing the instruction names is in view, and it is not compound
                (:attr:`error` holds the message).
        """
        with self.lock:
            try:
                dets = self.detect(instruction)
            except DetectionError:
                subtasks = self.sequence.subtasks(instruction)
                if subtasks is None:
                    raise
                return self.detect_named(step_object_names(subtasks)), subtasks
            return dets, self.sequence.subtasks(instruction)

    # ------------------------------------------------------------ planning
    def plan_instruction(
        self,
        instruction: str,
        config: PlannerConfig | None = None,
        skill: str | None = None,
        on_lifted: Callable[[], None] | None = None,
    ) -> Plan:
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
            self.source.require("plan")
            cfg = config or self.planning.plan_config
            self.perception.set_instruction(instruction)
            self._clear_plan()
            try:
                plan = self.planning.plan_instruction(instruction, cfg, skill=skill, on_lifted=on_lifted)
            except Exception as e:
                self.error = str(e)
                raise
            self.error = ""
            return plan

    def set_lift(self, lift: LiftSettings) -> None:
        """Lift the next plan with ``lift`` (:meth:`Planning.set_lift`)."""
        with self.lock:
            self.planning.set_lift(lift)

    def relift(self, lift: LiftSettings) -> LiftedFlows:
        """Re-solve the lifting of the current flows with ``lift`` (no re-sampling); the motion
        is stale until :meth:`resolve_motion`. This is the live-tuning path: tens of ms."""
        with self.lock:
            lifted = self.planning.relift(lift)
            self._clear_run()
            return lifted

    def resolve_motion(self, sample: int | None = None) -> Plan:
        """The motion (primitive + IK) of the current lifting; ``sample`` picks the flow sample
        to execute (None: the best-lifting one, falling back when it cannot be followed)."""
        with self.lock:
            plan = self.planning.resolve_motion(sample)
            self._clear_run()
            return plan

    def worker_request(self, instruction: str, config: PlannerConfig, skill: str | None = None):
        """The request that has a Zenoh planning worker plan ``instruction`` on this tab's scene
        (:meth:`Planning.worker_request`)."""
        with self.lock:
            return self.planning.worker_request(instruction, config, skill)

    # ------------------------------------------------------------ playback
    def execute(self) -> Playback:
        """Run the plan in MuJoCo from the episode's state, recorded for playback.

        The episode is rebuilt from its seed, so a plan can be run again after tuning. After a
        compound instruction every executed stage's plan is replayed in order from the seed.
        Raises:
            PlanningError: no plan, or an infeasible one (its problems are the message).
        """
        with self.lock:
            plan = self.planning.plan
            self.closed_loop.clear()
            return self.execution.execute(plan, self.source.episode, self.sequence.plans_to_run(plan))

    def run_closed_loop(self, replans: int = 3) -> list[Attempt]:
        """Run the plan, observe, and re-plan from the camera until the goal is seen met, at most
        ``replans`` times (:mod:`app.closed_loop`); the attempts are recorded into one playback
        and the last one becomes the tab's plan.

        Raises:
            PlanningError: no plan, a compound instruction's steps, an observation of one's own
                (nothing to observe after the run), an infeasible plan, or ``replans`` out of range.
        """
        with self.lock:
            plan, proposal, lifted = self.planning.plan, self.planning.proposal, self.planning.lifted
            if plan is None or proposal is None or lifted is None:
                raise PlanningError("Nothing to execute yet: plan an instruction first.")
            if self.sequence.stages:
                raise PlanningError(
                    "the closed loop re-plans a single-skill instruction; this one ran as a sequence of steps "
                    "(each step's goal is checked as it runs)"
                )
            return self.closed_loop.run(plan, proposal, lifted, self.planning.plan_config, replans)

    @property
    def attempts(self) -> list[Attempt]:
        """The last closed-loop run's attempts (empty if the shown plan has not run in one)."""
        return self.closed_loop.attempts

    # ------------------------------------------------------------ compound instructions
    def decompose(self, instruction: str) -> list:
        """The subtasks of ``instruction`` in this scene (one for a single-skill instruction).

        Raises:
            DecompositionError, DetectionError: what cannot be read, and why.
        """
        with self.lock:
            return self.sequence.decompose(instruction)

    def subtasks(self, instruction: str) -> list | None:
        """The subtasks of ``instruction`` when it is to be planned as a sequence, else None
        (:meth:`Sequence.subtasks`)."""
        with self.lock:
            return self.sequence.subtasks(instruction)

    def plan_sequence(
        self,
        instruction: str,
        subtasks: list,
        config: PlannerConfig | None = None,
        on_stage: Callable[[int], None] | None = None,
        replans: int = 0,
    ) -> list[Stage]:
        """Plan and run ``subtasks`` in order, each on the state the previous one left.

        The episode is rebuilt from its seed; each stage is observed, planned (its objects
        boxed by name, its skill the decomposer's or the classifier's), and executed in
        MuJoCo, recorded into one playback. A stage that cannot be planned, or whose motion the
        arm cannot follow, ends the sequence there (its error says why). On an observation of
        one's own only the first stage is planned: the rest needs the state after it.

        Args:
            on_stage: called with the stage index (lock held) after each stage, for a viewer.
            replans: re-plan a step whose goal the camera does not see met, up to this many
                times, before the next step (0: each step runs once).
        Returns: the stages (also :attr:`stages`); the last planned one is :attr:`plan`.
        """
        with self.lock:
            self.source.require("plan")
            cfg = config or self.planning.plan_config
            self.perception.set_instruction(instruction)
            self._clear_plan()
            self.planning.set_config(cfg)
            return self.sequence.plan_sequence(subtasks, cfg, on_stage, replans)

    def show_stage(self, k: int) -> Stage:
        """Make stage ``k``'s proposal, lifting and plan the shown ones (the panels draw them)."""
        with self.lock:
            return self.sequence.show_stage(k)

    # ------------------------------------------------------------ plan files
    def load_plan(self, plan: Plan) -> Plan:
        """Open a saved plan: rebuild its episode from ``plan.scene`` and its proposal from the
        plan's own boxes and flows (so it can be re-tuned), and keep the plan as saved (so it
        executes exactly as recorded). A plan made on an observation of one's own opens on the
        observation shown, if it is that one (a planning worker's answer).

        Raises:
            TaskError: the plan's scene is not one of this suite's (it names what is accepted).
            PlanningError: the plan's target is not among its boxes.
        """
        with self.lock:
            self.plan_files.open(plan, self.load)
            self.error = ""
            return plan

    def describe(self) -> dict:
        """Plain-data summary of the state (for tests, logs and exports)."""
        with self.lock:
            return {**self.source.describe(), **self.perception.describe(), "error": self.error}
