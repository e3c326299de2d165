"""One Meta-World episode on AVDC's protocol: plan from the first frame, execute with the hand,
replan from the new frame while the episode has steps left.

    reset (the camera's frame, rendered at the model's 128 × 128: the camera's central square)
      → the named objects' boxes and masks: the simulator's segmentation (AVDC's setting), or
        noisy boxes with masks from depth (:func:`~sadiff_core.eval.observed_perception.observed_view`)
      → :meth:`Planner.propose <sadiff_core.planner.Planner.propose>` (skill, flow samples) and
        :meth:`~sadiff_core.planner.Planner.lift` (T_{1→t} with the skill prior)
      → hand subgoals (:mod:`sadiff_core.actions.hand_subgoals`) → Meta-World actions
        (:mod:`scenes.metaworld.control`)
      → success at any step within 500 ends the episode; else, up to ``replans`` times, the
        new frame is planned again.

Which objects the instruction is about is given, as AVDC gives its masks; the skill is the
model's. Nothing here reads the simulator's state but the frame and the success flag.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from robot.camera import Observation
from sadiff_core.actions.hand_subgoals import HandSubgoalConfig, hand_subgoals
from sadiff_core.data.demo import DemoConfig, DemoError
from sadiff_core.data.metaworld_demo import record_metaworld_demo
from sadiff_core.eval.observed_perception import ObservedPerceptionConfig, observed_view
from sadiff_core.perception.boxes import Box, boxes_from_segmentation
from sadiff_core.perception.depth_mask import DepthMaskConfig, SupportPlane
from sadiff_core.perception.free_space import seen_free
from sadiff_core.planner import Planner, PlannerConfig, PlanningError
from scenes.metaworld.client import MetaWorldEnv, MetaWorldError
from scenes.metaworld.control import SawyerControlConfig, follow_subgoals
from scenes.metaworld.protocol import MAX_STEPS
from scenes.metaworld.tasks import task_spec

__all__ = [
    "MW_PERCEPTIONS",
    "MW_FLOWS",
    "MW_PLANNER",
    "MetaWorldPlan",
    "MetaWorldRolloutConfig",
    "episode_rng",
    "perceive",
    "plan_from_frame",
    "run_episode",
]

MW_PERCEPTIONS = ("ground-truth", "noisy")
"""``ground-truth``: boxes and masks from the segmentation (AVDC's); ``noisy``: the suite's
detector error model with masks from depth (comparable to AVDC's Language-SAM row)."""

MW_FLOWS = ("model", "ground-truth")
"""``model``: the flow model's samples; ``ground-truth``: the scripted expert's episode tracked
by the simulator (a reference row: how well lifting and control do with exact flows; it runs
the expert first, so it reads the simulator's state, and plans once)."""

TABLE_PLANE = SupportPlane(np.array([0.0, 0.0, 1.0]), 0.0, 1.0)
"""Meta-World's table top, z = 0 in its world frame: known as the camera's pose is (a fit finds
the floor under the table from corner2, whose view shows more floor than table)."""

MW_PLANNER = PlannerConfig(
    steps=10,
    sampler="ddim",
    check_fit=False,
    check_skill=False,
    knn_weight=0.0,
    destination_odds=1.0,
    read_articulation=False,
)
"""The planner's settings here: the suite's checks of wording and scene (its instruction bank,
its articulation reader, flat destinations) are the suite's; the classifier reads the skill.
DDIM at 10 steps, as every Meta-World figure was measured (the suite's plans moved to
DPM-Solver++ at 4 steps afterwards, chosen on the suite's development seeds only)."""


@dataclass(frozen=True)
class MetaWorldRolloutConfig:
    """Attributes:
    replans: plans after the first, each from the frame the last one left (AVDC: 0 or 5).
    perception: one of :data:`MW_PERCEPTIONS`. flows: one of :data:`MW_FLOWS`.
    looks: frames taken before a plan when a named object is not detected (noisy perception
        misses objects; the scene is still).
    size_px: the model's square frame.
    planner, hand, control, noise, masks: the stages' settings (noisy perception's masks keep
        what continues the box's middle: Meta-World's boxes hold walls and the arm too). seed_salt: added to the episode's
        seed for the perception noise.
    """

    replans: int = 0
    perception: str = "ground-truth"
    flows: str = "model"
    looks: int = 3
    size_px: int = 128
    planner: PlannerConfig = MW_PLANNER
    hand: HandSubgoalConfig = field(default_factory=HandSubgoalConfig)
    control: SawyerControlConfig = field(default_factory=SawyerControlConfig)
    noise: ObservedPerceptionConfig = field(default_factory=ObservedPerceptionConfig)
    masks: DepthMaskConfig = field(default_factory=lambda: DepthMaskConfig(central_only=True))
    seed_salt: int = 0

    def __post_init__(self) -> None:
        if self.perception not in MW_PERCEPTIONS:
            raise ValueError(f"perception must be one of {MW_PERCEPTIONS}, got {self.perception!r}")
        if self.flows not in MW_FLOWS:
            raise ValueError(f"flows must be one of {MW_FLOWS}, got {self.flows!r}")
        if self.flows == "ground-truth" and self.replans:
            raise ValueError("ground-truth flows are the expert's from the first frame: they plan once (--replans 0)")
        if self.replans < 0 or self.looks < 1:
            raise ValueError(f"replans must be ≥ 0 and looks ≥ 1, got {self.replans}, {self.looks}")


def _perceive(
    obs: Observation, spec, cfg: MetaWorldRolloutConfig, rng, first: tuple | None = None
) -> tuple[Observation, list[Box]] | None:
    """The frame as the planner sees it and the named objects' boxes (target first), or None
    where the target is not detected. A reference not detected now (the nail under the
    hammer, the peg behind the ring) keeps its box from ``first``, the episode's first
    perceived frame (:func:`_perceive`'s result there): Meta-World's references stand still."""
    if cfg.perception == "noisy":
        obs = observed_view(obs, spec.objects(), rng, cfg.noise, names=spec.named, masks=cfg.masks, plane=TABLE_PLANE)
    boxes = boxes_from_segmentation(obs, [n for n in spec.named if n in obs.object_names])
    if first is not None:
        for b in first[1][1:]:
            boxes.setdefault(b.name, b)
    if any(n not in boxes for n in spec.named):
        return None
    roles = ("target", "reference")
    return obs, [replace(boxes[n], phrase=spec.phrases[n], role=r) for n, r in zip(spec.named, roles)]


@dataclass(frozen=True)
class MetaWorldPlan:
    """One plan of an episode, from one frame.

    Attributes:
        observation: the frame as the planner saw it (noisy perception's boxes and masks).
        boxes: the named objects' boxes, target first (model pixels).
        proposal: skill, skill probabilities and the flow samples (:class:`~sadiff_core.planner.Proposal`).
        lifted: every sample lifted (:class:`~sadiff_core.lifting.lift.LiftedFlows`; ``best`` is executed).
        subgoals: the hand's subgoals (:class:`~sadiff_core.actions.hand_subgoals.Subgoal`), world frame.
        plan_s: seconds from the frame to the subgoals.
    """

    observation: Observation
    boxes: list[Box]
    proposal: object
    lifted: object
    subgoals: list
    plan_s: float


def episode_rng(seed: int, cfg: MetaWorldRolloutConfig) -> np.random.Generator:
    """The perception noise of episode ``seed``: a plan made with a fresh one from the first
    frame is the plan :func:`run_episode` makes there (the planner samples from a fixed seed)."""
    return np.random.default_rng([int(seed), cfg.seed_salt, 7])


def perceive(
    obs: Observation, task: str, cfg: MetaWorldRolloutConfig, rng, first: MetaWorldPlan | None = None
) -> tuple[Observation, list[Box]]:
    """The frame as the planner sees it and the named objects' boxes, looking up to
    ``cfg.looks`` times (noisy perception misses objects; the scene is still).

    Raises:
        PlanningError: the target was not detected in ``cfg.looks`` looks.
    """
    spec = task_spec(task)
    first_seen = None if first is None else (first.observation, first.boxes)
    for _ in range(cfg.looks):
        seen = _perceive(obs, spec, cfg, rng, first_seen)
        if seen is not None:
            return seen
    raise PlanningError(f"the {spec.phrases[spec.target]} ({spec.target}) was not detected in {cfg.looks} looks")


def plan_from_frame(
    planner, frame, task: str, cfg: MetaWorldRolloutConfig, rng, first: MetaWorldPlan | None = None, given=None
) -> MetaWorldPlan:
    """Perceive ``frame`` (a :class:`~scenes.metaworld.client.Frame`), propose, lift and turn
    the best lifting into hand subgoals.

    Args:
        planner: a :class:`~sadiff_core.planner.Planner`, or anything with its ``propose`` and
            ``lift`` (the studio's shared service).
        first: the episode's first plan (a reference hidden now keeps its box from there, and
            it is the planner's earlier frame). given: ``propose`` keywords fixing the skill
            and flows (the expert's, for ``flows="ground-truth"``).
    Raises:
        PlanningError: the target was not detected, or the planner refused.
    """
    spec = task_spec(task)
    obs, boxes = perceive(frame.observation, task, cfg, rng, first)
    earlier = obs if first is None else first.observation
    t0 = time.perf_counter()
    proposal = planner.propose(
        obs, spec.instruction, spec.objects(), config=cfg.planner, boxes=boxes, earlier=earlier, **(given or {})
    )
    lifted = planner.lift(proposal, cfg.planner.lift)
    goals = hand_subgoals(
        proposal.skill,
        proposal.target_points_base_m,
        lifted.T_base_rel[lifted.best],
        cfg.hand,
        is_free=lambda q: seen_free(obs, q),
        camera_base_m=obs.T_base_cam[:3, 3],
    )
    return MetaWorldPlan(obs, boxes, proposal, lifted, goals, time.perf_counter() - t0)


def run_episode(
    env: MetaWorldEnv,
    planner: Planner,
    task: str,
    seed: int,
    camera: str,
    cfg: MetaWorldRolloutConfig | None = None,
    *,
    on_plan: Callable[[MetaWorldPlan], None] | None = None,
    on_step: Callable[[dict], None] | None = None,
) -> dict:
    """One protocol episode (module docstring). A crash is a failure (AVDC's protocol).

    Args:
        on_plan: called with each plan before it is executed. on_step: called with every
            environment step's reply (:meth:`MetaWorldEnv.step`; the studio records its playback
            there).
    Returns:
        {task, seed, camera, success, steps, error, attempts: [{skill, skill_probs, plan_s,
        steps, success, subgoals_reached, subgoals}]}.
    """
    cfg = cfg or MetaWorldRolloutConfig()
    rng = episode_rng(seed, cfg)
    rec = {"task": task, "seed": int(seed), "camera": camera, "success": False, "steps": 0, "error": "", "attempts": []}
    try:
        given = None
        if cfg.flows == "ground-truth":
            demo = record_metaworld_demo(
                env, task, seed, camera, DemoConfig(width_px=cfg.size_px, height_px=cfg.size_px)
            )
            given = {"flows_px": demo.flow_px[None], "skill": task_spec(task).skill}
        frame = env.reset(task, seed, camera, cfg.size_px, cfg.size_px)
        first = None
        for _ in range(1 + cfg.replans):
            plan = plan_from_frame(planner, frame, task, cfg, rng, first, given)
            first = first or plan
            if on_plan is not None:
                on_plan(plan)
            out = follow_subgoals(
                env, plan.subgoals, frame.hand_world_m, max_steps=MAX_STEPS, cfg=cfg.control, on_step=on_step
            )
            proposal = plan.proposal
            rec["attempts"].append(
                {
                    "skill": proposal.skill,
                    "skill_probs": {k: round(float(v), 4) for k, v in proposal.skill_probs.items()},
                    "plan_s": round(plan.plan_s, 3),
                    "steps": int(out["steps"]),
                    "success": bool(out["success"]),
                    "subgoals_reached": int(sum(out["reached"])),
                    "subgoals": len(plan.subgoals),
                }
            )
            rec["success"], rec["steps"] = bool(out["success"]), max(rec["steps"], int(out["steps"]))
            if out["success"] or out["steps"] >= MAX_STEPS:
                break
            frame = env.frame()
    except (MetaWorldError, PlanningError, DemoError, ValueError) as e:  # a crash is a failure
        rec["error"] = f"{type(e).__name__}: {e}"
    return rec
