"""The whole pipeline for one instruction: detection → skill and flow → lifting → motion → :class:`Plan`.

    observation (RGB-D, K, T_base_cam) + instruction
      → detector: named boxes; the target is the part of a named fixture, else the first object named
      → keypoints: the grid on the target's mask
      → flow model: skill probabilities and K flow samples (DDIM)
      → lifting: rigid T_{1→t} per frame with the aligned skill prior; the best-lifting sample
      → primitive + IK: the joint trajectory (sadiff_core.actions)
      → Plan (sadiff_core.plan)

Everything the pipeline reads is what a real robot has: the RGB-D frame and its calibration,
the instruction, and the detector's boxes and masks. The simulator's object poses are never
read here.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from robot.camera import Observation
from sadiff_core.actions import ActionConfig, MotionRecorder, ObjectGeometry, plan_motion
from sadiff_core.actions.primitives import SKILL_PRIMITIVES, turn_fits_part
from sadiff_core.actions.sweep import SweepConfig
from sadiff_core.language.lexicon import asks_to_cover
from sadiff_core.language.scope import INSTRUCTIONS_FILE, Fit, InstructionFit, load_instruction_bank
from sadiff_core.lifting.lift import LiftedFlows, LiftSettings, lift_flows
from sadiff_core.lifting.templates import SkillTemplates
from sadiff_core.model.config import PLAN_SAMPLER, PLAN_STEPS, SKILL_PROMPTS
from sadiff_core.perception.articulation import DEFAULT_DIR as ARTICULATION_DIR
from sadiff_core.perception.articulation import ArticulationReader
from sadiff_core.perception.boxes import Box, box_from_mask
from sadiff_core.perception.detect import (
    DescribedObject,
    Detector,
    GroundingDetector,
    detection_points_base,
    is_part_of,
    scene_listing,
)
from sadiff_core.perception.keypoints import KeypointConfig, grid_keypoints
from sadiff_core.perception.remembered import detect_remembering, reference_points
from sadiff_core.plan import Plan

__all__ = [
    "PlannerConfig",
    "Planner",
    "Proposal",
    "choose_target",
    "skill_misfit",
    "PlanningError",
    "SkillMisfitError",
    "InstructionFitError",
    "join_skill_evidence",
    "split_opening",
    "moves_as_part",
    "Reading",
]


MAX_INSTRUCTION_CHARS = 500
"""Longest instruction planned (the text encoder reads far fewer tokens anyway)."""


class PlanningError(RuntimeError):
    """An instruction the pipeline cannot plan (nothing grounded, the target unseen, …)."""


class InstructionFitError(PlanningError):
    """The instruction asks for nothing the skills do (:mod:`sadiff_core.language.scope`).

    Attributes: fit: the :class:`~sadiff_core.language.scope.Fit` that refused it.
        boxes: the objects the instruction names (grounded before the refusal).
    """

    def __init__(self, message: str, fit, boxes=()) -> None:
        super().__init__(message)
        self.fit = fit
        self.boxes = list(boxes)


class SkillMisfitError(PlanningError):
    """The skill the instruction reads as cannot move its object (:func:`skill_misfit`).

    Attributes: skill: the skill read. skill_probs: the classifier's probabilities.
    """

    def __init__(self, message: str, skill: str, skill_probs: dict[str, float]) -> None:
        super().__init__(message)
        self.skill = skill
        self.skill_probs = skill_probs


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of one planning call.

    Attributes:
        n_samples: flow samples K (the best-lifting one is executed). steps: sampler steps.
        sampler: the diffusion sampler, one of :data:`~sadiff_core.model.config.SAMPLERS`
            (default and why: :data:`~sadiff_core.model.config.PLAN_SAMPLER`).
        fallback: when the best-lifting sample's motion is infeasible (the arm cannot follow
            it), plan the next-best sample's, in score order, up to all K; the plan records the
            sample it executes in ``best``. A motion that runs but leaves something out (its
            ``notes``: a sweep's stroke the arm cannot make, a pour shallower than the lifted one)
            is taken only where no later sample's is whole. False: only the best is tried.
        check_skill: refuse a skill that cannot move the target (:func:`skill_misfit`).
        check_fit: refuse, before sampling, an instruction that asks for nothing the skills
            do (:class:`~sadiff_core.language.scope.InstructionFit`; not when the skill is
            given). The paper's tables turn it off: they measure unseen skills too.
        seed: sampling seed. guidance_scale: classifier-free guidance (1 = none).
        knn_weight: weight of the scope model's skill evidence from the instruction's words
            (:attr:`~sadiff_core.language.scope.Fit.knn_probs`) joined with the learned
            classifier's: log p = log p_classifier + w · log p_words (0: the classifier
            alone). Chosen on the language benchmark's TUNE split.
        classifier_floor: added to the classifier's probabilities before they are joined with
            the words' (:func:`join_skill_evidence`), so that the classifier cannot veto a
            skill alone. 0: measured on TUNE and the development seeds' variants, 0.02 helped
            the classifier that read the whole image only (6 of 375 readings) and the one
            that reads the target's box not at all, at 0.1 points of TUNE (docs/language.md).
        destination_odds: how much more likely pushing is than picking-and-placing where the
            destination lies flat on the table, and the reverse where it stands up from it
            (:func:`destination_evidence`); 1: no such evidence. Chosen on TUNE with development
            heads (9 and 30 tied); with the shipped classifier 1 / 3 / 9 / 30 give 96.7 / 96.9 /
            97.0 / 97.2 % TUNE skill (``sadiff-eval language --split tune --destination-odds X``).
        read_articulation: where the target is a part (or a fixture with one), let its look
            (:attr:`Planner.articulation`) split the classifier's opening mass between sliding
            and hinged (:func:`split_opening`); False: the classifier's own split.
        lift: :class:`LiftSettings` (λ, prior on/off). actions: :class:`ActionConfig`.
        sweep: how a push sweeps a flat destination the instruction asks to have wiped
            (:func:`sweeps_reference`); None: a wipe is a push onto its middle only.
        keypoints: the keypoint grid. return_intermediates: keep every DDIM step's flow.
    """

    n_samples: int = 4
    steps: int = PLAN_STEPS
    sampler: str = PLAN_SAMPLER
    fallback: bool = True
    check_skill: bool = True
    check_fit: bool = True
    seed: int = 0
    knn_weight: float = 2.0
    classifier_floor: float = 0.0
    destination_odds: float = 9.0
    read_articulation: bool = True
    guidance_scale: float = 1.0
    lift: LiftSettings = LiftSettings()
    actions: ActionConfig = ActionConfig()
    sweep: SweepConfig | None = SweepConfig()
    keypoints: KeypointConfig = KeypointConfig()
    return_intermediates: bool = False


