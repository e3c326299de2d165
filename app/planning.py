"""The plan a tab shows and tunes: its proposal (detection, skill, flow samples), their lifting
to 3D, the motion, and the settings they were made with.

Planning is split where the operator re-enters it: a λ or prior change re-solves only the
lifting of the same flows (:meth:`Planning.relift`, tens of ms), a sample pick only the motion
(:meth:`Planning.resolve_motion`); a new instruction samples flows again. The same state is
filled by a compound instruction's shown step (:mod:`app.sequence`) and by an opened plan
record (:mod:`app.plan_files`).
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable

from app.config import StudioConfig
from app.limits import PlanRate
from app.perception import Perception
from app.plan_queue import TabClosedError
from app.planner_service import PlannerService
from app.scene_source import SceneSource, episode_record
from sadiff_core.lifting.lift import LiftedFlows, LiftSettings
from sadiff_core.perception.detect import DetectionError
from sadiff_core.plan import Plan
from sadiff_core.planner import PlannerConfig, PlanningError, Proposal

__all__ = ["LowConfidenceError", "Planning"]


class LowConfidenceError(PlanningError):
    """The instruction fits no known skill well enough to plan without the operator choosing one."""


class Planning:
    """The tab's shown plan.

    Attributes (guarded by the planning lock, held only while they are read or written, never
    while the planner samples, lifts or solves):
        proposal: the detection, skill and flow samples (None before a plan, or after a failed one).
        lifted: every sample's lifting to 3D.
        plan: the motion of the executed sample.
        plan_config: the sampling, lifting and motion settings last used (a re-plan reuses them).

    Args:
        config: studio settings (``min_skill_prob``).
        planner: the flow model shared by every tab.
        source: the scene planned on. perception: where the boxes planned on are shown.
        tab: the tab's key in the sampler's queue (None: queued as a caller of its own).
    """

    def __init__(
        self,
        config: StudioConfig,
        planner: PlannerService,
        source: SceneSource,
        perception: Perception,
        tab: int | None = None,
    ) -> None:
        self.config = config
        self.planner = planner
        self.source = source
        self.perception = perception
        self.tab = tab
        self.rate = PlanRate(config.max_plans_per_minute)
        self.on_wait: Callable[[int], None] | None = None
        """Told the plans ahead of this tab's while it waits for the sampler (the panels show it)."""
        self.closed = False
        self._lock = threading.Lock()
        self.proposal: Proposal | None = None
        self.lifted: LiftedFlows | None = None
        self.plan: Plan | None = None
        self.plan_config: PlannerConfig = PlannerConfig(return_intermediates=True)

    def close(self) -> None:
        """The tab closed: a plan waiting for the sampler leaves the queue, and no more start."""
        self.closed = True
        if self.tab is not None:
            self.planner.queue.leave(self.tab)

    # ------------------------------------------------------------ the shown plan
    def clear(self) -> None:
        """No plan shown (the settings stay for the next)."""
        self.show(None, None, None)

    def show(self, proposal: Proposal | None, lifted: LiftedFlows | None, plan: Plan | None) -> None:
        """Make these the shown plan (a step of a sequence, say)."""
        with self._lock:
            self.proposal, self.lifted, self.plan = proposal, lifted, plan

    def set_config(self, config: PlannerConfig) -> None:
        with self._lock:
            self.plan_config = config

    def adopt(self, proposal: Proposal, config: PlannerConfig, plan: Plan) -> Plan:
        """Make a finished plan the shown one: its proposal and settings, the lifting of its flows
        (so it can be re-tuned) and ``plan`` itself as it is (so it executes as recorded)."""
        with self._lock:
            self.proposal, self.plan_config = proposal, config
        lifted = self.planner.lift(proposal, config.lift)
        with self._lock:
            self.lifted, self.plan = lifted, plan
        return plan

    # ------------------------------------------------------------ planning
    def plan_instruction(
        self,
        instruction: str,
        config: PlannerConfig,
        skill: str | None = None,
        on_lifted: Callable[[], None] | None = None,
    ) -> Plan:
        """Detect, sample flows, lift them and plan the motion for ``instruction`` on the scene's
        observation (arguments as :meth:`app.session.Session.plan_instruction`).

        The detections follow what was understood: the proposal's boxes, the boxes a refusal
        names, or none when nothing was found. On failure the proposal is gone, except after a
        :class:`LowConfidenceError` (its probabilities are shown).
        """
        if self.closed:
            raise TabClosedError("the tab is closed")
        self.rate.take()
        try:
            prop = self.planner.propose(
                self.source.observation,
                instruction,
                self.source.objects,
                config=config,
                skill=skill,
                tab=self.tab,
                on_wait=self.on_wait,
            )
            self.perception.show(prop.boxes)
            with self._lock:
                self.proposal = prop
            best = max(prop.skill_probs.values(), default=1.0)
            if skill is None and best < self.config.min_skill_prob:
                ranked = sorted(prop.skill_probs.items(), key=lambda kv: -kv[1])
                raise LowConfidenceError(
                    f"the instruction fits no known skill well (best: {ranked[0][0]} at {ranked[0][1]:.0%}, "
                    f"below {self.config.min_skill_prob:.0%}); rephrase it, or choose the skill yourself"
                )
            self.set_config(config)
            lifted = self.planner.lift(prop, config.lift)
            with self._lock:
                self.lifted = lifted
            if on_lifted is not None:
                on_lifted()
            plan = self.solve(None)
            with self._lock:
                self.plan = plan
        except Exception as e:
            if not isinstance(e, LowConfidenceError):
                with self._lock:
                    self.proposal = None
            if isinstance(e, DetectionError):
                self.perception.clear()
            elif getattr(e, "boxes", None):  # refused after grounding: show what was understood
                self.perception.show(e.boxes)
            raise
        return plan

    def set_lift(self, lift: LiftSettings) -> None:
        """The lifting settings the next plan uses (a link restores its tuning so)."""
        with self._lock:
            self.plan_config = dataclasses.replace(self.plan_config, lift=lift)

    def relift(self, lift: LiftSettings) -> LiftedFlows:
        """Re-solve the lifting of the current flows with ``lift`` (no re-sampling); the motion
        is stale until :meth:`resolve_motion`.

        Raises:
            PlanningError: no plan yet.
        """
        with self._lock:
            prop = self.proposal
        if prop is None:
            raise PlanningError("Nothing to re-solve yet: plan an instruction first.")
        lifted = self.planner.lift(prop, lift)
        with self._lock:
            self.lifted = lifted
            self.plan_config = dataclasses.replace(self.plan_config, lift=lift)
        return lifted

    def resolve_motion(self, sample: int | None = None) -> Plan:
        """The motion (primitive + IK) of the current lifting; ``sample`` picks the flow sample
        to execute (None: the best-lifting one, falling back when it cannot be followed).

        Raises:
            PlanningError: no plan yet.
        """
        with self._lock:
            ready = self.proposal is not None and self.lifted is not None
        if not ready:
            raise PlanningError("Nothing to plan yet: plan an instruction first.")
        plan = self.solve(sample)
        with self._lock:
            self.plan = plan
        return plan

    def solve(self, sample: int | None) -> Plan:
        """The motion of the shown proposal's lifting from the scene's arm state (not kept)."""
        with self._lock:
            prop, lifted, cfg = self.proposal, self.lifted, self.plan_config
        robot, ik, q0, grip0, scene = self.source.arm_start(self.source.episode)
        return self.planner.solve(
            prop, robot=robot, ik=ik, q0=q0, grip0=grip0, scene=scene, config=cfg, lifted=lifted, sample=sample
        )

    def worker_request(self, instruction: str, config: PlannerConfig, skill: str | None = None):
        """The request that has a Zenoh planning worker plan ``instruction`` on this scene: the
        episode's record (the worker rebuilds it from its seed), or the observation of one's own
        as its files. ``config`` gives the sampling (samples, sampler and steps, seed).

        Returns: a :class:`sadiff_core.remote.planner_worker.PlanRequest`.
        Raises:
            PlanningError: no scene yet.
        """
        from sadiff_core.remote.planner_worker import PlanRequest

        ep, loaded = self.source.snapshot()[:2]
        settings = dict(
            n_samples=config.n_samples, steps=config.steps, sampler=config.sampler, seed=config.seed, skill=skill or ""
        )
        if ep is not None:
            return PlanRequest(instruction, scene=episode_record(ep), **settings)
        if loaded is not None:  # one's own observation travels with the request
            return PlanRequest(instruction, observation_zip=loaded.to_zip(), **settings)
        raise PlanningError("No scene is loaded yet: pick a task and seed, or open an observation of your own.")
