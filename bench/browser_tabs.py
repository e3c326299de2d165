"""Real browser tabs planning in a running studio: Debian's Chromium driven by Playwright.

The load figure of ``sadiff-bench zenoh`` ("8 concurrent studio clients") and the Robots
panel's browser test use it. Each tab is its own page in one headless Chromium (each a viser
client with its own session), and does what an operator does: pick a task and a seed, press
*Plan*, wait for the plan to be drawn, press *Forward plan*, and watch the plan's row in the
Robots table reach a final state. Nothing is called behind the page's back.

A tab's plan latency is the time from its click on *Plan* to "Plan ready" in its page, read by
a ``MutationObserver`` inside the page (not Playwright's polling, whose back-off would add up to
a second): what the operator sees, including the page receiving and laying out the plan
(its WebGL rasterising too with ``draw_3d``).
"""

from __future__ import annotations

import asyncio
import importlib.util
import os
import re
import subprocess
import sys
import time
import urllib.request
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

__all__ = [
    "CHROMIUM",
    "CHROMIUM_ARGS",
    "TabJob",
    "TabResult",
    "browser_unavailable",
    "labelled_input",
    "start_studio",
    "stop_process",
    "run_tabs",
    "run_plan_latency",
]

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
    "--disable-sync",
]
FINAL = ("succeeded", "failed", "rejected", "interrupted")
# A Robots-table state cell holds the state alone ("forwarded: succeeded" in the History is not one).
_FINAL_CELL = re.compile(r"^\s*(" + "|".join(FINAL) + r")\s*$")
PLAN_ID_CELL = re.compile(r"^[0-9a-f]{8}$")  # the Robots table's first column: a plan id's first 8 hex digits

# Resolves with [the first of `texts` found in the page, ms waited], or [null, ms] at the timeout.
_WAIT_TEXT_JS = """([texts, timeoutMs]) => new Promise((resolve) => {
  const t0 = performance.now();
  const find = () => { const s = document.body.textContent; return texts.find((t) => s.includes(t)); };
  const hit = find();
  if (hit) { resolve([hit, 0]); return; }
  let timer = null;
  const obs = new MutationObserver(() => {
    const h = find();
    if (h) { obs.disconnect(); clearTimeout(timer); resolve([h, performance.now() - t0]); }
  });
  obs.observe(document.body, {subtree: true, childList: true, characterData: true});
  timer = setTimeout(() => { obs.disconnect(); resolve([null, performance.now() - t0]); }, timeoutMs);
})"""


# Resolves with ms until the page no longer shows `before` but shows `still` again (a redraw
# of that line), or null at the timeout.
_WAIT_REDRAWN_JS = """([before, still, timeoutMs]) => new Promise((resolve) => {
  const t0 = performance.now();
  const done = () => { const s = document.body.textContent; return !s.includes(before) && s.includes(still); };
  if (done()) { resolve(0); return; }
  let timer = null;
  const obs = new MutationObserver(() => {
    if (done()) { obs.disconnect(); clearTimeout(timer); resolve(performance.now() - t0); }
  });
  obs.observe(document.body, {subtree: true, childList: true, characterData: true});
  timer = setTimeout(() => { obs.disconnect(); resolve(null); }, timeoutMs);
})"""


# The page's WebGL draw calls become no-ops: the 3D scene still arrives, is built and its
# buffers uploaded, and three.js runs its render loop; only the rasterising (the operator's
# own machine's work, here Chromium's software WebGL on the studio's cores) is left out.
SKIP_DRAWS_JS = """(() => {
  for (const C of [window.WebGLRenderingContext, window.WebGL2RenderingContext]) {
    if (!C) continue;
    for (const f of ["drawArrays", "drawElements", "drawArraysInstanced", "drawElementsInstanced", "drawRangeElements"]) {
      if (C.prototype[f]) C.prototype[f] = function () {};
    }
  }
})();"""


@dataclass(frozen=True)
class TabJob:
    """One plan a tab makes: the scene it picks (task dropdown, seed box) and its instruction
    (the episode's own, which the studio prefills)."""

    task: str
    seed: int
    instruction: str