OPENING_SKILLS = ("slide_opening", "hinge_opening")
WORDS_OVERRULE = 0.6
"""Share of the nearest known requests at which the words' skill, when it disagrees with the
classifier on whether a part opens or an object moves and the classifier's skill does not fit
the target, refuses the plan instead."""


def skill_misfit(skill: str, target: DescribedObject, objects: Sequence[DescribedObject]) -> str:
    """Why ``skill`` cannot move ``target`` ("" when it can): the opening skills move an
    articulated part (an object with a joint), the others a free object. A plan that opens a
    block or carries a cabinet's door would be a confident wrong plan."""
    by_name = {o.name: o for o in objects}
    obj = by_name.get(target.name)
    if obj is None or not skill:
        return ""
    jointed = moves_as_part(target, objects)
    what = getattr(obj, "phrase", None) or target.name
    if skill in OPENING_SKILLS and not jointed:
        return f"{skill} opens a drawer, door or lid, but the {what} has no moving part"
    if skill not in OPENING_SKILLS and jointed:
        return f"{skill} moves a free object, but the {what} is part of a fixture (open it instead)"
    return ""


def moves_as_part(target: Box | DescribedObject, objects: Sequence[DescribedObject]) -> bool:
    """Whether ``target`` (by name) is opened rather than moved: a part with a joint, or a
    fixture with such a part ("open the cabinet")."""
    obj = next((o for o in objects if o.name == target.name), None)
    return obj is not None and (bool(getattr(obj, "joint", "")) or _has_moving_part(obj, objects))


def split_opening(classifier: dict[str, float], p_sliding: float, floor: float = 0.02) -> dict[str, float]:
    """The classifier's probabilities with its opening mass, p(slide_opening) + p(hinge_opening),
    split as the part looks: p_sliding (clipped to [floor, 1 − floor]) to sliding, the rest
    to hinged. The clip leaves the words able to overrule the look ("swing the door open"
    with weight 2 outweighs odds of 49: :func:`join_skill_evidence`)."""
    if "slide_opening" not in classifier or "hinge_opening" not in classifier:
        return dict(classifier)
    a = min(max(float(p_sliding), floor), 1.0 - floor)
    mass = classifier["slide_opening"] + classifier["hinge_opening"]
    return {**classifier, "slide_opening": mass * a, "hinge_opening": mass * (1.0 - a)}


def _has_moving_part(obj: DescribedObject, objects: Sequence[DescribedObject]) -> bool:
    """Whether one of ``objects`` is a moving part (an object with a joint) of ``obj``."""
    return any(getattr(o, "joint", "") and is_part_of(o, obj) for o in objects)


