"""The executors' safety gate: a smooth plan passes, and each rule rejects what it should."""

from __future__ import annotations

import json
from datetime import datetime, timedelta

import numpy as np
import pytest
from remote_helpers import smooth_plan

from robot.robots import robot_config
from sadiff_core.remote.safety import RULES, SafetyConfig, SafetyGate


@pytest.fixture(scope="module")
def gate() -> SafetyGate:
    return SafetyGate("panda")


@pytest.fixture()
def plan():
    return smooth_plan()


def _rules(violations) -> set[str]:
    return {v.rule for v in violations}


def test_a_smooth_plan_passes(gate, plan):
    assert gate.check(plan, current_q=plan.q_rad[0]) == []
    parsed, v = gate.parse(plan.to_json().encode())
    assert v == [] and parsed.id == plan.id


@pytest.mark.parametrize(
    "payload, says",
    [
        (b"\xff\xfe not text", "not JSON text"),
        (b'{"format": ', "not JSON text"),
        (b"[1, 2, 3]", "must be a JSON object"),
    ],
)
def test_schema_rejects_what_is_not_a_plan(gate, payload, says):
    p, v = gate.parse(payload)
    assert p is None and _rules(v) == {"schema"} and says in v[0].reason


def test_schema_rejects_another_version_nan_and_oversized(gate, plan):
    d = plan.to_dict()
    _, v = gate.parse(json.dumps({**d, "version": 99}).encode())
    assert "version 99 is not supported" in v[0].reason
    text = plan.to_json().replace('"lam":1.0', '"lam":NaN')
    _, v = gate.parse(text.encode())
    assert _rules(v) == {"schema"} and "NaN" in v[0].reason
    d["q_rad"][3][2] = float("inf")
    _, v = gate.parse(json.dumps(d).encode())  # json writes Infinity, which the gate refuses to read
    assert _rules(v) == {"schema"}
    small = SafetyGate("panda", SafetyConfig(max_payload_bytes=1000))
    _, v = small.parse(plan.to_json().encode())
    assert "at most 1,000 are accepted" in v[0].reason


def test_robot_rule_rejects_another_arms_plan(plan):
    v = SafetyGate("ur10").check(plan)
    assert _rules(v) == {"robot"} and "'panda'" in v[0].reason


def test_timing_rule_rejects_another_tick_and_an_infeasible_plan(gate, plan):
    plan.dt_s = 0.02
    assert "timing" in _rules(gate.check(plan))
    plan.dt_s, plan.feasible, plan.problems = 0.01, False, ["the IK does not reach the handle"]
    v = gate.check(plan)
    assert "timing" in _rules(v) and "does not reach the handle" in str(v)


def test_age_rule_rejects_old_and_future_plans(gate, plan):
    now = datetime.fromisoformat(plan.created_utc)
    assert "age" in _rules(gate.check(plan, now=now + timedelta(seconds=601)))
    assert "age" in _rules(gate.check(plan, now=now - timedelta(seconds=60)))
    assert "age" not in _rules(gate.check(plan, now=now + timedelta(seconds=30)))


def test_start_rule_rejects_a_plan_that_starts_elsewhere(gate, plan):
    v = gate.check(plan, current_q=plan.q_rad[0] + np.r_[0, 0.2, np.zeros(5)])
    assert _rules(v) == {"start"} and "panda_joint2" in v[0].reason


def test_position_rule(gate, plan):
    hi = gate.ik.q_upper[3]
    plan.q_rad[:, 3] = np.minimum(plan.q_rad[:, 3] + 4.0, hi + 0.05)  # past joint 4's upper limit
    assert "position" in _rules(gate.check(plan))


def test_velocity_and_acceleration_rules(gate, plan):
    v_max = robot_config("panda").max_vel_rad_s[0]
    fast = plan.q_rad.copy()
    fast[100:, 0] += (np.arange(len(fast) - 100) + 1) * 1.2 * v_max * plan.dt_s  # 1.2 × the limit from tick 100
    fast[:, 0] = np.clip(fast[:, 0], gate.ik.q_lower[0], gate.ik.q_upper[0])
    plan.q_rad = fast
    v = gate.check(plan)
    assert {"velocity", "acceleration"} <= _rules(v)
    step = smooth_plan()
    step.q_rad[100:, 1] += 0.004  # a 4 mrad step: 40 rad/s² for one tick, within the speed limit
    v = gate.check(step)
    assert _rules(v) == {"acceleration"} and "panda_joint2" in v[0].reason


def test_workspace_rule(plan):
    tight = SafetyGate("panda", SafetyConfig(workspace_max_m=(1.0, 0.8, 0.3)))
    v = tight.check(plan)
    assert _rules(v) == {"workspace"} and "outside the workspace" in v[0].reason


def test_collision_rule_finds_the_arm_in_the_table(gate, plan):
    ik = gate.ik
    low = ik.q_rest.copy()
    low[1], low[3] = 1.0, -1.5  # shoulder far forward: the hand goes below the table top
    assert ik.fk(low)[2, 3] < -0.02
    s = np.linspace(0, 1, len(plan.q_rad))[:, None]
    bump = 10 * s**3 - 15 * s**4 + 6 * s**5
    plan.q_rad = plan.q_rad[0] + bump * (low - plan.q_rad[0])
    v = SafetyGate(
        "panda", SafetyConfig(workspace_min_m=(-2, -2, -2), velocity_margin=10, acceleration_margin=10)
    ).check(plan)
    assert _rules(v) == {"collision"} and "table" in v[0].reason


def test_every_rule_is_documented():
    from sadiff_core.remote import safety

    for rule in RULES:
        assert f"| {rule} |" in safety.__doc__
