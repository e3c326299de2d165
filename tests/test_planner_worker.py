"""A planning worker as a real process: a scene request comes back as a valid plan the
executors' gate accepts; bad requests come back as errors saying why, and it keeps serving."""

from __future__ import annotations

import json

import pytest
from remote_helpers import free_port, start_planner, stop, wait_for

from sadiff_core.remote.planner_worker import PlannerClient, PlanRequest, RemotePlanningError
from sadiff_core.remote.safety import SafetyGate
from sadiff_core.remote.zenoh_config import ZenohConfig
from scenes.registry import make_episode


@pytest.fixture(scope="module")
def worker():
    port = free_port()
    session = ZenohConfig.loopback(port, listen=True).open()
    client = PlannerClient(session)
    proc = start_planner("w1", port, "--threads", "2")
    try:
        wait_for(lambda: "w1" in client.workers(), 90, "the worker's token")
        yield session, client
    finally:
        out = stop(proc)
        client.close()
        session.close()
        assert "Traceback" not in out, out


def test_a_scene_request_returns_a_plan_the_gate_accepts(worker):
    _, client = worker
    ep = make_episode("pick_block_plate", 7)
    plan, name = client.plan(
        PlanRequest(
            ep.instruction, scene={"task": "pick_block_plate", "seed": 7, "variant": "train"}, n_samples=2, steps=6
        )
    )
    assert name == "w1" and plan.skill == "pick_place" and plan.scene["seed"] == 7 and plan.feasible
    assert SafetyGate("panda").check(plan, current_q=ep.q_cmd) == []


@pytest.mark.parametrize(
    "payload, says",
    [
        (b"not json", "not JSON"),
        (json.dumps({"instruction": "", "scene": {"task": "push_puck", "seed": 0}}).encode(), "instruction is empty"),
        (
            json.dumps({"instruction": "x", "scene": {"task": "push_puck", "seed": 0}, "bogus": 1}).encode(),
            "unknown request fields",
        ),
        (json.dumps({"instruction": "push it", "scene": {"task": "no_such_task", "seed": 0}}).encode(), "no_such_task"),
        (
            json.dumps(
                {"instruction": "pick up the purple banana", "scene": {"task": "pick_block_plate", "seed": 0}}
            ).encode(),
            "purple banana",
        ),
        (
            json.dumps(
                {"instruction": "look at the blue block", "scene": {"task": "pick_block_plate", "seed": 0}}
            ).encode(),
            "asks for nothing the skills do",
        ),
    ],
)
def test_bad_requests_are_answered_with_the_reason(worker, payload, says):
    session, client = worker
    replies = list(session.get("sadiff/planners/w1/plan", payload=payload, timeout=60))
    assert len(replies) == 1 and replies[0].err is not None
    assert says in json.loads(replies[0].err.payload.to_bytes())["error"]


def test_the_client_raises_the_workers_reason(worker):
    _, client = worker
    with pytest.raises(RemotePlanningError, match="purple banana"):
        client.plan(PlanRequest("pick up the purple banana", scene={"task": "pick_block_plate", "seed": 0}))
    with pytest.raises(ValueError, match="exactly one observation"):
        PlanRequest("pick up the block")
    with pytest.raises(ValueError, match="plan it on this machine"):
        PlanRequest("pick up the block", observation_zip=bytes(13 * 2**20))