def _is_fixture(target: DescribedObject, objects: Sequence[DescribedObject]) -> bool:
    """Whether ``target`` is a fixture with a moving part (not the part itself)."""
    obj = next((o for o in objects if o.name == target.name), None)
    return obj is not None and not getattr(obj, "joint", "") and _has_moving_part(obj, objects)


WIPING_TOOLS = ("sponge", "cloth", "rag", "towel", "wipe", "duster", "scrubber")
"""Nouns of the things a surface is gone over with."""


def is_wiping_tool(name: str, objects: Sequence[DescribedObject]) -> bool:
    """Whether the object called ``name`` is a wiping tool (:data:`WIPING_TOOLS`): a sponge
    wipes a stain, never the other way round."""
    obj = next((o for o in objects if o.name == name), None)
    return obj is not None and any(d.split() and d.split()[-1] in WIPING_TOOLS for d in obj.descriptors)


def implicit_tool(observation: Observation, area: Box, objects: Sequence[DescribedObject]) -> Box | None:
    """The box of the scene's one wiping tool (:data:`WIPING_TOOLS`) other than ``area``, seen
    in ``observation``: what "wipe the stain" is done with when it names no tool. None when the
    scene has none, or several (then the instruction must say which)."""
    tools = [o for o in objects if o.name != area.name and is_wiping_tool(o.name, objects)]
    if len(tools) != 1 or observation.seg is None or tools[0].name not in observation.object_names:
        return None
    xyxy = box_from_mask(observation.mask(tools[0].name))
    if xyxy is None:
        return None
    return Box(tools[0].name, xyxy, getattr(tools[0], "phrase", "") or tools[0].descriptors[0], "target")


def choose_target(boxes: Sequence[Box], objects: Sequence[DescribedObject]) -> tuple[Box, Box | None]:
    """(target, reference): the moving part of a named fixture with the fixture, else the boxes
    the detector gave the roles "target" and "reference" (:mod:`sadiff_core.language.roles`;
    the reference may be None), else the first object named with the next one."""
    by_name = {o.name: o for o in objects}
    if not boxes:
        raise PlanningError("the detector found no object the instruction refers to")
    for b in boxes:
        for other in boxes:
            if (
                b is not other
                and b.name in by_name
                and other.name in by_name
                and is_part_of(by_name[b.name], by_name[other.name])
            ):
                return b, other
    target = next((b for b in boxes if b.role == "target"), None)
    if target is not None:
        return target, next((b for b in boxes if b.role == "reference"), None)
    return boxes[0], (boxes[1] if len(boxes) > 1 else None)


