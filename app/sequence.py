"""A compound instruction ("open the drawer, then put the block in it") as a sequence of
single-skill steps, each planned on the state the one before left and run in MuJoCo.

The flow model plans one skill on one observation, so a compound instruction is decomposed
(:mod:`sadiff_core.language.decompose`) and its steps planned in turn: the episode is rebuilt
from its seed, and before each step the camera is rendered again. This module also decides
whether an instruction is compound at all (:meth:`Sequence.subtasks`), which the panels ask
before they plan or detect.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from app.config import StudioConfig
from app.execution import Execution
from app.perception import Perception
from app.planner_service import PlannerService
from app.planning import Planning
from app.replanning import Attempting, plan_named, replan
from app.scene_source import SceneSource
from robot.camera import Observation
from sadiff_core.lifting.lift import LiftedFlows
from sadiff_core.outcome import judge_attempt
from sadiff_core.perception.detect import DetectionError
from sadiff_core.plan import Plan
from sadiff_core.planner import PlannerConfig, PlanningError, Proposal
from scenes.task import Episode

__all__ = ["Sequence", "Stage", "make_decomposer", "step_object_names"]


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
        attempts: with re-plans, what the camera saw after each plan of this step:
            [{attempt, plan_id, met, reason}] (the last is ``plan``'s).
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
    attempts: list[dict] = field(default_factory=list)


def make_decomposer(config: StudioConfig):
    """The rule-based decomposer, or the OpenAI-compatible one where the config names an endpoint."""
    from sadiff_core.language.decompose import RuleDecomposer

    if not config.decomposer_url:
        return RuleDecomposer(config.detector)
    from sadiff_core.language.decompose_llm import LLMDecomposer, LLMDecomposerConfig

    return LLMDecomposer(LLMDecomposerConfig(config.decomposer_url, config.decomposer_model))


def step_object_names(subtasks: list) -> list[str]:
    """The objects the steps name (targets and references, in order; repeats kept)."""
    return [n for st in subtasks for n in (st.target, st.reference) if n]


class Sequence:
    """The tab's compound instruction: its stages and the one shown.

    Attributes (guarded by the sequence lock, held only while they are read or written, never
    while a stage is planned or run):
        stages: the subtasks of the last compound instruction (empty for a single-skill one).
            A stage's own fields are written only by the thread planning the sequence, before
            :meth:`plan_sequence` returns (its ``on_stage`` callback reads them on that thread).
        shown_stage: the stage whose plan is shown (None: a single-skill plan).

    Args:
        config: studio settings (decomposer, detector, box trim).
        planner: the flow model. source: the scene. perception: where a shown stage's boxes go.
        planning: where a shown stage's plan goes. execution: runs the stages.
    """

    def __init__(
        self,
        config: StudioConfig,
        planner: PlannerService,
        source: SceneSource,
        perception: Perception,
        planning: Planning,
        execution: Execution,
    ) -> None:
        self.config = config
        self.planner = planner
        self.source = source
        self.perception = perception
        self.planning = planning
        self.execution = execution
        self.decomposer = make_decomposer(config)
        self._lock = threading.Lock()
        self.stages: list[Stage] = []
        self.shown_stage: int | None = None

    def clear(self) -> None:
        with self._lock:
            self.stages, self.shown_stage = [], None

    # ------------------------------------------------------------ reading the instruction
    def decompose(self, instruction: str) -> list:
        """The subtasks of ``instruction`` in this scene (one for a single-skill instruction).

        Raises:
            DecompositionError, DetectionError: what cannot be read, and why.
            PlanningError: no scene yet.
        """
        from sadiff_core.language.decompose import SceneFacts

        self.source.require("plan")
        facts = SceneFacts.from_observation(
            self.source.observation, self.source.joint_kinds(), self.config.box_trim_frac
        )
        return self.decomposer.decompose(instruction, self.source.objects, facts)

    def subtasks(self, instruction: str) -> list | None:
        """The decomposition of ``instruction`` when it is a sequence: two or more subtasks, or one
        the detector alone cannot ground ("open the lower drawer" among two drawers). None: plan
        it as one instruction (which reports its own errors, so a decomposition's are not raised)."""
        from sadiff_core.perception.detect import ground

        try:
            subtasks = self.decompose(instruction)
        except Exception:
            return None
        if len(subtasks) >= 2:
            return subtasks
        try:
            ground(instruction, self.source.objects, self.config.detector)
        except DetectionError:
            return subtasks
        return None

    # ------------------------------------------------------------ planning and running the steps
    def plan_sequence(
        self,
        subtasks: list,
        config: PlannerConfig,
        on_stage: Callable[[int], None] | None = None,
        replans: int = 0,
    ) -> list[Stage]:
        """Plan and run ``subtasks`` in order, each on the state the previous one left (the
        scene's plan cleared and ``config`` set by the caller; see
        :meth:`app.session.Session.plan_sequence`). The last planned stage is shown and the run's
        recording kept as the execution's playback.

        ``replans`` > 0 closes the loop on each step: where the camera does not see its goal met
        after it ran (:func:`sadiff_core.outcome.judge_attempt`), the step is planned again on
        the new frame, up to ``replans`` times, before the next step starts."""
        stages = [Stage(st) for st in subtasks]
        with self._lock:
            self.stages = stages
        ep = self.source.rebuilt_episode()
        results = []
        for k, stage in enumerate(stages):
            if ep is None and k > 0:
                stage.error = (
                    "not planned: it needs the state the previous step leaves, and there is no simulated scene"
                )
                continue
            obs, stage.display_rgb = (
                self.source.observe(ep) if ep is not None else (self.source.observation, self.source.display_rgb)
            )
            try:
                self._plan_stage(stage, obs, config, ep)
            except Exception as e:
                stage.error = str(e)
            if stage.plan is not None and stage.plan.feasible and ep is not None:
                start = sum(len(r.body_poses) for r in results)
                results.append(self.execution.execute_one(ep, stage.plan))
                stage.executed = True
                if replans:
                    results += self._close_loop(stage, obs, config, ep, replans)
                stage.frames = (start, sum(len(r.body_poses) for r in results))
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
            self.execution.keep(self.execution.record(ep, results))
        return stages

    def _close_loop(self, stage: Stage, start: Observation, config: PlannerConfig, ep: Episode, replans: int) -> list:
        """Observe after ``stage`` ran from ``start``; re-plan and run it while its goal is not
        seen met, up to ``replans`` times. Returns the re-plans' executions (the first's is the
        caller's); ``stage.plan`` becomes the last one run."""
        first, before, results = stage.plan, start, []
        st = stage.subtask
        names = [n for n in (st.target, st.reference) if n]
        for k in range(replans + 1):
            after, _ = self.source.observe(ep)
            outcome = judge_attempt(start, before, after, first, stage.plan)
            stage.attempts.append(
                {"attempt": k + 1, "plan_id": stage.plan.id, "met": outcome.met, "reason": outcome.reason}
            )
            if outcome.met or not outcome.judged or k == replans:
                break
            try:
                nxt = replan(
                    self.planner,
                    self.source,
                    ep,
                    start,
                    after,
                    first,
                    outcome,
                    config,
                    st.instruction,
                    st.skill,
                    names,
                    Attempting(k + 2, replans + 1, list(stage.attempts)),
                )
            except Exception:  # the new frame does not allow a plan: the last outcome stands
                break
            if nxt.refused:
                break
            stage.proposal, stage.lifted, stage.plan = nxt.proposal, nxt.lifted, nxt.plan
            results.append(self.execution.execute_one(ep, nxt.plan))
            before = after
        return results

    def _plan_stage(self, stage: Stage, obs: Observation, cfg: PlannerConfig, ep: Episode | None) -> None:
        """Plan ``stage`` on ``obs``: its objects boxed by name, its skill the decomposer's (or the classifier's)."""
        st = stage.subtask
        names = [n for n in (st.target, st.reference) if n]
        stage.proposal, stage.lifted, stage.plan = plan_named(
            self.planner, self.source, obs, st.instruction, st.skill, names, cfg, ep
        )

    # ------------------------------------------------------------ showing a step
    def show_stage(self, k: int) -> Stage:
        """Make stage ``k``'s proposal, lifting, plan and boxes the shown ones (the panels draw them).

        Raises:
            PlanningError: there is no stage ``k``, or it was not planned (its error says why).
        """
        with self._lock:
            stages = self.stages
        if not 0 <= k < len(stages):
            raise PlanningError(f"there is no step {k + 1}; this sequence has {len(stages)}")
        st = stages[k]
        if st.plan is None:
            raise PlanningError(f"step {k + 1} was not planned: {st.error}")
        self.planning.show(st.proposal, st.lifted, st.plan)
        with self._lock:
            self.shown_stage = k
        self.perception.show(st.proposal.boxes, st.proposal.observation)
        return st

    def shown_rgb(self) -> np.ndarray | None:
        """The camera image the shown stage was planned on (None: no stage shown, or no image)."""
        with self._lock:
            k, stages = self.shown_stage, self.stages
        return stages[k].display_rgb if k is not None else None

    def plans_to_run(self, plan: Plan | None) -> list[Plan]:
        """What *Run in MuJoCo* replays: after a compound instruction every executed stage's plan
        in order (the later ones were planned on the earlier ones' outcome), else ``plan``."""
        with self._lock:
            stages = self.stages
        return [st.plan for st in stages if st.executed] if stages else [plan]
