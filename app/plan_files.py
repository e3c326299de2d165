"""Opening a finished plan record: a downloaded plan file, a benchmark's, or a Zenoh planning
worker's answer.

A plan record carries its scene, boxes and flows, so the tab rebuilds the episode from
``plan.scene`` and the proposal from the plan's own boxes and flows: the plan can be re-tuned
like one made here, and until then it is kept exactly as saved (so it executes as recorded).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from app.perception import Perception
from app.planning import Planning
from app.scene_source import SceneSource
from sadiff_core.lifting.lift import LiftSettings
from sadiff_core.perception.boxes import Box
from sadiff_core.perception.detect import detection_points_base
from sadiff_core.plan import Plan
from sadiff_core.planner import PlannerConfig, PlanningError, Proposal
from scenes.task import Episode

__all__ = ["PlanFiles", "plan_boxes", "plan_config"]


def plan_boxes(plan: Plan) -> list[Box]:
    """The boxes the plan was grounded on (pixels of its model-resolution observation)."""
    return [
        Box(b["name"], tuple(float(v) for v in b["xyxy_px"]), b.get("phrase", ""), b.get("role", ""))
        for b in plan.boxes
    ]


def plan_config(plan: Plan) -> PlannerConfig:
    """Settings that re-lift the plan's flows as it was lifted (λ, prior on/off; its sample count)."""
    return PlannerConfig(
        n_samples=len(plan.flows_px),
        return_intermediates=True,
        lift=LiftSettings(lam=plan.lam if plan.lam > 0 else 1.0, use_prior=plan.use_prior and plan.lam > 0),
    )


class PlanFiles:
    """Opens plan records into a tab.

    It has no state of its own (so no lock): it writes the scene, the detections and the shown
    plan through those parts, each under its own lock.

    Args:
        source: the tab's scene. perception: its detections. planning: its shown plan.
    """

    def __init__(self, source: SceneSource, perception: Perception, planning: Planning) -> None:
        self.source = source
        self.perception = perception
        self.planning = planning

    def open(self, plan: Plan, load_episode: Callable[[str, int, str], Episode]) -> Plan:
        """Open ``plan``: its episode rebuilt with ``load_episode(task, seed, variant)`` (which
        resets the tab for it), its proposal from its own boxes and flows. A plan made on an
        observation of one's own opens on the observation shown, if it is that one (a planning
        worker's answer to this tab's request), never on another.

        Raises:
            TaskError: the plan's scene is not one of this suite's (it names what is accepted).
            PlanningError: another observation, another robot, or the plan's target is not among its boxes.
        """
        from sadiff_core.planner import choose_target

        sc = plan.scene
        if not sc.get("task"):
            loaded = self.source.loaded
            if loaded is None or loaded.source != sc.get("observation"):
                raise PlanningError(
                    "this plan was made on an observation of one's own, not on an episode of the "
                    "suite; open that observation and plan its instruction again"
                )
            robot = loaded.robot
        else:
            robot = load_episode(str(sc.get("task", "")), sc.get("seed", -1), str(sc.get("variant", ""))).robot.name
        if robot != plan.robot:
            raise PlanningError(f"the plan is for the {plan.robot} but this scene has the {robot}")
        boxes = plan_boxes(plan)
        target = next((b for b in boxes if b.name == plan.target), None)
        if target is None:
            raise PlanningError(
                f"the plan's target {plan.target!r} is not among its boxes "
                f"({', '.join(b.name for b in boxes) or 'none'})"
            )
        _, reference = choose_target([target] + [b for b in boxes if b is not target], self.source.objects)
        obs = self.source.observation
        ref_pts = detection_points_base(obs, reference) if reference is not None else np.zeros((0, 3))
        self.perception.set_instruction(plan.instruction)
        self.perception.show(boxes)
        proposal = Proposal(
            obs,
            plan.instruction,
            boxes,
            target,
            reference,
            plan.keypoints_px,
            plan.flows_px,
            dict(plan.skill_probs),
            plan.skill,
            None,
            detection_points_base(obs, target),
            ref_pts,
            {},
            skill_given=True,  # the file's skill: a closed loop keeps it
        )
        return self.planning.adopt(proposal, plan_config(plan), plan)