@dataclass
class Planner:
    """Plans instructions with a flow model and skill templates.

    Args:
        generator: a :class:`~sadiff_core.model.pipeline.FlowGenerator`.
        templates: the skill templates (None: no prior).
        detector: defaults to the offline grounding detector.
        checkpoint: {path, weights_sha256} recorded in plans.
        fit: the scope model, :class:`~sadiff_core.language.scope.InstructionFit` (:meth:`from_checkpoint` builds it for the model's
            skills); None: no check.
        articulation: reads whether a part slides or swings from its look
            (:class:`~sadiff_core.perception.articulation.ArticulationReader`); None: the
            classifier alone splits the opening skills.
    """

    generator: object
    templates: SkillTemplates | None
    detector: Detector = field(default_factory=GroundingDetector)
    checkpoint: dict = field(default_factory=dict)
    fit: InstructionFit | None = None
    articulation: ArticulationReader | None = None

    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path,
        templates: str | Path | None = None,
        articulation: str | Path | None = ARTICULATION_DIR,
    ) -> "Planner":
        """Load the model at ``path``, the templates beside it (``templates.json``) or at ``templates``,
        the instruction bank of the scope model beside it (``instructions.json``; a model
        with skill tokens needs one), and the part-kind reader at ``articulation`` (None, or
        a directory without one: none)."""
        from sadiff_core.model.checkpoint import read_checkpoint_config
        from sadiff_core.model.pipeline import FlowGenerator

        gen = FlowGenerator.from_checkpoint(path)
        tpath = Path(templates) if templates else Path(path) / "templates.json"
        tpl = SkillTemplates.load(tpath) if tpath.is_file() else None
        meta = read_checkpoint_config(path)
        skills = meta.get("model", {}).get("skills", [])
        fit = InstructionFit(load_instruction_bank(Path(path) / INSTRUCTIONS_FILE)) if skills else None
        parts = ArticulationReader.load(articulation) if articulation and Path(articulation).is_dir() else None
        return cls(
            gen,
            tpl,
            checkpoint={"path": str(path), "weights_sha256": meta.get("weights_sha256", "")},
            fit=fit,
            articulation=parts,
        )

    def plan(
        self,
        observation: Observation,
        instruction: str,
        objects: Sequence[DescribedObject],
        *,
        robot,
        ik,
        q0: np.ndarray,
        grip0: float,
        scene: dict | None = None,
        config: PlannerConfig | None = None,
        skill: str | None = None,
        flows_px: np.ndarray | None = None,
        earlier: Observation | None = None,
    ) -> Plan:
        """Plan ``instruction`` in ``observation``: :meth:`propose`, then :meth:`solve`.

        Args:
            objects: the scene's object descriptors (what the detector grounds against).
            robot, ik, q0, grip0: the arm (:class:`~robot.robots.RobotConfig`, its IK) and its
                commanded state.
            skill: force a skill (None: the classifier's).
            flows_px: (S, T, N, 2) flows to use instead of the model's (e.g. ground truth, as an
                upper-bound reference); their frame 0 must be the keypoints.
            earlier: an earlier frame of the same scene (a closed loop's first): a reference
                ``observation`` does not show, hidden under what was moved onto it, is boxed
                and its points taken from it (:mod:`sadiff_core.perception.remembered`).
        """
        cfg = config or PlannerConfig()
        proposal = self.propose(
            observation, instruction, objects, config=cfg, skill=skill, flows_px=flows_px, earlier=earlier
        )
        return self.solve(proposal, robot=robot, ik=ik, q0=q0, grip0=grip0, scene=scene, config=cfg)

    def read(
        self,
        observation: Observation,
        instruction: str,
        objects: Sequence[DescribedObject],
        *,
        config: PlannerConfig | None = None,
        skill: str | None = None,
        boxes: Sequence[Box] | None = None,
        given_flows: bool = False,
        earlier: Observation | None = None,
    ) -> "Reading":
        """What the instruction asks, before any flow is sampled: the objects and their roles,
        whether a skill does it, and which skill (arguments as :meth:`propose`).

        Raises:
            DetectionError: the objects cannot be grounded. InstructionFitError: no skill does
            it. SkillMisfitError: the skill read cannot move its object. PlanningError: too
            long, or the skill needs a destination the instruction does not name.
        """
        cfg = config or PlannerConfig()
        if len(instruction) > MAX_INSTRUCTION_CHARS:
            raise PlanningError(
                f"The instruction has {len(instruction):,} characters; at most {MAX_INSTRUCTION_CHARS} "
                f"are accepted. Say what the robot should do in a sentence or two."
            )
        timings: dict[str, float] = {}
        t = time.perf_counter()
        if boxes is None:
            boxes = detect_remembering(self.detector, observation, earlier, instruction, objects)
        boxes = list(boxes)
        target, reference = choose_target(boxes, objects)
        if reference is not None and asks_to_cover(instruction) and is_wiping_tool(reference.name, objects):
            if not is_wiping_tool(target.name, objects):  # "I want the mark gone, so grab the sponge and rub it"
                target, reference = replace(reference, role="target"), replace(target, role="reference")
                boxes = [target, reference] + [b for b in boxes if b.name not in (target.name, reference.name)]
        if reference is None and asks_to_cover(instruction):
            tool = implicit_tool(observation, target, objects)
            if tool is not None:  # "wipe the stain": with the scene's one sponge
                target, reference = tool, replace(target, role="reference")
                boxes = [tool, reference] + [b for b in boxes if b.name != reference.name]
        ref_pts = reference_points(observation, earlier, reference) if reference is not None else np.zeros((0, 3))
        timings["detection"] = time.perf_counter() - t
        fit = None
        mended = _normalised(instruction, objects)  # typos and spelling variants mended
        if self.fit is not None and not skill and not given_flows and (cfg.check_fit or cfg.knn_weight > 0):
            t = time.perf_counter()
            fit = self.fit.score(mended, [b.phrase or b.name for b in boxes])
            timings["instruction_fit"] = time.perf_counter() - t
            if cfg.check_fit and not fit.fits:
                raise InstructionFitError(
                    f"The instruction asks for nothing the skills do: {fit.describe()}. "
                    f"The skills: {', '.join(SKILL_PROMPTS.get(s, s) for s in self.fit.skills)}. "
                    "Rephrase it, or choose the skill yourself.",
                    fit,
                    boxes,
                )
        classifies = getattr(self.generator, "classifies", True)
        probs: dict[str, float] = {}
        if given_flows and not skill:
            raise PlanningError("with given flows the skill must be given too")
        if not classifies and not skill:
            raise PlanningError(
                "this flow model has no skill classifier (the no-skill-tokens ablation): "
                "give the skill for the prior and the motion"
            )
        p_sliding = None
        if not skill:
            t = time.perf_counter()
            classified = self.generator.classify(observation.rgb, mended, target)
            if self.articulation is not None and cfg.read_articulation and moves_as_part(target, objects):
                p_sliding = self.articulation.p_sliding(observation.rgb, observation.depth_m, target.xyxy_px)
                classified = split_opening(classified, p_sliding)
            probs = join_skill_evidence(
                classified,
                fit.knn_probs if fit is not None else {},
                cfg.knn_weight,
                cfg.classifier_floor,
                scene=destination_evidence(ref_pts, cfg.destination_odds),
            )
            skill = max(probs, key=probs.get)
            timings["skill"] = time.perf_counter() - t
        if cfg.check_skill:
            words = max(fit.knn_probs, key=fit.knn_probs.get) if fit is not None and fit.knn_probs else ""
            if (
                probs
                and words
                and (words in OPENING_SKILLS) != (skill in OPENING_SKILLS)
                and fit.knn_probs[words] >= WORDS_OVERRULE
                # Only one side of the divide can move the target: "lift up the chest's lid" is
                # said like a pick but opens a part; "push the book across" like a sliding door.
                # The reading that fits its object stands; the words refuse only a misfit, a
                # fixture itself moved ("lift the whole cabinet"), or a part poured.
                and (
                    skill_misfit(skill, target, objects)
                    or words == "pouring"
                    or (words not in OPENING_SKILLS and _is_fixture(target, objects))
                )
            ):
                raise SkillMisfitError(
                    f'the words ask for {words} ("{fit.nearest}"), but the scene and instruction read as {skill}: '
                    f"{skill_misfit(words, target, objects) or 'the two disagree on what moves'}",
                    skill,
                    probs,
                )
            if reference is None and skill not in OPENING_SKILLS:
                raise PlanningError(
                    f"The instruction reads as {skill}, which moves the {target.phrase or target.name} "
                    f"to another object, but it names none the scene has. {scene_listing(objects)}"
                )
            if skill == "pick_place" and reference is not None and asks_inside(mended, reference):
                too_big = too_big_to_fit_inside(detection_points_base(observation, target), ref_pts)
                if too_big:
                    names = (target.phrase or target.name, reference.phrase or reference.name)
                    raise SkillMisfitError(f"the {names[0]} cannot go inside the {names[1]}: {too_big}", skill, probs)
            misfit = skill_misfit(skill, target, objects)
            if misfit:
                raise SkillMisfitError(
                    f"the instruction reads as {skill}, which does not fit its object: {misfit}", skill, probs
                )
        return Reading(instruction, boxes, target, reference, skill, probs, fit, ref_pts, timings, p_sliding)

    def propose(
        self,
        observation: Observation,
        instruction: str,
        objects: Sequence[DescribedObject],
        *,
        config: PlannerConfig | None = None,
        skill: str | None = None,
        flows_px: np.ndarray | None = None,
        boxes: Sequence[Box] | None = None,
        earlier: Observation | None = None,
    ) -> "Proposal":
        """:meth:`read`, then the flow samples: the stages :meth:`solve` re-uses when only the
        lifting or the motion settings change (arguments as :meth:`plan`).

        Args:
            boxes: the objects' boxes, already grounded (a decomposer's subtask names its
                objects); None: the detector grounds ``instruction``.
            earlier: as :meth:`plan`: a frame a hidden reference is remembered from.
        """
        cfg = config or PlannerConfig()
        reading = self.read(
            observation,
            instruction,
            objects,
            config=cfg,
            skill=skill,
            boxes=boxes,
            given_flows=flows_px is not None,
            earlier=earlier,
        )
        target, reference, timings = reading.target, reading.reference, dict(reading.timings_s)
        if flows_px is None:
            mask = observation.mask(target.name) if observation.seg is not None else _box_mask(observation, target)
            keypoints = grid_keypoints(mask, target.xyxy_px, cfg.keypoints)
            model_boxes = [target] + [b for b in reading.boxes if b is not target]
            classifies = getattr(self.generator, "classifies", True)
            out = self.generator.generate(
                observation.rgb,
                instruction,
                model_boxes,
                n_samples=cfg.n_samples,
                steps=cfg.steps,
                sampler=cfg.sampler,
                seed=cfg.seed,
                return_intermediates=cfg.return_intermediates,
                guidance_scale=cfg.guidance_scale,
                skill=reading.skill if classifies else None,
                keypoints_px=keypoints,
            )
            flows, inter = out.flows_px, out.intermediates_px
            probs = reading.skill_probs or out.skill_probs
            timings.update({f"flow_{k}": v for k, v in out.timings_s.items()})
        else:
            flows = np.asarray(flows_px, np.float32)
            keypoints, probs, inter = flows[0, 0], {}, None
        ref_pts = reading.reference_points_base_m
        return Proposal(
            observation,
            instruction,
            reading.boxes,
            target,
            reference,
            np.asarray(keypoints, np.float64),
            flows,
            probs,
            reading.skill,
            inter,
            detection_points_base(observation, target),
            ref_pts,
            timings,
            fit=reading.fit,
            skill_given=skill is not None,
            p_sliding=reading.p_sliding,
        )

    def lift(self, proposal: "Proposal", settings: LiftSettings | None = None) -> LiftedFlows:
        """Lift the proposal's flows (every sample) with ``settings``; the lifting without prior
        is kept on the proposal, so later calls (a slider moving) solve only the prior's part."""
        ref_c = np.median(proposal.reference_points_base_m, 0) if len(proposal.reference_points_base_m) else None
        t = time.perf_counter()
        st = settings or LiftSettings()
        rough = proposal.rough if proposal.rough_solver == st.solver else None
        lifted = lift_flows(
            proposal.observation,
            proposal.flows_px,
            skill=proposal.skill,
            templates=self.templates,
            reference_base_m=ref_c,
            settings=st,
            rough=rough,
        )
        proposal.rough, proposal.rough_solver = lifted.rough, st.solver
        lifted.wall_s = time.perf_counter() - t
        return lifted

    def solve(
        self,
        proposal: "Proposal",
        *,
        robot,
        ik,
        q0: np.ndarray,
        grip0: float,
        scene: dict | None = None,
        config: PlannerConfig | None = None,
        lifted: LiftedFlows | None = None,
        sample: int | None = None,
    ) -> Plan:
        """Lifting (unless ``lifted`` is given) and the motion, into a :class:`Plan`.

        Args:
            sample: execute this flow sample (None: the best-lifting one, with the fallback of
                :class:`PlannerConfig`).
        """
        cfg = config or PlannerConfig()
        timings = dict(proposal.timings_s)
        if lifted is None:
            lifted = self.lift(proposal, cfg.lift)
        timings["lifting"] = lifted.wall_s
        S = len(lifted.score)
        if sample is not None and not 0 <= sample < S:
            raise PlanningError(f"sample {sample} does not exist; the proposal has samples 0…{S - 1}")

        t = time.perf_counter()
        target_geom = ObjectGeometry.from_points(proposal.target_points_base_m)
        ref_pts = proposal.reference_points_base_m
        ref_geom = ObjectGeometry.from_points(ref_pts) if len(ref_pts) >= 8 else None
        if sample is not None:
            order = [sample]
        else:
            order = [int(i) for i in np.argsort(lifted.score, kind="stable")] if cfg.fallback else [lifted.best]
            order = [i for i in order if np.isfinite(lifted.score[i]) or i == lifted.best]
            if proposal.skill == "hinge_opening":  # samples whose turn the part can make come first
                fits = {i: turn_fits_part(lifted.T_base_rel[i], target_geom, cfg.actions) for i in order}
                order = [i for i in order if fits[i]] + [i for i in order if not fits[i]]
        sweep = cfg.sweep if ref_geom is not None and sweeps_reference(proposal) else None
        first = degraded = None
        for b in order:
            motion = plan_motion(
                MotionRecorder(robot, ik, q0, grip0),
                proposal.skill,
                target_geom,
                lifted.T_base_rel[b],
                ref_geom,
                cfg.actions,
                sweep=sweep,
            )
            first = first or (b, motion)
            if motion.feasible and not motion.notes:
                break
            if motion.feasible and degraded is None:
                degraded = (b, motion)  # runs, but leaves something out: a later sample may not
        else:  # nothing whole: the first that runs, else the first tried (best-lifting) and why it cannot run
            b, motion = degraded or first
        timings["ik"] = time.perf_counter() - t
        q = motion.q_rad
        qd = np.gradient(q, motion.dt_s, axis=0) if len(q) > 1 else np.zeros_like(q)
        prior = lifted.prior_base_m[b] if np.all(np.isfinite(lifted.prior_base_m[b])) else None
        return Plan(
            instruction=proposal.instruction,
            scene=scene or {"task": "", "seed": -1, "variant": ""},
            checkpoint=self.checkpoint,
            boxes=[bx.to_dict() for bx in proposal.boxes],
            target=proposal.target.name,
            skill=proposal.skill,
            skill_probs=proposal.skill_probs,
            keypoints_px=proposal.keypoints_px,
            flows_px=proposal.flows_px,
            best=b,
            lam=cfg.lift.lam,
            use_prior=prior is not None,
            T_base_obj_rel=lifted.T_base_rel[b],
            centroid_base_m=lifted.centroid_base_m[b],
            residual_px=lifted.residual_px[b],
            converged=lifted.converged[b],
            sample_scores=lifted.score,
            robot=robot.name,
            joint_names=list(robot.arm_joints),
            T_base_tcp=motion.T_base_tcp,
            q_rad=q,
            qd_rad_s=qd,
            dt_s=motion.dt_s,
            gripper=motion.gripper_events(robot.finger_open_m),
            feasible=motion.feasible,
            problems=motion.problems,
            timings_s=timings,
            intermediates_px=None if proposal.intermediates_px is None else proposal.intermediates_px[:, b],
            prior_base_m=prior,
            sweeps_area=sweep is not None,
            notes=motion.notes,
            p_sliding=proposal.p_sliding,
        )


