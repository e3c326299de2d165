"""Bad input across the studio's planning path: each is a clear error in the page, and the
next good instruction still plans (in process, on a real viser server). An instruction that
fits no skill is refused in ``tests/test_app.py``; missing and NaN depth in
``tests/test_observation_files.py``."""

from __future__ import annotations

import pytest
from remote_helpers import free_port

from app.config import StudioConfig
from app.studio import StudioApp


@pytest.fixture(scope="module")
def tab():
    with StudioApp(StudioConfig(port=free_port(), task="pick_block_plate", seed=2, warm_up=False)) as app:
        yield app.new_tab(app.server.gui, app.server.scene)


@pytest.mark.parametrize(
    "instruction, says",
    [
        ("", "empty"),
        ("   ", "empty"),
        ("pick up the " + "very " * 2000 + "red block", "characters"),
        ("把红色方块放到盘子上", "names no object"),
        ("pick up the purple banana 🍌", "purple banana"),
    ],
)
def test_a_bad_instruction_is_an_error_and_the_next_good_one_plans(tab, instruction, says):
    assert not tab.plan(instruction)
    assert tab.error_md.visible and says in tab.error_md.content, tab.error_md.content
    assert tab.session.plan is None
    assert tab.plan(tab.session.episode.instruction)
    assert not tab.error_md.visible and tab.session.plan is not None


def test_an_unreachable_target_is_said_in_the_page_and_the_next_plan_runs(tab):
    """The scene seen from a camera 1.5 m further out (its calibration moved): every object
    lies beyond the arm's reach. The plan is drawn with why it cannot run, and cannot be run;
    the suite's scene plans and runs after it."""
    import io
    import json
    import zipfile

    zin = zipfile.ZipFile(io.BytesIO(tab.session.export_observation()))
    files = {n: zin.read(n) for n in zin.namelist()}
    cam = json.loads(files["camera.json"])
    cam["T_base_cam"][0][3] += 1.5  # metres, along the base's x: away from the robot
    files["camera.json"] = json.dumps(cam).encode()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for n, data in files.items():
            z.writestr(n, data)
    instruction = tab.session.instruction
    assert tab.open_observation_zip(buf.getvalue()), tab.error_md.content
    tab.plan(instruction)
    verdict = tab.planning.verdict_md.content
    assert "Not executable" in verdict and "the IK does not reach" in verdict and "cm" in verdict, verdict
    assert not tab.session.plan.feasible and tab.planning.execute_button.disabled
    tab.load_selected()
    assert tab.plan(tab.session.episode.instruction), tab.error_md.content
    assert tab.session.plan.feasible and "Plan ready" in tab.planning.verdict_md.content
