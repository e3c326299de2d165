"""The studio with --zenoh: it lists a real executor process, forwards its plan, and shows
the executor's verdict; without an executor it says so and keeps working."""

from __future__ import annotations

from remote_helpers import free_port, start_executor, stop, wait_for

from app.config import StudioConfig
from app.studio import StudioApp


def test_studio_forwards_a_plan_to_an_executor_and_shows_its_fate(tmp_path):
    zport = free_port()
    with StudioApp(
        StudioConfig(port=free_port(), task="pick_block_plate", seed=3, zenoh=True, zenoh_port=zport, warm_up=False)
    ) as app:
        p = app.new_tab(app.server.gui, app.server.scene)
        robots = p.robots
        assert robots is not None and "No executor seen" in robots.executors_md.content
        assert robots.forward_button.disabled
        assert "no plan to forward" in robots.forward()

        proc = start_executor("bench-arm", zport, tmp_path)
        try:
            wait_for(lambda: "bench-arm" in robots.executor.options, 60, "the executor in the dropdown")
            assert "`bench-arm`" in robots.executors_md.content
            assert p.plan(p.session.episode.instruction)
            assert not robots.forward_button.disabled
            robots.forward_button.value = True  # a click
            pid = p.session.plan.id
            st = app.executors.wait_final(pid, 90)
            assert st is not None and st.state in ("succeeded", "failed"), st  # the gate accepted the studio's plan
            wait_for(lambda: st.state in robots.forwarded_md.content, 10, "the verdict in the panel")
            assert pid[:8] in robots.forwarded_md.content
        finally:
            out = stop(proc)
        wait_for(lambda: "No executor seen" in robots.executors_md.content, 20, "the executor to disappear")
        assert "Traceback" not in out, out


def test_the_studio_without_zenoh_has_no_robots_panel():
    with StudioApp(StudioConfig(port=free_port(), task="pick_block_plate", seed=3, warm_up=False)) as app:
        p = app.new_tab(app.server.gui, app.server.scene)
        assert p.robots is None and app.zenoh is None


def test_the_studio_plans_on_a_worker_and_tunes_its_plan(tmp_path):
    from remote_helpers import start_planner

    zport = free_port()
    with StudioApp(
        StudioConfig(port=free_port(), task="push_puck", seed=5, zenoh=True, zenoh_port=zport, warm_up=False)
    ) as app:
        p = app.new_tab(app.server.gui, app.server.scene)
        r = p.robots
        r.plan_on.value = "Zenoh planning workers"
        assert not p.plan(p.session.episode.instruction)  # no worker yet: a clear error, nothing planned
        assert "no planning worker is alive" in p.error_md.content and p.session.plan is None
        proc = start_planner("studio-w", zport, "--threads", "1")
        try:
            wait_for(lambda: "`studio-w`" in r.workers_md.content, 90, "the worker in the panel")
            assert p.plan(p.session.episode.instruction), p.error_md.content
            plan = p.session.plan
            assert "on worker `studio-w`" in p.status_md.content and plan.scene["seed"] == 5
            assert not p.planning.lam.disabled  # the worker's plan is re-tunable here, from its flows
            p.planning.lam.value = 3.0
            assert p.session.plan.id != plan.id and p.session.plan_config.lift.lam == 3.0
            assert not p.plan("pick up the purple banana") and "purple banana" in p.error_md.content
            # An observation of one's own travels to the worker as its files; the answer opens on it.
            instruction = p.session.episode.instruction  # a push scene: its goal marker exported "flat"
            assert p.open_observation_zip(p.session.export_observation()), p.error_md.content
            assert p.session.episode is None and p.session.loaded is not None
            assert p.plan(instruction), p.error_md.content
            own = p.session.plan
            assert "on worker `studio-w`" in p.status_md.content and own.scene["task"] == ""
            assert own.scene["observation"] == p.session.loaded.source and p.session.loaded is not None
            p.planning.lam.value = 0.5  # re-tunable on the observation too
            assert p.session.plan.id != own.id and p.session.plan_config.lift.lam == 0.5
            p.load_selected()
            r.plan_on.value = "this machine"
            assert p.plan(p.session.episode.instruction) and "on worker" not in p.status_md.content
        finally:
            out = stop(proc)
        assert "Traceback" not in out, out