@dataclass
class Reading:
    """What an instruction was read as (:meth:`Planner.read`).

    Attributes:
        instruction: as typed. boxes: the detector's boxes, each with its role.
        target, reference: the object the skill moves and what it moves to (or None).
        skill: the skill read (or given). skill_probs: the joined evidence, skill →
            probability ({} when the skill was given).
        fit: the scope model's verdict (None when it did not run).
        reference_points_base_m: (n, 3) the reference's observed depth points, base frame ((0, 3): none).
        timings_s: stage → seconds.
        p_sliding: how sliding the target part looks (:attr:`Planner.articulation`; None
            when not read: no part, no reader, or the skill given).
    """

    instruction: str
    boxes: list[Box]
    target: Box
    reference: Box | None
    skill: str
    skill_probs: dict[str, float]
    fit: Fit | None
    reference_points_base_m: np.ndarray
    timings_s: dict[str, float] = field(default_factory=dict)
    p_sliding: float | None = None


@dataclass
class Proposal:
    """What :meth:`Planner.propose` found: everything before the lifting.

    Attributes:
        observation, instruction: the inputs. boxes: the detector's boxes; target, reference:
            the object the flow moves and the task's other object (or None).
        keypoints_px: (N, 2) keypoints on the target. flows_px: (S, T, N, 2) flow samples.
        skill_probs: skill → probability ({} for given flows); skill: the skill the flows are of.
        intermediates_px: (steps, S, T, N, 2) every sample decoded after each DDIM step, or None.
        target_points_base_m, reference_points_base_m: (n, 3) observed depth points of each.
        timings_s: stage → seconds so far.
        rough, rough_solver: the flows' lifting without prior and the solver settings it used
            (filled by :meth:`Planner.lift`).
        fit: the scope model's verdict (None when it did not run: the skill was
            given, the flows were, or the check is off).
        skill_given: the skill was given, not read (a closed loop keeps a given skill: :func:`~sadiff_core.outcome.replan_skill`).
        p_sliding: as :attr:`Reading.p_sliding`.
    """

    observation: Observation
    instruction: str
    boxes: list[Box]
    target: Box
    reference: Box | None
    keypoints_px: np.ndarray
    flows_px: np.ndarray
    skill_probs: dict[str, float]
    skill: str
    intermediates_px: np.ndarray | None
    target_points_base_m: np.ndarray
    reference_points_base_m: np.ndarray
    timings_s: dict[str, float] = field(default_factory=dict)
    rough: object = None
    rough_solver: object = None
    skill_given: bool = False
    fit: Fit | None = None
    p_sliding: float | None = None


