"""Bad input across the studio's planning path: each is a clear error in the page, and the
next good instruction still plans (in process, on a real viser server). An instruction that
fits no skill is refused in ``tests/test_app.py``; missing and NaN depth in
``tests/test_observation_files.py``."""

from __future__ import annotations

import pytest

from app.config import StudioConfig
from app.studio import StudioApp
from remote_helpers import free_port


@pytest.fixture(scope="module")
def tab():
    with StudioApp(StudioConfig(port=free_port(), task="pick_block_plate", seed=2)) as app:
        yield app.new_tab(app.server.gui, app.server.scene)


@pytest.mark.parametrize("instruction, says", [
    ("", "empty"),
    ("   ", "empty"),
    ("pick up the " + "very " * 2000 + "red block", "characters"),
    ("把红色方块放到盘子上", "names no object"),
    ("pick up the purple banana 🍌", "purple banana"),
])
def test_a_bad_instruction_is_an_error_and_the_next_good_one_plans(tab, instruction, says):
    assert not tab.plan(instruction)
    assert tab.error_md.visible and says in tab.error_md.content, tab.error_md.content
    assert tab.session.plan is None
    assert tab.plan(tab.session.episode.instruction)
    assert not tab.error_md.visible and tab.session.plan is not None