@dataclass
class TabResult:
    """What one tab saw.

    Attributes:
        plan_s: click on *Plan* → "Plan ready" shown, per planned job.
        errors: jobs the studio refused or that timed out, in words.
        forwarded: plans the tab forwarded (rows in its Robots table).
        final_in_page: rows of its table showing a final state at the end.
    """

    tab: int
    plan_s: list[float] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    forwarded: int = 0
    final_in_page: int = 0


def browser_unavailable() -> str | None:
    """Why real browser tabs cannot run here (no Chromium, no Playwright), or None."""
    if not Path(CHROMIUM).exists():
        return f"{CHROMIUM} is missing (apt-get install -y chromium)"
    if importlib.util.find_spec("playwright") is None:
        return "Playwright is not installed (pip install -e '.[test]')"
    return None


def start_studio(port: int, *args: str, log: Path | None = None, timeout_s: float = 90.0) -> subprocess.Popen:
    """``server.py --port port --no-shadows *args`` as its own process, returned once it serves.

    Shadows are off: the tabs' WebGL runs in software (SwiftShader), several times cheaper so.
    """
    out = open(log, "w") if log else subprocess.DEVNULL
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "server.py", "--port", str(port), "--no-shadows", *args],
        cwd=REPO,
        env=env,
        stdout=out,
        stderr=subprocess.STDOUT,
    )
    if log:
        out.close()  # the child holds its own descriptor
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + timeout_s
    while True:
        if proc.poll() is not None:
            raise RuntimeError(
                f"server.py exited with {proc.returncode} before serving" + (f" (log: {log})" if log else "")
            )
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                if r.status == 200:
                    return proc
        except OSError:
            pass  # not listening yet
        if time.monotonic() > deadline:
            stop_process(proc)
            raise TimeoutError(f"server.py did not serve {url} within {timeout_s:.0f} s")
        time.sleep(0.2)


def stop_process(proc: subprocess.Popen, timeout_s: float = 10.0) -> None:
    """Terminate ``proc``, killing it if it does not exit within ``timeout_s``."""
    proc.terminate()
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=timeout_s)


def labelled_input(page, label: str):
    """The input of the viser control labelled ``label`` (viser's labels are not linked to
    their inputs: the input beside the label). Works on sync and async pages alike."""
    return page.locator(f".mantine-Flex-root:has(label:text-is('{label}')) input").first


async def wait_text(page, texts: list[str], timeout_s: float) -> tuple[str | None, float]:
    hit, ms = await page.evaluate(_WAIT_TEXT_JS, [texts, timeout_s * 1000.0])
    return hit, ms / 1000.0


async def _choose(page, job: TabJob, current_task: str, timeout_s: float) -> None:
    """Pick the job's task and seed; returns once its episode is loaded (no plan shown)."""
    from playwright.async_api import expect

    if job.task != current_task:
        await labelled_input(page, "Task").click()
        await page.get_by_role("option", name=job.task, exact=True).click()
    seed = labelled_input(page, "Seed")
    await seed.fill(str(job.seed))
    await seed.press("Tab")
    await expect(labelled_input(page, "Instruction")).to_have_value(job.instruction, timeout=timeout_s * 1000)
    await expect(page.get_by_text("Plan ready", exact=False)).to_have_count(0, timeout=timeout_s * 1000)


_DRAWN = ("Plan ready", "Not executable")
"""How a drawn plan's motion line starts: ready, or drawn but not executable."""


async def plan_job(page, job: TabJob, current_task: str, timeout_s: float) -> tuple[str | None, float]:
    """Pick ``job``'s scene, click *Plan* and wait for the plan to be drawn or refused:
    (None when drawn, else why not in words; seconds from the click)."""
    await _choose(page, job, current_task, timeout_s)
    t = time.perf_counter()
    await page.get_by_role("button", name="Plan", exact=True).click()
    hit, _ = await wait_text(page, [*_DRAWN, "Could not plan", "Planning failed"], timeout_s)
    dt = time.perf_counter() - t
    if hit in _DRAWN:
        return None, dt
    return f"{job.task} seed {job.seed}: " + (f"{hit!r}" if hit else f"no plan in {timeout_s:.0f} s"), dt


