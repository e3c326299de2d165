"""One evaluation rollout: build the scene, plan from what the camera sees, execute, judge.

The pipeline gets only what a real robot would — the rendered RGB-D frame with its
calibration, the instruction, and the detector's output — through
:meth:`sadiff_core.planner.Planner.plan`. The simulator's state is read only to judge success.
"""

from __future__ import annotations

import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from sadiff_core.model.config import PLAN_SAMPLER, PLAN_STEPS

__all__ = ["RolloutSpec", "run_rollout", "reached_reference", "cached_planner"]


@dataclass(frozen=True)
class RolloutSpec:
    """What to roll out.

    Attributes:
        task, seed, variant: the episode. instruction: None = the episode's own.
        judge_skill: the skill whose intent decides success ("" = the task's own predicate); the
            adaptation setting instructs another skill in the scene, judged by
            :func:`reached_reference`.
        checkpoint: the flow model. flows: "model" or "ground_truth" (the oracle's flow for this
            seed through the same lifting and execution: an upper bound on the flow stage).
        lam, use_prior: the prior. n_samples, steps, sampler: sampling. label: the row this rollout counts in.
        skill: force this skill ("" = the classifier's); a model without skill tokens has no
            classifier, and its ablation rollouts are given the task's own skill.
        replans: after a plan whose goal is not seen met, plan again from the new observation,
            up to this many times (0 = single shot, the paper's protocol).
        diagnose: where the first plan fails, assign the failure its stage
            (:func:`sadiff_core.eval.failures.diagnose`, record key ``failure``); strips_dir: also
            save a strip of its camera frames there ("" = none).
        perception: "privileged" (boxes and masks from the segmentation render) or "observed"
            (a detector's noisy boxes and masks from depth:
            :mod:`sadiff_core.eval.observed_perception`), for every frame the planner sees.
        template: an instruction template over the episode's object phrases
            (:mod:`sadiff_core.language.placeholders`), filled for the episode; overrides
            ``instruction``.
        looks: where a named object is not detected in the first frame, the robot takes
            another, up to this many frames in all, before its first plan. A detector's misses
            flicker from frame to frame (``--perception observed`` draws them afresh in each
            frame); an object hidden from the camera stays hidden, and its plan is refused as
            before. Nothing has moved, so the first plan is still single shot.
    """

    task: str
    seed: int
    variant: str
    checkpoint: str
    instruction: str | None = None
    judge_skill: str = ""
    flows: str = "model"
    lam: float = 1.0
    use_prior: bool = True
    n_samples: int = 4
    steps: int = PLAN_STEPS
    sampler: str = PLAN_SAMPLER
    label: str = ""
    skill: str = ""
    template: str = ""
    replans: int = 0
    diagnose: bool = False
    strips_dir: str = ""
    perception: str = "privileged"
    looks: int = 3


_PLANNERS: dict[str, object] = {}


def cached_planner(checkpoint: str):
    """The planner of ``checkpoint``, loaded once per process."""
    from sadiff_core.planner import Planner

    if checkpoint not in _PLANNERS:
        _PLANNERS[checkpoint] = Planner.from_checkpoint(checkpoint)
    return _PLANNERS[checkpoint]


PUSH_CONTACT_M = 0.02
"""An adapted push succeeds with the target's edge within this of the reference's footprint."""
PUSH_MAX_LIFT_M = 0.01
"""… and the target never lifted more than this (the pushing tasks' own limit)."""


