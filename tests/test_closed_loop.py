"""The closed loop: the turn a hinged part was seen to make (sadiff_core/outcome.py), and the
studio's *Run until seen done* (app/closed_loop.py) on real MuJoCo scenes."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from test_outcome import CKPT, _plan

from app.config import StudioConfig
from app.gl_thread import GLThread
from app.session import Session
from sadiff_core.data.demo import record_demo
from sadiff_core.lifting.lift import LiftSettings
from sadiff_core.outcome import seen_turn
from sadiff_core.plan import Plan, PlanError
from sadiff_core.planner import Planner, PlannerConfig, PlanningError
from scenes.registry import make_episode
from scenes.render import RenderConfig
from scenes.tasks.articulated import joint_line


@pytest.fixture(scope="module")
def gl():
    thread = GLThread()
    yield thread
    thread.close()


def test_the_turn_of_a_door_is_read_from_two_frames():
    ep = make_episode("open_cabinet_door", 500002)
    part = ep.objects["part"]
    lo, hi = ep.joint_range(part.joint)
    anchor, axis = joint_line(ep, part.joint)
    with ep.renderer(RenderConfig()) as r:
        before = r.observe(ep.data)
        plan = _plan(Planner.from_checkpoint(CKPT), ep, before, record_demo("open_cabinet_door", 500002).flow_px[None])
        turned = 0.35 * (hi - lo)
        ep.data.qpos[ep.model.joint(part.joint).qposadr[0]] = lo + turned
        mujoco.mj_forward(ep.model, ep.data)
        after = r.observe(ep.data)
    p, signed, angle = seen_turn(before, after, plan)
    assert angle == pytest.approx(turned, abs=0.15)
    off = p - anchor
    assert np.linalg.norm(off - (off @ axis) * axis) < 0.04  # on the door's own hinge line
    assert signed @ axis > 0.99  # about the joint's axis, the way it opens
    assert seen_turn(before, before, plan)[2] == pytest.approx(0.0, abs=0.02)


def test_a_plans_attempt_is_checked_and_round_trips():
    from test_plan_actions import _plan

    a = {"index": 2, "max": 4, "previous": [{"plan_id": "ab", "met": False, "reason": "moved 40 %"}]}
    plan = _plan(attempt=a)
    back = Plan.from_json(plan.to_json())
    assert back.attempt == a and back.attempt_label == "attempt 2 of up to 4"
    assert _plan().attempt_label == ""
    with pytest.raises(PlanError, match="attempt"):
        _plan(attempt={"index": 5, "max": 4})


def test_run_until_seen_done_re_plans_from_the_camera_and_lists_each_attempt(gl):
    s = Session(StudioConfig(model_px=128, display_px=128), gl)
    ep = s.load("push_puck", 41, "train")
    # Without the prior a push's flow lifts poorly (12 % succeed): the first plan is not seen done.
    cfg = PlannerConfig(n_samples=1, steps=4, seed=3, lift=LiftSettings(use_prior=False))
    s.plan_instruction(ep.instruction, cfg)
    first = s.plan
    with pytest.raises(PlanningError, match="0…5"):
        s.run_closed_loop(9)
    attempts = s.run_closed_loop(2)
    assert attempts[0].plan is first and attempts[0].outcome is not None
    assert 2 <= len(attempts) <= 3 and not attempts[0].met
    for k, a in enumerate(attempts[1:], start=2):
        assert a.index == k
        if a.plan is not None:
            assert a.plan.attempt["index"] == k and a.plan.attempt["max"] == 3
            assert [p["reason"] for p in a.plan.attempt["previous"]] == [b.outcome.reason for b in attempts[: k - 1]]
    ran = [a for a in attempts if a.outcome is not None]
    assert ran[0].frames[0] == 0 and all(x.frames[1] == y.frames[0] for x, y in zip(ran, ran[1:]))
    assert ran[-1].frames[1] == len(s.playback.body_poses)  # every attempt on one timeline
    assert s.plan is ran[-1].plan and s.attempts == attempts
    if ran[-1] is not attempts[0]:
        assert s.plan.attempt_label.startswith(f"attempt {ran[-1].index} of up to 3")
    s.resolve_motion()  # tuning the shown plan: the attempts no longer match it
    assert s.attempts == [] and s.playback is None


def test_run_until_seen_done_judges_an_opening_over_the_whole_loop(gl):
    """An opening is judged from the frame the first plan was made from (not the last one's)."""
    s = Session(StudioConfig(model_px=128, display_px=128), gl)
    ep = s.load("open_drawer", 7, "train")
    s.plan_instruction(ep.instruction, PlannerConfig(n_samples=1, steps=4, seed=2))
    attempts = s.run_closed_loop(1)
    assert 1 <= len(attempts) <= 2 and attempts[0].outcome is not None
    assert "of the intended way" in attempts[0].outcome.reason