async def _open(browser, url: str, timeout_s: float, draw_3d: bool):
    """A new page (its own browser context) on the studio, once its first detections show."""
    from playwright.async_api import expect

    ctx = await browser.new_context(viewport={"width": 1000, "height": 760})
    page = await ctx.new_page()
    page.set_default_timeout(timeout_s * 1000)  # a click waits for a stable frame: slow under load
    if not draw_3d:
        await page.add_init_script(SKIP_DRAWS_JS)
    await page.goto(url)
    await expect(page.get_by_text("detected", exact=False).first).to_be_visible(timeout=timeout_s * 1000)
    return ctx, page


async def _tab(
    page, k: int, jobs: list[TabJob], first_task: str, forward: bool, timeout_s: float, screenshot: Path | None = None
) -> TabResult:
    from playwright.async_api import expect

    res = TabResult(k)
    rows = page.locator("td").filter(has_text=PLAN_ID_CELL)
    final = page.locator("td").filter(has_text=_FINAL_CELL)
    try:
        task = first_task
        for job in jobs:
            why, dt = await plan_job(page, job, task, timeout_s)
            task = job.task
            if why:
                res.errors.append(why)
                continue
            res.plan_s.append(dt)
            if forward:
                n = await rows.count()
                button = page.get_by_role("button", name="Forward plan")
                await expect(button).to_be_enabled(timeout=timeout_s * 1000)
                await button.click()
                await expect(rows).to_have_count(n + 1, timeout=timeout_s * 1000)
    except Exception as e:  # a tab that breaks is reported; the others go on
        res.errors.append(f"tab {k} stopped: {type(e).__name__}: {str(e).splitlines()[0][:200]}")
    if forward:
        try:
            res.forwarded = await rows.count()
            deadline = time.monotonic() + timeout_s
            while (n := await final.count()) < res.forwarded and time.monotonic() < deadline:
                await page.wait_for_timeout(250)
            res.final_in_page = n
        except Exception as e:
            res.errors.append(f"tab {k}: its Robots table could not be read: {type(e).__name__}")
    if screenshot is not None:
        for button in await page.locator(".mantine-Notification-root button").all():  # e.g. "software WebGL"
            await button.click()
        last = final if await final.count() else page.get_by_text("Robots (Zenoh)")
        await last.last.scroll_into_view_if_needed()
        await page.wait_for_timeout(1500)  # software WebGL needs a moment to draw the meshes
        await page.screenshot(path=str(screenshot))
    return res


async def _run(
    url: str,
    jobs: list[list[TabJob]],
    first_task: str,
    forward: bool,
    timeout_s: float,
    warmup: TabJob | None,
    draw_3d: bool,
    screenshot: Path | None,
) -> list[TabResult]:
    from playwright.async_api import async_playwright

    async with async_playwright() as p:
        browser = await p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            # Every tab opens first, then all plan together.
            pages = [await _open(browser, url, timeout_s, draw_3d) for _ in jobs]
            if warmup is not None:  # the studio's first plan loads its model: outside the figures
                w = await _tab(pages[0][1], -1, [warmup], first_task, False, timeout_s)
                if w.errors:
                    raise RuntimeError(f"the warm-up plan failed: {w.errors[0]}")
                first_tasks = [warmup.task] + [first_task] * (len(jobs) - 1)
            else:
                first_tasks = [first_task] * len(jobs)
            results = await asyncio.gather(
                *(
                    _tab(page, k, js, ft, forward, timeout_s, screenshot if k == 0 else None)
                    for k, ((_, page), js, ft) in enumerate(zip(pages, jobs, first_tasks))
                )
            )
            for ctx, _ in pages:
                await ctx.close()
            return list(results)
        finally:
            await browser.close()