def reached_reference(
    ep, target_name: str, reference_name: str, skill: str = "pick_place", max_lift_m: float = 0.0
) -> bool:
    """Adaptation's success, by the intent of the instructed ``skill``:

    - pick_place: the target ends resting, let go, over the reference object's footprint;
    - pushing: the target ends resting, let go, against the reference — its centre within its
      own radius + :data:`PUSH_CONTACT_M` of the footprint (a pushed block stops at a plate's
      rim, a pushed cup at the bowl's wall) — and ``max_lift_m``, the largest rise of its centre
      during the run, stayed within :data:`PUSH_MAX_LIFT_M`.
    """
    from scenes.tasks.common import held, resting
    from scenes.tasks.pick_place import PickPlaceTask

    tgt, ref = ep.objects[target_name], ep.objects[reference_name]
    settled = resting(ep, tgt.body) and not held(ep, tgt.body)
    if skill == "pushing":
        reach = max(tgt.size_m[0], tgt.size_m[1]) + PUSH_CONTACT_M
        return bool(
            settled and max_lift_m <= PUSH_MAX_LIFT_M and PickPlaceTask.inside_footprint(ep, tgt, ref, inset_m=-reach)
        )
    if skill != "pick_place":
        raise ValueError(f"adaptation is judged for pick_place or pushing, got {skill!r}")
    return bool(settled and PickPlaceTask.inside_footprint(ep, tgt, ref, inset_m=0.0))


