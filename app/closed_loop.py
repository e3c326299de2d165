"""The closed loop in the studio: run the shown plan, look again, re-plan where the goal is not seen met.

*Run until seen done* executes the tab's plan in a fresh copy of its episode, renders the
camera, and judges from the frames before and after alone (:func:`sadiff_core.outcome.observe_outcome`)
whether the goal is met (an opening over the whole loop: :func:`sadiff_core.outcome.judge_attempt`).
Where it is not, the instruction is planned again on the new frame (the same objects, skill and
settings, a new sampling seed; a partly opened hinged part continues its turn about the hinge
the frames showed), up to ``replans`` times; a re-plan that would move an opened part back is
not run (:func:`sadiff_core.outcome.undoes`). Every
attempt is recorded into one playback and listed with its observed verdict; the last one
becomes the tab's plan, its ``attempt`` field naming which attempt it is and what the
camera saw of the ones before, so a forwarded plan carries that too.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from app.execution import Execution
from app.planner_service import PlannerService
from app.planning import Planning
from app.replanning import Attempting, replan
from app.scene_source import SceneSource
from sadiff_core.lifting.lift import LiftedFlows
from sadiff_core.outcome import Outcome, judge_attempt, replan_skill
from sadiff_core.plan import Plan
from sadiff_core.planner import PlannerConfig, PlanningError, Proposal

__all__ = ["Attempt", "ClosedLoop", "MAX_REPLANS"]

MAX_REPLANS = 5
"""The most re-plans one run may ask for (AVDC's protocol allows up to 5)."""


@dataclass
class Attempt:
    """One plan of a closed loop, as run.

    Attributes:
        index: 1-based. plan, proposal, lifted: its planning (None where the re-plan failed).
        outcome: the camera's verdict after it ran (None where it did not run).
        error: why it was not planned or not run ("" when it ran). frames: (start, stop) of its
            frames in the loop's playback. planning_s: its planning time (0 for the first, the
            tab's own plan). task_success: the task's physical predicate after it (the
            simulator's word, shown beside the camera's, never used to decide).
    """

    index: int
    plan: Plan | None = None
    proposal: Proposal | None = None
    lifted: LiftedFlows | None = None
    outcome: Outcome | None = None
    error: str = ""
    frames: tuple[int, int] = (0, 0)
    planning_s: float = 0.0
    task_success: bool | None = None

    @property
    def met(self) -> bool:
        return self.outcome is not None and self.outcome.met

    def summary(self) -> dict:
        """Plain data: {attempt, plan_id, met, reason, planning_s, task_success}."""
        return {
            "attempt": self.index,
            "plan_id": self.plan.id if self.plan is not None else "",
            "met": self.met,
            "reason": self.outcome.reason if self.outcome is not None else self.error,
            "planning_s": round(self.planning_s, 3),
            "task_success": self.task_success,
        }


class ClosedLoop:
    """The tab's last closed-loop run.

    Attributes:
        attempts: its attempts, in order (empty before a run, or once the plan changed).
            Guarded by the loop's lock, held only while it is read or written.

    Args:
        planner: the flow model. source: the scene. planning: where the last attempt's plan
            goes. execution: runs the attempts and keeps their playback.
    """

    def __init__(self, planner: PlannerService, source: SceneSource, planning: Planning, execution: Execution) -> None:
        self.planner = planner
        self.source = source
        self.planning = planning
        self.execution = execution
        self._lock = threading.Lock()
        self.attempts: list[Attempt] = []

    def clear(self) -> None:
        with self._lock:
            self.attempts = []

    def run(
        self, plan: Plan, proposal: Proposal, lifted: LiftedFlows, config: PlannerConfig, replans: int
    ) -> list[Attempt]:
        """Run ``plan`` (made from ``proposal`` with ``config``) and re-plan up to ``replans`` times.

        Raises:
            PlanningError: ``replans`` outside 0…:data:`MAX_REPLANS`, no simulated scene, or an
                infeasible first plan (its problems are the message).
        """
        if not 0 <= replans <= MAX_REPLANS:
            raise PlanningError(f"re-plans must lie in 0…{MAX_REPLANS}, got {replans}")
        ep = self.source.rebuilt_episode()
        if ep is None:
            raise PlanningError(
                "this plan was made on an observation of your own: there is no simulated scene to "
                "observe after it runs; the closed loop needs one"
            )
        if not plan.feasible:
            raise PlanningError("the plan is not executable: " + "; ".join(plan.problems))
        names = [b.name for b in proposal.boxes]  # the target first, then the reference
        attempts = [Attempt(1, plan, proposal, lifted)]
        start = before = proposal.observation
        results = []
        skill = plan.skill  # the re-plans' skill: the first plan's, or the other opening kind (replan_skill)
        for k in range(1 + replans):
            att = attempts[-1]
            first_frame = sum(len(r.body_poses) for r in results)
            results.append(self.execution.execute_one(ep, att.plan))
            att.frames = (first_frame, first_frame + len(results[-1].body_poses))
            att.task_success = bool(results[-1].success)
            after, _ = self.source.observe(ep)
            att.outcome = judge_attempt(start, before, after, plan, att.plan)
            if att.outcome.met or not att.outcome.judged or k == replans:
                break
            skill = replan_skill([a.plan for a in attempts], att.outcome, skill_given=proposal.skill_given) or skill
            nxt = Attempt(k + 2)
            attempts.append(nxt)
            previous = [{"plan_id": a.plan.id, "met": a.met, "reason": a.outcome.reason} for a in attempts[:-1]]
            t = time.perf_counter()
            try:
                r = replan(
                    self.planner,
                    self.source,
                    ep,
                    start,
                    after,
                    plan,
                    att.outcome,
                    config,
                    plan.instruction,
                    skill,
                    names,
                    Attempting(nxt.index, 1 + replans, previous),
                )
            except Exception as e:  # the new frame does not allow a plan: the last outcome stands
                nxt.error = f"not re-planned: {e}"
                break
            finally:
                nxt.planning_s = time.perf_counter() - t
            nxt.proposal, nxt.lifted, nxt.plan = r.proposal, r.lifted, r.plan
            if r.refused:
                nxt.error = f"not run: {r.refused}"
                break
            before = after
        self.execution.keep(self.execution.record(ep, results))
        shown = [a for a in attempts if a.plan is not None and a.outcome is not None][-1]
        self.planning.show(shown.proposal, shown.lifted, shown.plan)
        with self._lock:
            self.attempts = attempts
        return attempts
