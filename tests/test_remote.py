"""Zenoh executors as real processes on 127.0.0.1: round trip, duplicates, malformed input,
a kill mid-plan and a restart. Each test bounds its waits and stops its processes."""

from __future__ import annotations

import json
import signal

import pytest
from remote_helpers import free_port, smooth_plan, start_executor, stop, wait_for

from sadiff_core.remote.client import ExecutorClient
from sadiff_core.remote.zenoh_config import ZenohConfig


@pytest.fixture()
def hub():
    """The test's own session listening on a free loopback port, and a client on it."""
    port = free_port()
    session = ZenohConfig.loopback(port, listen=True).open()
    client = ExecutorClient(session)
    yield port, client
    client.close()
    session.close()


@pytest.fixture()
def executor(hub, tmp_path):
    port, client = hub
    proc = start_executor("arm1", port, tmp_path)
    try:
        wait_for(lambda: "arm1" in client.executors(), 60, "the executor's liveliness token")
        yield proc
    finally:
        stop(proc)


def test_round_trip_and_a_duplicate_runs_once(hub, executor):
    _, client = hub
    info = client.info("arm1")
    assert info["robot"] == "panda" and info["state"] == "idle"
    plan = smooth_plan()
    r = client.forward(plan.to_json(), plan.id, "arm1")
    assert r.acknowledged and r.status.state == "received", r.describe()
    final = client.wait_final(plan.id, 60)
    assert final is not None and final.state in ("succeeded", "failed") and final.progress == 1.0
    assert len(final.result["final_q_rad"]) == 7 and final.result["ticks"] == len(plan.q_rad)
    states = [s.state for s in client.history(plan.id)]
    assert states[:3] == ["received", "accepted", "running"] and states.count("running") >= 2

    again = client.forward(plan.to_json(), plan.id, "arm1")
    assert again.acknowledged and again.status.duplicate and again.status.state == final.state
    wait_for(lambda: client.info("arm1")["state"] == "idle", 10, "idle")
    assert [s.state for s in client.history(plan.id)].count("running") == states.count("running")  # ran once
    assert client.query_status("arm1", plan.id).state == final.state


@pytest.mark.parametrize(
    "payload, says",
    [
        (b"{not json", "not JSON text"),
        ('{"format": "sadiff-plan", "version": 7}', "version 7 is not supported"),
        (None, "NaN"),
        (b"x" * (9 * 2**20), "at most"),
    ],
)
def test_malformed_deliveries_are_rejected_and_the_executor_keeps_serving(hub, executor, payload, says):
    _, client = hub
    if payload is None:
        payload = smooth_plan().to_json().replace('"lam":1.0', '"lam":NaN')
    r = client.forward(payload, "bad-delivery", "arm1", timeout_s=10)
    assert r.acknowledged, r.describe()
    st = wait_for(lambda: (s := client.status("bad-delivery")) and s.final and s, 10, "the rejection")
    assert st.state == "rejected" and says in st.reason
    good = smooth_plan(duration_s=1.0, reach_rad=0.1)
    assert client.forward(good.to_json(), good.id, "arm1").acknowledged
    assert client.wait_final(good.id, 60).state in ("succeeded", "failed")


def test_plans_for_another_robot_or_key_are_not_run(hub, executor):
    _, client = hub
    ur = smooth_plan(variant="embodiment")
    r = client.forward(ur.to_json(), ur.id, "arm1")
    st = client.wait_final(ur.id, 20)
    assert r.acknowledged and st.state == "rejected" and "'ur10'" in st.reason
    other = smooth_plan()
    lost = client.forward(other.to_json(), other.id, "arm2", retry_s=0.3, timeout_s=1.5)  # nobody listens there
    assert not lost.acknowledged and lost.attempts >= 3 and "did not acknowledge" in lost.describe()
    assert client.query_status("arm1", other.id) is None  # arm1 never saw it


def test_a_plan_killed_mid_run_is_reported_interrupted_after_the_restart(hub, tmp_path):
    port, client = hub
    proc = start_executor("arm1", port, tmp_path, "panda", "--realtime")
    try:
        wait_for(lambda: "arm1" in client.executors(), 60, "the executor")
        long = smooth_plan(duration_s=8.0)
        assert client.forward(long.to_json(), long.id, "arm1").acknowledged
        wait_for(lambda: (s := client.status(long.id)) and s.state == "running" and s.progress > 0, 30, "running")
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        wait_for(lambda: "arm1" not in client.executors(), 20, "the token to go")
    finally:
        stop(proc)
    proc = start_executor("arm1", port, tmp_path)
    try:
        wait_for(lambda: "arm1" in client.executors(), 60, "the restarted executor")
        st = wait_for(lambda: (s := client.query_status("arm1", long.id)) and s.final and s, 20, "the journal's answer")
        assert st.state == "interrupted" and "running" in st.reason
        again = client.forward(long.to_json(), long.id, "arm1")  # re-sent: answered, not re-run
        assert again.status.duplicate and again.status.state == "interrupted"
        new = smooth_plan(duration_s=1.0, reach_rad=0.1)
        assert client.forward(new.to_json(), new.id, "arm1").acknowledged
        assert client.wait_final(new.id, 60).state in ("succeeded", "failed")
    finally:
        out = stop(proc)
    assert "Traceback" not in out, out


def test_the_journal_survives_and_answers_after_a_clean_stop(hub, tmp_path):
    port, client = hub
    proc = start_executor("arm1", port, tmp_path)
    try:
        wait_for(lambda: "arm1" in client.executors(), 60, "the executor")
        plan = smooth_plan(duration_s=1.0, reach_rad=0.1)
        client.forward(plan.to_json(), plan.id, "arm1")
        final = client.wait_final(plan.id, 60)
    finally:
        stop(proc)
    lines = [json.loads(x) for x in (tmp_path / "arm1.jsonl").read_text().splitlines()]
    assert [x["state"] for x in lines if x["plan_id"] == plan.id][-1] == final.state
