"""The observed verdict of an executed plan (sadiff_core/outcome.py) and the closed loop built
on it (sadiff_core/eval/rollout.py): judged from camera frames alone, checked against the
simulator's own verdict."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sadiff_core.data.demo import record_demo
from sadiff_core.outcome import OutcomeConfig, observe_outcome
from sadiff_core.plan import PlanError
from sadiff_core.planner import Planner, PlannerConfig
from scenes.execute import execute
from scenes.registry import make_episode
from scenes.render import RenderConfig

CKPT = Path(__file__).resolve().parents[1] / "checkpoints" / "sadiff_flow"


@pytest.fixture(scope="module")
def planner():
    return Planner.from_checkpoint(CKPT)


def _plan(planner, ep, obs, flows=None, skill=None):
    return planner.plan(
        obs,
        ep.instruction,
        ep.layout.objects,
        robot=ep.robot,
        ik=ep.ik,
        q0=ep.q_cmd,
        grip0=ep.grip_cmd,
        config=PlannerConfig(n_samples=1, steps=4, seed=1, check_fit=False),
        flows_px=flows,
        skill=skill or (ep.task.skill if flows is not None else None),
    )


@pytest.mark.parametrize("task, seed", [("pick_block_plate", 3), ("open_drawer", 2)])
def test_the_verdict_from_the_camera_agrees_with_the_simulator(planner, task, seed):
    ep = make_episode(task, seed)
    with ep.renderer(RenderConfig()) as r:
        before = r.observe(ep.data)
        plan = _plan(planner, ep, before, record_demo(task, seed).flow_px[None])  # the oracle's own flow
        assert plan.feasible
        unchanged = observe_outcome(before, before, plan)
        res = execute(ep, plan.q_rad, plan.gripper_per_tick(ep.robot.finger_open_m))
        after = r.observe(ep.data)
    assert not unchanged.met and np.allclose(unchanged.observed_disp_m, 0.0)  # nothing moved: not met
    seen = observe_outcome(before, after, plan)
    assert res.success, "the oracle's flow should succeed on this seed"
    assert seen.met, seen.reason
    assert np.linalg.norm(seen.observed_disp_m) > 0.05  # the object (or part) moved by centimetres
    assert seen.judged and seen.reason


def test_outcome_config_rejects_nonsense():
    with pytest.raises(ValueError, match="open_progress"):
        OutcomeConfig(open_progress=0.0)
    with pytest.raises(ValueError, match="place_tol_m"):
        OutcomeConfig(place_tol_m=-1)


def test_a_closed_loop_rollout_reports_each_attempt():
    from sadiff_core.eval.rollout import RolloutSpec, run_rollout

    rec = run_rollout(
        RolloutSpec(
            task="push_puck", seed=500003, variant="train", checkpoint=str(CKPT), n_samples=2, steps=4, replans=2
        )
    )
    assert not rec["error"], rec.get("traceback")
    assert 1 <= len(rec["attempts"]) <= 3
    assert all("observed" in a or not a["feasible"] for a in rec["attempts"])
    last = rec["attempts"][-1]
    if len(rec["attempts"]) < 3 and last.get("observed"):
        assert last["observed"]["met"]  # the loop stops only when the goal is seen met (or out of attempts)
    assert isinstance(rec["success_single_shot"], bool) and isinstance(rec["success"], bool)


def test_a_first_frame_that_misses_the_target_fails_single_shot_and_the_loop_looks_again():
    from sadiff_core.eval.rollout import RolloutSpec, run_rollout

    # On this development seed the observed detector misses the drawer in the first frame.
    spec = dict(task="open_drawer", seed=500000, variant="train", checkpoint=str(CKPT), n_samples=2, steps=4)
    single = run_rollout(RolloutSpec(**spec, perception="observed", looks=1))
    assert "not among the observation's segmentation labels" in single["problems"][0], single["problems"]
    assert not single["success"] and not single["attempts"]
    closed = run_rollout(RolloutSpec(**spec, perception="observed", replans=2, diagnose=True, looks=1))
    assert not closed["error"], closed.get("traceback")
    first, second = closed["attempts"][:2]
    assert "refused" in first and not first["feasible"] and second["skill"] == "slide_opening"
    assert closed["success_single_shot"] is False and closed["failure"]["stage"] == "detection"
    assert closed["skill"] == "slide_opening"  # the record's skill is the first plan made


def test_where_the_first_frame_misses_the_target_the_robot_looks_again_before_its_first_plan():
    from sadiff_core.eval.rollout import RolloutSpec, run_rollout

    spec = dict(task="open_drawer", seed=500000, variant="train", checkpoint=str(CKPT), n_samples=2, steps=4)
    looked = run_rollout(RolloutSpec(**spec, perception="observed", looks=3))
    assert not looked["error"], looked.get("traceback")
    assert looked["looks"] == 2 and looked["skill"] == "slide_opening" and looked["executed"]
    assert [a["attempt"] for a in looked["attempts"]] == [0]  # one plan: still single shot


def test_a_failed_rollout_is_assigned_its_stage_with_a_camera_strip(tmp_path):
    from sadiff_core.eval.failures import STAGES, failure_table
    from sadiff_core.eval.rollout import RolloutSpec, run_rollout

    # A development seed whose first plan fails (the push stops off its goal).
    rec = run_rollout(
        RolloutSpec(
            task="push_book",
            seed=500010,
            variant="train",
            checkpoint=str(CKPT),
            diagnose=True,
            strips_dir=str(tmp_path),
        )
    )
    assert not rec["error"], rec.get("traceback")
    assert not rec["success_single_shot"]
    f = rec["failure"]
    assert f["stage"] in STAGES and f["why"]
    assert Path(f["strip"]).is_file() and Path(f["strip"]).stat().st_size > 1000
    assert failure_table([rec]) == {"pushing": {f["stage"]: 1}}


def test_a_plan_read_as_another_skill_fails_at_the_skill_stage(planner):
    from sadiff_core.eval.failures import diagnose

    ep = make_episode("pick_block_plate", 3)
    with ep.renderer(RenderConfig()) as r:
        obs = r.observe(ep.data)
    plan = _plan(planner, ep, obs, skill="pushing")
    got = diagnose(ep, plan, None, expected_skill="pick_place", expected_target=ep.layout.target)
    assert got["stage"] == "skill" and "pushing" in got["why"]
    got = diagnose(ep, plan, None, expected_skill="pick_place", expected_target="plate")
    assert got["stage"] == "detection"


def test_the_observed_detector_errs_as_stated():
    """The box noise gives a median IoU of 0.85 (10 % under 0.8) and misses about 2 % of objects."""
    from sadiff_core.eval.observed_perception import ObservedPerceptionConfig, noisy_box
    from sadiff_core.perception.boxes import Box

    def iou(a, b):
        x0, y0 = max(a[0], b[0]), max(a[1], b[1])
        x1, y1 = min(a[2], b[2]), min(a[3], b[3])
        inter = max(0.0, x1 - x0) * max(0.0, y1 - y0)
        return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)

    rng = np.random.default_rng(0)
    cfg = ObservedPerceptionConfig()
    ious = []
    for _ in range(3000):
        w, h = rng.uniform(10, 40, 2)
        box = Box("x", (40.0, 40.0, 40.0 + w, 40.0 + h))
        ious.append(iou(box.xyxy_px, noisy_box(box, rng, cfg.box_sigma, 128, 128).xyxy_px))
    assert 0.83 <= np.median(ious) <= 0.87
    with pytest.raises(ValueError, match="miss_rate"):
        ObservedPerceptionConfig(miss_rate=1.0)


def test_an_observed_frame_has_depth_masks_inside_noisy_boxes():
    from sadiff_core.eval.observed_perception import observed_view

    ep = make_episode("push_puck", 2)
    with ep.renderer(RenderConfig()) as r:
        truth = r.observe(ep.data)
    seen = observed_view(truth, ep.layout.objects, np.random.default_rng(1))
    assert set(seen.object_names) <= set(truth.object_names) and seen.object_names
    for name in seen.object_names:
        m, t = seen.mask(name), truth.mask(name)
        if name in ("goal",):  # a flat marker keeps its whole (noisy) box
            continue
        overlap = (m & t).sum() / max(1, t.sum())
        assert overlap > 0.5, f"{name}: the depth mask covers {overlap:.0%} of the object"


def test_a_part_that_does_not_give_is_tried_as_the_other_kind(planner):
    """A sliding door read as hinged (a neutral "open the cabinet's door" leaves it to the
    image, which sees the fixture's back) does not move when swung: the re-plan slides it."""
    import dataclasses

    from sadiff_core.outcome import replan_skill

    ep = make_episode("open_sliding_door", 500000)
    with ep.renderer(RenderConfig()) as r:
        before = r.observe(ep.data)
        swung = _plan(planner, ep, before, skill="hinge_opening")
        execute(ep, swung.q_rad, swung.gripper_per_tick(ep.robot.finger_open_m))
        after = r.observe(ep.data)
        stuck = observe_outcome(before, after, swung)
        assert not stuck.met and np.linalg.norm(stuck.observed_disp_m) < OutcomeConfig().moved_m
        assert replan_skill([swung], stuck, skill_given=True) is None  # a skill the operator gave is kept
        assert replan_skill([swung], stuck, skill_given=False) == "slide_opening"
        slid = _plan(planner, ep, after, skill="slide_opening")
        res = execute(ep, slid.q_rad, slid.gripper_per_tick(ep.robot.finger_open_m))
        seen = observe_outcome(after, r.observe(ep.data), slid)
    assert res.success and seen.met, seen.reason
    assert replan_skill([swung, slid], stuck, skill_given=False) is None  # each kind is tried once
    moved = dataclasses.replace(stuck, observed_disp_m=np.array([0.05, 0.0, 0.0]))
    assert replan_skill([swung], moved, skill_given=False) is None  # a part that gave is read again
    # Swung where it looked sliding: the other kind. Swung where it looked hinged: a miss, swung again.
    assert replan_skill([dataclasses.replace(swung, p_sliding=0.97)], stuck, skill_given=False) == "slide_opening"
    assert replan_skill([dataclasses.replace(swung, p_sliding=0.03)], stuck, skill_given=False) is None
    with pytest.raises(PlanError, match="p_sliding"):
        dataclasses.replace(swung, p_sliding=1.5)