def run_rollout(spec: RolloutSpec) -> dict:
    """Run ``spec``; returns a JSON-ready record (never raises: errors are failures with a reason).

    With ``spec.replans`` > 0 the loop is closed: after each executed plan the camera observes
    again and :func:`sadiff_core.outcome.judge_attempt` judges from the frames alone
    whether the goal is met; where it is not, the planner plans again from the new frame (a new
    sampling seed), up to ``replans`` times. ``success`` is the task's verdict at the end;
    ``success_single_shot`` the verdict after the first plan (the paper's protocol), read
    for the record only; ``attempts`` holds each plan's observed verdict. Where a named object
    is not detected in the first frame, the robot looks again before it plans, up to
    ``spec.looks`` frames (``looks``: how many it took); a first plan refused after them counts
    as a failed single shot, and the closed loop then looks again as one of its attempts.
    """
    from sadiff_core.actions import ActionConfig
    from sadiff_core.lifting.lift import LiftSettings
    from sadiff_core.outcome import REPLAN_SEED_STRIDE, judge_attempt, replan_actions, replan_skill, undoes
    from sadiff_core.perception.detect import DetectionError
    from sadiff_core.planner import PlannerConfig, PlanningError
    from scenes.execute import execute
    from scenes.registry import make_episode
    from scenes.render import RenderConfig

    rec = {
        **asdict(spec),
        "success": False,
        "feasible": False,
        "executed": False,
        "skill": "",
        "problems": [],
        "error": "",
        "timings_s": {},
        "exec_wall_s": 0.0,
        "exec_sim_s": 0.0,
        "attempts": [],
        "looks": 1,
    }
    t_all = time.perf_counter()
    try:
        ep = make_episode(spec.task, spec.seed, spec.variant)
        if spec.template:
            from sadiff_core.language.placeholders import fill

            instruction = fill(spec.template, ep).text
        else:
            instruction = spec.instruction or ep.instruction
        rec["instruction_used"] = instruction
        flows, skill = None, None
        if spec.flows == "ground_truth":
            from sadiff_core.data.demo import record_demo

            demo = record_demo(spec.task, spec.seed, spec.variant)
            flows, skill = demo.flow_px[None], ep.task.skill
        elif spec.flows != "model":
            raise ValueError(f"flows must be 'model' or 'ground_truth', got {spec.flows!r}")
        planner = cached_planner(spec.checkpoint)
        max_lift_m = 0.0
        first_plan, first_run = None, None  # the first plan and its (execution, frame), for the failure report
        view = _perceiver(spec, ep)
        outcome = None  # the last executed plan's observed verdict
        first_run_plan, actions = None, ActionConfig()  # the first executed plan; the next plan's motion settings
        executed: list = []  # the executed plans, in order
        switched = ""  # the other opening skill, where a part did not give to the one read
        with ep.renderer(RenderConfig(width_px=128, height_px=128)) as r:
            obs = start = view(r.observe(ep.data))
            for attempt in range(1 + spec.replans):
                # No scope check: the tables measure every instruction, unseen skills too.
                cfg = PlannerConfig(
                    n_samples=spec.n_samples,
                    steps=spec.steps,
                    sampler=spec.sampler,
                    seed=spec.seed + REPLAN_SEED_STRIDE * attempt,
                    check_fit=False,
                    lift=LiftSettings(lam=spec.lam, use_prior=spec.use_prior),
                    actions=actions,
                )
                t_plan = time.perf_counter()
                try:
                    for look in range(spec.looks if attempt == 0 else 1):
                        try:
                            plan = planner.plan(
                                obs,
                                instruction,
                                ep.layout.objects,
                                robot=ep.robot,
                                ik=ep.ik,
                                q0=ep.q_cmd,
                                grip0=ep.grip_cmd,
                                scene={"task": spec.task, "seed": spec.seed, "variant": spec.variant},
                                config=cfg,
                                flows_px=flows if attempt == 0 else None,
                                skill=skill or spec.skill or switched or None,
                                earlier=start if attempt > 0 else None,
                            )
                            break
                        except DetectionError:
                            if attempt > 0 or look + 1 >= spec.looks:
                                raise
                            obs = start = view(r.observe(ep.data))  # nothing has moved: look again
                            rec["looks"] = look + 2
                except (PlanningError, DetectionError) as e:
                    missed = attempt == 0 and spec.replans > 0 and isinstance(e, DetectionError)
                    if attempt == 0 and not missed:
                        raise
                    rec["attempts"].append({"attempt": attempt, "feasible": False, "refused": str(e)})
                    if missed:  # a named object not detected: the loop looks again (a fresh frame)
                        _refused(rec, spec, ep, e)
                        obs = start = view(r.observe(ep.data))
                        continue
                    break  # a re-plan the new frame does not allow: the last plan's outcome stands
                step = {
                    "attempt": attempt,
                    "skill": plan.skill,
                    "feasible": plan.feasible,
                    "planning_s": time.perf_counter() - t_plan,
                    **({"switched_from": executed[-1].skill} if switched and plan.skill == switched else {}),
                }
                if outcome is not None and undoes(outcome, plan):
                    rec["attempts"].append({**step, "refused": "the new plan would move the opened part back"})
                    break  # the last plan's outcome stands
                if first_plan is None:  # the first plan made (after a frame that missed an object, the second)
                    first_plan = plan
                    rec.update(
                        skill=plan.skill,
                        skill_probs=plan.skill_probs,
                        feasible=plan.feasible,
                        problems=plan.problems,
                        timings_s=plan.timings_s,
                        plan_id=plan.id,
                        target=plan.target,
                    )
                if not plan.feasible:
                    rec["attempts"].append({**step, "problems": plan.problems})
                    if attempt == 0 and spec.replans == 0:
                        break
                    continue  # another seed may sample a feasible plan
                res = execute(
                    ep,
                    plan.q_rad,
                    plan.gripper_per_tick(ep.robot.finger_open_m),
                    record_every=5 if (spec.judge_skill or spec.diagnose) else 0,
                )
                rec.update(
                    executed=True,
                    exec_wall_s=rec["exec_wall_s"] + res.wall_s,
                    exec_sim_s=rec["exec_sim_s"] + res.sim_time_s,
                    progress={
                        k: (float(v) if isinstance(v, (int, float, np.number, np.bool_)) else v)
                        for k, v in res.progress.items()
                    },
                )
                if spec.judge_skill:
                    body = ep.model.body(ep.objects[plan.target].body).id
                    max_lift_m = max(max_lift_m, float(np.max(res.body_poses[:, body, 2]) - res.body_poses[0, body, 2]))
                    rec["progress"]["max_lift_m"] = max_lift_m
                    success = _adapted(ep, plan, spec.judge_skill, max_lift_m)
                else:
                    success = bool(res.success)
                rec["success"] = success
                if attempt == 0:
                    rec["success_single_shot"] = success
                    first_run = (res, obs)
                before, obs = obs, view(r.observe(ep.data))
                first_run_plan = first_run_plan or plan
                executed.append(plan)
                outcome = judge_attempt(start, before, obs, first_run_plan, plan)
                rec["attempts"].append(
                    {
                        **step,
                        "observed": outcome.to_dict(),
                        "task_verdict": success,
                        "continued_turn": actions.hinge_turn is not None,
                    }
                )
                if outcome.met or not outcome.judged:
                    break
                actions = replan_actions(start, obs, first_run_plan, outcome, ActionConfig())
                switched = replan_skill(executed, outcome, skill_given=bool(skill or spec.skill)) or switched
        rec.setdefault("success_single_shot", False)
        if spec.diagnose and not rec["success_single_shot"] and "failure" not in rec:
            _report_failure(rec, spec, ep, first_plan, first_run)
    except (PlanningError, DetectionError) as e:  # refused (a skill that cannot move it, an object not seen)
        _refused(rec, spec, ep, e)
    except Exception as e:  # a failed rollout is a data point, not a crash of the benchmark
        rec["error"] = f"{type(e).__name__}: {e}"
        rec["traceback"] = traceback.format_exc(limit=4)
        rec["success_single_shot"] = False
    rec["wall_s"] = time.perf_counter() - t_all
    return rec


