"""Planning on the frame a motion left: a sequence's next step, a closed loop's re-plan.

:func:`plan_named` plans an instruction on a new frame with its objects boxed by name;
:func:`replan` is a closed loop's next attempt on it (the studio's *Run until seen done*,
:mod:`app.closed_loop`, and a sequence's steps re-planned per step, :mod:`app.sequence`): a new
sampling seed, a partly opened hinged part's turn continued, the plan marked with its attempt,
and refused where it cannot run or would undo what was opened.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from app.planner_service import PlannerService
from app.scene_source import SceneSource
from robot.camera import Observation
from sadiff_core.lifting.lift import LiftedFlows
from sadiff_core.outcome import REPLAN_SEED_STRIDE, Outcome, replan_actions, undoes
from sadiff_core.perception.detect import DetectionError
from sadiff_core.perception.remembered import name_boxes_remembering
from sadiff_core.plan import Plan
from sadiff_core.planner import PlannerConfig, PlanningError, Proposal
from scenes.task import Episode

__all__ = ["Attempting", "Replan", "plan_named", "replan"]


def plan_named(
    planner: PlannerService,
    source: SceneSource,
    obs: Observation,
    instruction: str,
    skill: str | None,
    names: list[str],
    cfg: PlannerConfig,
    ep: Episode | None,
    earlier: Observation | None = None,
) -> tuple[Proposal, LiftedFlows, Plan]:
    """Plan ``instruction`` on ``obs`` with its objects boxed by name from the frame's
    segmentation (``names``: target first, then the reference) and ``skill`` given (None: the
    classifier's), the arm starting where ``ep`` stands. A step of a sequence, or a closed
    loop's re-plan, on the frame the previous motion left; a reference it hides (a goal marker
    under the pushed book) is remembered from ``earlier`` (:mod:`sadiff_core.perception.remembered`).

    Raises:
        PlanningError: a named object is not visible in ``obs``; what the planner raises.
    """
    try:
        boxes = name_boxes_remembering(obs, earlier, names)
    except DetectionError as e:
        raise PlanningError(str(e)) from None
    prop = planner.propose(obs, instruction, source.objects, config=cfg, skill=skill, boxes=boxes, earlier=earlier)
    lifted = planner.lift(prop, cfg.lift)
    robot, ik, q0, grip0, scene = source.arm_start(ep)
    plan = planner.solve(prop, robot=robot, ik=ik, q0=q0, grip0=grip0, scene=scene, config=cfg, lifted=lifted)
    return prop, lifted, plan


@dataclass(frozen=True)
class Attempting:
    """Which attempt a re-plan is: ``index`` (1-based) of at most ``max``, after the ``previous``
    attempts' verdicts [{attempt, plan_id, met, reason}] (what :attr:`Plan.attempt` records)."""

    index: int
    max: int
    previous: list


@dataclass
class Replan:
    """A closed loop's next plan. refused: why it is not to run ("" when it may)."""

    proposal: Proposal
    lifted: LiftedFlows
    plan: Plan
    refused: str = ""


def replan(
    planner: PlannerService,
    source: SceneSource,
    ep: Episode,
    start: Observation,
    after: Observation,
    first: Plan,
    outcome: Outcome,
    config: PlannerConfig,
    instruction: str,
    skill: str | None,
    names: list[str],
    attempting: Attempting,
) -> Replan:
    """Plan attempt ``attempting.index`` on ``after``, the frame the last attempt left.

    ``start`` is the frame the loop's first plan ``first`` was made from and ``outcome`` the
    loop's verdict so far (:func:`sadiff_core.outcome.judge_attempt`); ``config`` the first
    plan's settings, sampled again with the seed + :data:`~sadiff_core.outcome.REPLAN_SEED_STRIDE`
    × (index − 1) and, for a partly opened hinged part, its turn continued.

    Raises:
        PlanningError: what :func:`plan_named` raises (the new frame does not allow a plan).
    """
    cfg = dataclasses.replace(
        config,
        seed=config.seed + REPLAN_SEED_STRIDE * (attempting.index - 1),
        actions=replan_actions(start, after, first, outcome, config.actions),
    )
    prop, lifted, plan = plan_named(planner, source, after, instruction, skill, names, cfg, ep, earlier=start)
    plan.attempt = {"index": attempting.index, "max": attempting.max, "previous": attempting.previous}
    refused = ""
    if not plan.feasible:
        refused = "the arm cannot follow it: " + "; ".join(plan.problems)
    elif undoes(outcome, plan):
        refused = "the new plan would move the opened part back"
    return Replan(prop, lifted, plan, refused)