FLAT_DESTINATION_M = 0.005
"""A destination whose observed top (the 90th percentile of its points' heights) is lower than
this over the table lies flat on it: a marker, a stain (0.8 mm); a plate stands 10–16 mm."""


def asks_inside(instruction: str, reference: Box) -> bool:
    """Whether ``instruction`` (mended) asks for something to go inside ``reference``: "in",
    "into", "inside (of)" or "within" right before its phrase ("… inside the blue can")."""
    phrase = re.escape((reference.phrase or reference.name).lower())
    pattern = rf"\b(?:in|into|inside|within)(?:\s+of)?\s+(?:the\s+|a\s+|an\s+)?{phrase}\b"
    return re.search(pattern, instruction.lower()) is not None


def footprint_m(points_base_m: np.ndarray) -> tuple[float, float]:
    """(shorter, longer) side in metres of the footprint of observed points (n, 3), base
    frame: the 5th–95th percentile range along x and y."""
    if len(points_base_m) == 0:
        return 0.0, 0.0
    lo, hi = np.percentile(points_base_m[:, :2], [5, 95], axis=0)
    sides = sorted(float(v) for v in hi - lo)
    return sides[0], sides[1]


def too_big_to_fit_inside(target_points_base_m: np.ndarray, reference_points_base_m: np.ndarray) -> str:
    """Why the target cannot be put inside the reference ("" when it can): its footprint's
    shorter side is longer than the reference's longer side ("put the plate inside the block").
    Asked only where the words put it inside the reference (:func:`asks_inside`), so that a
    misread of which object moves is not taken for an impossible request. Points: (n, 3), base frame."""
    if len(target_points_base_m) < 10 or len(reference_points_base_m) < 10:
        return ""
    t_short, _ = footprint_m(target_points_base_m)
    _, r_long = footprint_m(reference_points_base_m)
    if t_short <= r_long:
        return ""
    return f"it is at least {100 * t_short:.0f} cm across, and the other at most {100 * r_long:.0f} cm"