def run_tabs(
    url: str,
    jobs: list[list[TabJob]],
    first_task: str,
    forward: bool = True,
    timeout_s: float = 300.0,
    warmup: TabJob | None = None,
    draw_3d: bool = True,
    screenshot: Path | None = None,
) -> list[TabResult]:
    """Open ``len(jobs)`` tabs on the studio at ``url`` (whose tabs open on ``first_task``), then
    have them all work through their jobs at once; ``forward``: forward each plan to the
    executor the Robots panel offers (the studio runs with ``--zenoh``) and wait for the final
    states in the page. ``warmup``: a plan the first tab makes before the others start, outside
    the results (the studio loads its model on its first plan). ``draw_3d=False`` makes the
    pages' WebGL draw calls no-ops (the 3D scene is still sent, built and uploaded; measured
    here: 4 idle tabs cost Chromium 190 % of a core drawing, 6.5 % not). ``screenshot``: the
    first tab's page, its Robots folder in view, at its end. Each wait is bounded by
    ``timeout_s``."""
    if why := browser_unavailable():
        raise RuntimeError(f"browser tabs cannot run: {why}")
    # On a thread of its own: the caller's thread may run an event loop already (Playwright's
    # sync API, as pytest-playwright uses it, keeps one).
    with ThreadPoolExecutor(1, thread_name_prefix="browser-tabs") as pool:
        return pool.submit(
            asyncio.run, _run(url, jobs, first_task, forward, timeout_s, warmup, draw_3d, screenshot)
        ).result()


async def _plan_latency(url: str, jobs: list[TabJob], first_task: str, timeout_s: float) -> dict:
    """One tab, WebGL on: each job planned by a click, then λ moved by its slider's keys."""
    from playwright.async_api import async_playwright

    plan_s, lam_s, errors = [], [], []
    async with async_playwright() as p:
        browser = await p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            t = time.perf_counter()
            ctx, page = await _open(browser, url, timeout_s, draw_3d=True)
            first_screen_s = time.perf_counter() - t
            thumb = page.locator(
                ".mantine-Flex-root:has(label:text-is('λ (prior weight)')) .mantine-Slider-thumb"
            ).first
            task = first_task
            for job in jobs:
                why, dt = await plan_job(page, job, task, timeout_s)
                task = job.task
                if why:
                    errors.append(why)
                    continue
                plan_s.append(dt)
                line = page.get_by_text("reprojection RMS", exact=False).first
                before = (await line.inner_text()).split("\n")[0]
                lam = float(await labelled_input(page, "λ (prior weight)").input_value() or 1.0)
                await thumb.focus()
                t = time.perf_counter()
                await thumb.press("Home" if lam > 5.0 else "End")  # λ to 0, or to 10: one re-tune
                ms = await page.evaluate(_WAIT_REDRAWN_JS, [before, "reprojection RMS", timeout_s * 1000.0])
                if ms is None:
                    errors.append(f"{job.task} seed {job.seed}: λ change not redrawn in time")
                else:
                    lam_s.append(time.perf_counter() - t)
            await ctx.close()
        finally:
            await browser.close()
    return {"first_screen_s": first_screen_s, "plan_s": plan_s, "lam_s": lam_s, "errors": errors}


def run_plan_latency(url: str, jobs: list[TabJob], first_task: str, timeout_s: float = 120.0) -> dict:
    """Open one tab on the studio at ``url`` (whose tabs open on ``first_task``), its WebGL
    drawing, and plan each of ``jobs`` by clicking *Plan*; after each plan move λ with the
    slider's keyboard (to its end, then its start) and wait for the lifting's line to be
    redrawn. Returns {first_screen_s (page opened → first detections shown), plan_s (click →
    "Plan ready"), lam_s (key → redrawn), errors}."""
    if why := browser_unavailable():
        raise RuntimeError(f"a browser tab cannot run: {why}")
    with ThreadPoolExecutor(1, thread_name_prefix="browser-tab") as pool:
        return pool.submit(asyncio.run, _plan_latency(url, jobs, first_task, timeout_s)).result()
