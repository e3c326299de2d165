"""The Robots panel in real browser tabs: two Chromium tabs on a studio started with
``--zenoh`` plan at once, forward their plans with the page's button to an executor process,
and see each plan's final state in their own Robots table; a separate Zenoh client sees the
same plans reach the same states."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from remote_helpers import free_port, start_executor, stop, wait_for

from bench.browser_tabs import TabJob, browser_unavailable, run_tabs, start_studio, stop_process
from scenes.registry import make_episode

pytestmark = pytest.mark.browser
REPO = Path(__file__).resolve().parents[1]

if why := browser_unavailable():
    pytest.skip(why, allow_module_level=True)


def test_two_tabs_plan_forward_and_see_their_plans_run(tmp_path):
    from sadiff_core.remote.client import ExecutorClient
    from sadiff_core.remote.zenoh_config import ZenohConfig

    zport, hport = free_port(), free_port()
    studio = start_studio(
        hport, "--zenoh", "--zenoh-port", str(zport), "--task", "pick_block_plate", log=tmp_path / "studio.log"
    )
    executor = start_executor("tab-arm", zport, tmp_path)
    watch = ZenohConfig.loopback(zport).open()
    watcher = ExecutorClient(watch)
    try:
        wait_for(lambda: "tab-arm" in watcher.executors(), 90, "the executor")
        jobs = [
            [TabJob(task, seed, make_episode(task, seed).instruction)]
            for task, seed in [("pick_block_plate", 11), ("push_puck", 12)]
        ]
        update = os.environ.get("SADIFF_UPDATE_SCREENSHOT") == "1"  # the docs' picture: drawn in 3D
        shot = tmp_path / "robots-panel.png"
        results = run_tabs(
            f"http://127.0.0.1:{hport}", jobs, "pick_block_plate", timeout_s=240, draw_3d=update, screenshot=shot
        )
        for r in results:
            assert not r.errors, r.errors
            assert len(r.plan_s) == 1 and r.forwarded == 1 and r.final_in_page == 1, r
        seen = wait_for(lambda: len(watcher.statuses()) == 2 and watcher.statuses(), 30, "both plans' statuses")
        for pid in seen:
            st = watcher.wait_final(pid, 120)
            assert st is not None and st.state in ("succeeded", "failed"), st  # ran, whatever the verdict
        assert shot.stat().st_size > 20_000
        if update:
            (REPO / "static" / "robots-panel.png").write_bytes(shot.read_bytes())
    finally:
        watcher.close()
        watch.close()
        out = stop(executor)
        stop_process(studio)
    assert "Traceback" not in out, out
    assert "Traceback" not in (tmp_path / "studio.log").read_text()