def lies_flat(reference_points_base_m: np.ndarray | None) -> bool:
    """Whether observed points (n, 3), base frame, lie flat on the table (:data:`FLAT_DESTINATION_M`)."""
    if reference_points_base_m is None or len(reference_points_base_m) == 0:
        return False
    return float(np.percentile(reference_points_base_m[:, 2], 90)) < FLAT_DESTINATION_M


def sweeps_reference(proposal: "Proposal") -> bool:
    """Whether the proposal's push goes on sweeping its destination: the instruction asks for a
    surface to be gone over ("wipe the stain with the sponge": :func:`~sadiff_core.language.lexicon.asks_to_cover`),
    the skill pushes, and the destination lies flat on the table (:func:`lies_flat`).

    The flow model has no wiping skill: it reads a wipe as a push (the paper's explanation) and
    pushes the sponge onto the stain's middle, covering a third to a half of it. The sweep's
    strokes (:mod:`sadiff_core.actions.sweep`) cover the rest."""
    return (
        SKILL_PRIMITIVES.get(proposal.skill) is SKILL_PRIMITIVES["pushing"]
        and asks_to_cover(proposal.instruction)
        and lies_flat(proposal.reference_points_base_m)
    )


def destination_evidence(reference_points_base_m: np.ndarray | None, odds: float) -> dict[str, float]:
    """What the destination says of a move: skill → odds multiplier ({} where there is none).

    "Move the puck to the target" and "put the block on the plate" say where an object goes,
    not how. A destination that lies flat on the table (:data:`FLAT_DESTINATION_M`) is slid
    onto, which is pushing; one that stands up from it (a plate, a basket, a block) is placed
    on or in. The multiplier ``odds`` goes to that skill; an explicit verb ("pick up the puck
    and drop it on the target") still outweighs it through the words (:func:`join_skill_evidence`).

    Args:
        reference_points_base_m: (n, 3) the destination's observed points, base frame (z up
            from the table), or None.
    """
    if reference_points_base_m is None or len(reference_points_base_m) == 0 or odds <= 1.0:
        return {}
    return {"pushing": odds} if lies_flat(reference_points_base_m) else {"pick_place": odds}