def _refused(rec: dict, spec: RolloutSpec, ep, e: Exception) -> None:
    """Record a first plan refused (a skill that cannot move it, an object not seen): its
    problem, the skill read, and with ``spec.diagnose`` its failure stage."""
    rec.update(problems=[str(e)], skill=getattr(e, "skill", ""), skill_probs=getattr(e, "skill_probs", {}))
    rec["success_single_shot"] = False
    if spec.diagnose:
        want = spec.judge_skill or ep.task.skill
        stage = "skill" if rec["skill"] and rec["skill"] != want else "detection"
        rec["failure"] = {"stage": stage, "why": str(e)}
        rec["expected_skill"] = want


def _perceiver(spec: RolloutSpec, ep):
    """frame → the frame as the planner perceives it under ``spec.perception``."""
    if spec.perception == "privileged":
        return lambda obs: obs
    if spec.perception != "observed":
        raise ValueError(f"perception must be 'privileged' or 'observed', got {spec.perception!r}")
    import zlib

    from sadiff_core.eval.observed_perception import observed_view

    # Per rollout (seed and task): a detector's misses are independent from scene to scene.
    rng = np.random.default_rng([spec.seed, zlib.crc32(spec.task.encode())])
    return lambda obs: observed_view(obs, ep.layout.objects, rng)


def _report_failure(rec: dict, spec: RolloutSpec, ep, plan, run) -> None:
    """Put the first plan's failure stage (and its camera strip) into ``rec``; ``run`` is its
    (execution, camera frame), None where it did not run."""
    from sadiff_core.eval.failures import camera_strip, diagnose

    res, obs = run if run is not None else (None, None)
    want = spec.judge_skill or ep.task.skill
    target = plan.target if spec.judge_skill else ep.layout.target
    rec["expected_skill"] = want
    rec["failure"] = diagnose(
        ep,
        plan,
        res,
        expected_skill=want,
        expected_target=target,
        K=None if obs is None else obs.K,
        T_base_cam=None if obs is None else obs.T_base_cam,
    )
    if spec.strips_dir and res is not None:
        path = camera_strip(ep, res, plan, Path(spec.strips_dir) / f"{spec.task}_{spec.seed}.png")
        rec["failure"]["strip"] = None if path is None else str(path)


def _adapted(ep, plan, judge_skill: str, max_lift_m: float) -> bool:
    """Adaptation's verdict for the plan's target against the scene's other task object."""
    others = [b["name"] for b in plan.boxes if b["name"] != plan.target]
    ref = next((o.name for o in ep.layout.objects if o.role != "distractor" and o.name != plan.target), None)
    ref = others[0] if others else ref
    return bool(ref is not None and reached_reference(ep, plan.target, ref, judge_skill, max_lift_m))
