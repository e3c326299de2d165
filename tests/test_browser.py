"""The studio's first screen in a real browser: Debian's Chromium driven by Playwright.

Starts ``server.py`` as its own process on a free port. The first screen: detect with a good
instruction, a bad one (the error shows, the page keeps working) and a good one again, switch
the seed, open a second tab (its own session), take a screenshot. Planning: plan by the
button, tune λ, run in MuJoCo, refuse a vague instruction, plan again by Enter. A compound
instruction: its steps shown, planned and run in turn. Set ``SADIFF_UPDATE_SCREENSHOT=1`` to
write the screenshots to ``static/`` (the README's pictures) besides the test's tmp dir; only
then does the page's WebGL rasterise its frames (see ``_webgl_draws``).
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest

from bench.browser_tabs import CHROMIUM, SKIP_DRAWS_JS, labelled_input, start_studio, stop_process
from scenes.registry import make_episode

pytestmark = pytest.mark.browser

REPO = Path(__file__).resolve().parent.parent
TASK, SEED = "pick_block_plate", 0
START_TIMEOUT_S = 180.0  # the warm-up: model, text encoder, one plan (longer on a cold cache)
UI_TIMEOUT_MS = 30_000

if not Path(CHROMIUM).exists():
    pytest.skip(f"{CHROMIUM} is missing (apt-get install -y chromium)", allow_module_level=True)


UPDATE_SCREENSHOTS = os.environ.get("SADIFF_UPDATE_SCREENSHOT") == "1"


@pytest.fixture(autouse=True)
def _webgl_draws(context):
    """WebGL draws only when the README's pictures are taken. Otherwise every page of the test
    gets the harness's init script that makes WebGL's draw calls no-ops: the scene graph, the
    messages and every panel are the same, but SwiftShader (software WebGL) no longer
    rasterises each frame on the cores the studio plans on (it took most of one)."""
    if not UPDATE_SCREENSHOTS:
        context.add_init_script(SKIP_DRAWS_JS)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def browser(launch_browser):
    """This module's own Chromium, closed after it (pytest-playwright's lives for the whole
    session, and its software WebGL kept a core busy long after these tests)."""
    b = launch_browser()
    yield b
    b.close()


@pytest.fixture(scope="module")
def studio_log(tmp_path_factory) -> Path:
    """What the studio process printed (its warm-up lines among them)."""
    return tmp_path_factory.mktemp("studio") / "studio.log"


@pytest.fixture(scope="module")
def studio_url(studio_log):
    port = _free_port()
    proc = start_studio(port, "--task", TASK, "--seed", str(SEED), log=studio_log, timeout_s=START_TIMEOUT_S)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        stop_process(proc)


def _open(page, url: str, ep, height_px: int, expect_timeout_ms: int):
    """Open the studio, wait for the tab's episode and its detections; returns the instruction box."""
    from playwright.sync_api import expect

    page.set_viewport_size({"width": 1500, "height": height_px})
    page.set_default_timeout(UI_TIMEOUT_MS)
    expect.set_options(timeout=expect_timeout_ms)
    page.goto(url)
    instruction = labelled_input(page, "Instruction")
    expect(instruction).to_have_value(ep.instruction)
    expect(page.get_by_text("2 detected")).to_be_visible()
    return instruction


def _close_notifications(page) -> None:
    for _ in range(10):
        buttons = page.locator(".mantine-Notification-root button")
        if buttons.count() == 0:
            return
        try:
            buttons.first.click(timeout=1000)
        except Exception:
            return
        page.wait_for_timeout(150)