def join_skill_evidence(
    classifier: dict[str, float],
    words: dict[str, float],
    weight: float,
    floor: float = 0.0,
    scene: dict[str, float] | None = None,
) -> dict[str, float]:
    """The classifier's skill probabilities joined with the words' (a product of experts):
    p ∝ (p_classifier + floor) · m_scene · (p_words + ε)^weight, ε = 0.02; the classifier
    alone when ``words`` is empty. ``scene``: skill → multiplier from what the scene shows
    (:func:`destination_evidence`; absent skills 1).

    A floor > 0 keeps the classifier from vetoing a skill on its own, where the image can make
    it certain of the wrong skill (p ≈ 1) against an explicit verb ("push the coaster to …" on
    a scene unlike the training scenes)."""
    if scene:
        shown = {s: p * scene.get(s, 1.0) for s, p in classifier.items()}
        z = sum(shown.values())
        classifier = {s: p / z for s, p in shown.items()} if z > 0 else dict(classifier)
    if not words or weight <= 0:
        return dict(classifier)
    eps = 0.02
    logp = {s: np.log(max(p + floor, 1e-12)) + weight * np.log(words.get(s, 0.0) + eps) for s, p in classifier.items()}
    m = max(logp.values())
    z = sum(np.exp(v - m) for v in logp.values())
    return {s: float(np.exp(v - m) / z) for s, v in logp.items()}


def _normalised(instruction: str, objects: Sequence[DescribedObject]) -> str:
    """``instruction`` with typos and spelling mended, self-corrections read as meant, and
    without its asides and descriptions (:mod:`sadiff_core.language.asides`)."""
    from sadiff_core.language.asides import drop_asides, drop_descriptions, drop_polite_frames, drop_self_corrections
    from sadiff_core.language.normalize import normalise, scene_vocabulary

    vocab = scene_vocabulary(objects)
    text = drop_self_corrections(normalise(instruction, vocab))
    return drop_asides(drop_descriptions(drop_polite_frames(text)), vocab)


def _box_mask(obs: Observation, box: Box) -> np.ndarray:
    h, w = obs.depth_m.shape
    m = np.zeros((h, w), bool)
    x0, y0, x1, y1 = (int(round(v)) for v in box.xyxy_px)
    m[max(0, y0) : min(h, y1), max(0, x0) : min(w, x1)] = True
    return m