def _pick_option(page, label: str, option: str, tries: int = 3) -> None:
    """Choose ``option`` in the dropdown ``label``. The history's dropdowns get new options when
    an entry is added (a run's verdict, a plan arriving), and an open list closes when they do:
    on a loaded machine that can happen between the click that opens it and the one that picks."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    for i in range(tries):
        labelled_input(page, label).click()
        try:
            page.get_by_role("option", name=option, exact=True).click(timeout=10_000)
            return
        except PlaywrightTimeout:
            if i == tries - 1:
                raise
            page.keyboard.press("Escape")


def _screenshot(page, tmp_path: Path, name: str) -> None:
    """The page as ``name`` in the test's tmp dir, checked not blank; with
    ``SADIFF_UPDATE_SCREENSHOT=1`` also into ``static/`` (the README's pictures)."""
    shot = tmp_path / name
    page.screenshot(path=str(shot))
    assert shot.stat().st_size > 20_000
    if UPDATE_SCREENSHOTS:
        (REPO / "static").mkdir(exist_ok=True)
        (REPO / "static" / name).write_bytes(shot.read_bytes())


def test_first_screen(page, studio_url, tmp_path):
    from playwright.sync_api import expect

    ep = make_episode(TASK, SEED)
    obj, dest = ep.objects["obj"], ep.objects["dest"]
    # Software WebGL (SwiftShader) redraws the scene after every change, and Playwright waits
    # for frames before it acts: the studio runs without shadows here (several times cheaper).
    # The tab builds its episode and detects the episode's own instruction.
    instruction = _open(page, studio_url, ep, height_px=900, expect_timeout_ms=UI_TIMEOUT_MS)
    detect = page.get_by_role("button", name="Detect only")

    # A good instruction naming one object.
    instruction.fill(f"push the {dest.phrase} to the left")
    page.wait_for_timeout(200)  # let viser's 50 ms input throttle send the text before the click
    detect.click()
    expect(page.get_by_text("1 detected")).to_be_visible()
    expect(page.get_by_role("cell", name=dest.phrase, exact=True).first).to_be_visible()

    # A bad one: the error shows in the panel, the page keeps working.
    instruction.fill("put the purple banana in the box")
    page.wait_for_timeout(200)
    detect.click()
    error = page.get_by_text('The instruction names "purple banana", which is not in the scene', exact=False)
    expect(error.first).to_be_visible()
    expect(page.get_by_text(f"the {obj.phrase}, the {dest.phrase}", exact=False).first).to_be_visible()

    # A good one again (Enter would plan it: the next test).
    instruction.fill(f"pick up the {obj.phrase} and put it on the {dest.phrase}")
    page.wait_for_timeout(200)
    detect.click()
    expect(page.get_by_text("2 detected")).to_be_visible()
    expect(page.get_by_text("Detection failed.", exact=False)).to_have_count(0)  # the error panel is gone

    # The picture for the README, taken on the first screen with its boxes.
    _close_notifications(page)
    page.wait_for_timeout(1500)  # SwiftShader needs a moment to draw the meshes
    _screenshot(page, tmp_path, "screenshot.png")

    # Changing the seed rebuilds the episode and prefills its instruction.
    other = make_episode(TASK, 3)
    seed = labelled_input(page, "Seed")
    seed.fill("3")
    seed.press("Tab")
    expect(instruction).to_have_value(other.instruction)
    expect(page.get_by_role("cell", name=other.objects["obj"].phrase, exact=True).first).to_be_visible()

    # A second tab has its own session: it opens on the default episode, the first keeps seed 3.
    page2 = page.context.new_page()
    page2.set_viewport_size({"width": 900, "height": 600})
    page2.goto(studio_url)
    expect(labelled_input(page2, "Instruction")).to_have_value(ep.instruction)
    expect(page2.get_by_text("2 detected")).to_be_visible()
    expect(instruction).to_have_value(other.instruction)
    page2.close()


PLAN_TIMEOUT_MS = 120_000  # the first plan loads the model; SwiftShader draws every frame


def test_plan_tune_and_play_in_the_browser(page, studio_url, studio_log, tmp_path):
    """The studio warmed up before it served, so this fresh tab's first plan is as fast as
    any. Plan the episode's instruction; the skill, flow, lifting and motion appear, objects
    named by their phrases (never the scene's internal names); λ moves the lifting; MuJoCo
    plays the plan with a verdict; a bad instruction is refused and leaves no folder saying
    "Planning…"; the next good one plans. The tab's plans are listed, the first re-opened and
    two compared side by side; the tab's link opens the same scene and instruction in a new
    tab. Screenshots of the planned studio and of the history for the README."""
    import re

    from playwright.sync_api import expect

    log = studio_log.read_text()
    assert f"planning {TASK} seed {SEED} once to warm up" in log and "warm in" in log, log
    ep = make_episode(TASK, SEED)
    obj = ep.objects["obj"]
    instruction = _open(page, studio_url, ep, height_px=1000, expect_timeout_ms=PLAN_TIMEOUT_MS)

    page.get_by_role("button", name="Plan", exact=True).click()
    planned = page.get_by_text(f"Planned {ep.task.skill} for the {obj.phrase} in", exact=False)
    expect(planned).to_be_visible()
    seconds = float(re.search(r" in ([0-9.]+) s", planned.inner_text()).group(1))
    assert seconds < 3.0, f"a warm studio's first plan took {seconds} s (goal ≤ 3 s; a cold one took 17 s)"
    expect(page.get_by_role("cell", name=ep.task.skill, exact=True).first).to_be_visible()  # the skill chart
    expect(page.get_by_text("reprojection RMS", exact=False)).to_be_visible()  # the lifting's figures
    expect(page.get_by_text("Plan ready", exact=False)).to_be_visible()  # the motion
    words = set(re.findall(r"[a-z_0-9]+", page.locator("body").inner_text()))
    assert not {"obj", "dest", "src"} & words  # the scene's internal names never reach the page
    before = page.get_by_text("reprojection RMS", exact=False).inner_text()

    # λ: the slider's thumb takes the keyboard (End: its largest weight, one re-tune).
    thumb = page.locator(".mantine-Flex-root:has(label:text-is('λ (prior weight)')) .mantine-Slider-thumb").first
    thumb.focus()
    thumb.press("End")
    expect(page.get_by_text("reprojection RMS", exact=False)).not_to_have_text(before)
    expect(page.get_by_text("Plan ready", exact=False)).to_be_visible()

    page.get_by_role("button", name="Run in MuJoCo").click()
    expect(page.get_by_text("by the task's physical predicate", exact=False)).to_be_visible()
    _close_notifications(page)
    page.wait_for_timeout(2500)  # the playback runs; SwiftShader draws it
    _screenshot(page, tmp_path, "studio-plan.png")

    # The closed loop: run, look, re-plan where the goal is not seen met; every attempt listed.
    page.get_by_role("button", name="Run until seen done").click()
    expect(page.get_by_text("Closed loop:", exact=False)).to_be_visible()
    expect(page.get_by_text("the camera saw", exact=False)).to_be_visible()
    _close_notifications(page)

    # A bad instruction: refused with why, the drawn plan gone; then a good one plans again.
    instruction.fill("put the purple banana in the box")
    page.wait_for_timeout(200)
    instruction.press("Enter")
    expect(page.get_by_text('names "purple banana", which is not in the scene', exact=False).first).to_be_visible()
    expect(page.get_by_text("Plan ready", exact=False)).to_have_count(0)
    expect(page.get_by_text("Closed loop:", exact=False)).to_have_count(0)  # the attempts went with the plan
    expect(page.get_by_text("No plan: see the message above", exact=False)).to_be_visible()
    expect(page.get_by_text("Planning…", exact=False)).to_have_count(0)
    instruction.fill(ep.instruction)
    page.wait_for_timeout(200)
    instruction.press("Enter")
    expect(page.get_by_text(f"Planned {ep.task.skill}", exact=False)).to_be_visible()
    expect(page.get_by_text("Could not plan.", exact=False)).to_have_count(0)

    # The history: the plan, its re-tuning, the closed loop's last plan, the plan made again.
    page.get_by_text("History", exact=True).click()
    expect(page.get_by_role("cell", name="2 (re-tuned #1)", exact=False)).to_be_visible()
    expect(page.get_by_role("cell", name="λ 10 · prior on", exact=False).first).to_be_visible()
    expect(page.get_by_role("cell", name="ran: ", exact=False).first).to_be_visible()
    _pick_option(page, "Plan", "1")
    page.get_by_role("button", name="Open this plan").click()
    expect(page.get_by_text("Showing plan #1 of this tab's history", exact=False)).to_be_visible()
    _pick_option(page, "Compare with", "2")
    page.get_by_role("button", name="Side by side").click()
    expect(page.get_by_role("cell", name="object moved (start → end)", exact=True)).to_be_visible()
    _close_notifications(page)
    page.get_by_role("button", name="Side by side").scroll_into_view_if_needed()
    page.wait_for_timeout(1500)
    _screenshot(page, tmp_path, "studio-history.png")

    # The tab's link: a new tab opens on its scene and instruction.
    seed = labelled_input(page, "Seed")
    seed.fill("2")
    seed.press("Tab")
    other = make_episode(TASK, 2)
    expect(instruction).to_have_value(other.instruction)
    link = page.get_by_role("link", name="Link to this tab").get_attribute("href")
    assert link and "websocket=" in link
    page2 = page.context.new_page()
    page2.set_viewport_size({"width": 900, "height": 700})
    page2.goto(link)
    expect(labelled_input(page2, "Instruction")).to_have_value(other.instruction)
    expect(labelled_input(page2, "Seed")).to_have_value("2")
    page2.close()


def test_a_compound_instruction_plays_its_steps_in_the_browser(page, studio_url, tmp_path):
    """Pick a long-horizon scene: its instruction is decomposed into steps (a table, before
    planning too); Plan plans and runs them in turn, each on the state the one before left,
    and plays them with the physics' verdict. A screenshot of the steps for the README."""
    from playwright.sync_api import expect

    from scenes.registry import get_task
    from scenes.task import Episode

    ep = make_episode(TASK, SEED)
    instruction = _open(page, studio_url, ep, height_px=1100, expect_timeout_ms=PLAN_TIMEOUT_MS)
    compound = Episode(get_task("door_then_place"), SEED)
    labelled_input(page, "Task").click()
    page.get_by_role("option", name="door_then_place", exact=True).click()
    expect(instruction).to_have_value(compound.instruction)
    expect(page.get_by_text("(planned in order, each on the state", exact=False)).to_be_visible()  # decomposed on load
    expect(page.get_by_role("cell", name="hinge_opening", exact=True).first).to_be_visible()

    page.get_by_role("button", name="Plan", exact=True).click()
    expect(page.get_by_text("Planned and ran 2 of 2 steps", exact=False)).to_be_visible()
    expect(page.get_by_text("by the task's physical predicate", exact=False)).to_be_visible()
    expect(page.get_by_role("cell", name="ran", exact=False).first).to_be_visible()
    _close_notifications(page)
    page.wait_for_timeout(2500)
    _screenshot(page, tmp_path, "studio-steps.png")


def test_paraphrases_and_out_of_scope_requests_in_the_browser(page, studio_url):
    """An operator's own wording (a typo, politeness, the destination first) plans with what
    was understood shown; a request no skill does is refused with why, and the offer to plan
    its nearest reading plans it."""
    from playwright.sync_api import expect

    ep = make_episode(TASK, SEED)
    obj, dest = ep.objects["obj"].phrase, ep.objects["dest"].phrase
    instruction = _open(page, studio_url, ep, height_px=1000, expect_timeout_ms=PLAN_TIMEOUT_MS)
    instruction.fill(f"onto the {dest}, could you lfit the {obj} and set it down? thanks")
    page.wait_for_timeout(200)
    instruction.press("Enter")
    expect(page.get_by_text("Planned pick_place", exact=False)).to_be_visible()
    expect(page.get_by_text(f"moves the {obj} to the {dest}", exact=False)).to_be_visible()

    instruction.fill(f"please throw the {obj} at the {dest}")
    page.wait_for_timeout(200)
    instruction.press("Enter")
    expect(page.get_by_text("asks for nothing the skills do", exact=False).first).to_be_visible()
    expect(page.get_by_text("Plan ready", exact=False)).to_have_count(0)
    offer = page.get_by_role("button", name="Plan as", exact=False)
    expect(offer).to_be_visible()
    offer.click()  # the nearest reading, with the skill chosen for it
    expect(page.get_by_text("Planned", exact=False).first).to_be_visible()
    expect(page.get_by_text("Could not plan.", exact=False)).to_have_count(0)


def test_a_metaworld_episode_opens_plans_and_plays_in_the_browser(page, studio_url, tmp_path):
    """The Meta-World folder: open door-open (seed 0, corner), plan it with the shipped
    Meta-World model and run it with replanning; the Sawyer's playback and its verdict show."""
    from playwright.sync_api import expect

    _open(page, studio_url, make_episode(TASK, SEED), height_px=1400, expect_timeout_ms=PLAN_TIMEOUT_MS)
    page.get_by_text("Meta-World (AVDC's protocol)").click()
    page.get_by_role("button", name="Open Meta-World episode").click()
    expect(page.get_by_text("Instruction: open the door", exact=False)).to_be_visible()
    page.get_by_role("button", name="Plan Meta-World episode").click()
    expect(page.get_by_text("hand subgoals", exact=False)).to_be_visible()
    expect(page.get_by_role("cell", name="hinge_opening", exact=True)).to_be_visible()
    page.get_by_role("button", name="Run Meta-World episode").click()
    expect(page.get_by_text("Success", exact=True)).to_be_visible()
    expect(page.get_by_text("Could not", exact=False)).to_have_count(0)
    _close_notifications(page)
    page.get_by_text("MW frame", exact=True).first.scroll_into_view_if_needed()
    page.wait_for_timeout(1500)
    _screenshot(page, tmp_path, "metaworld.png")
