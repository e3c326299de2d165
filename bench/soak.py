"""``sadiff-bench soak``: a studio left running while operators open, use and close its tabs.

One studio in this process (so that its live ``Session`` objects can be counted) and ``--tabs``
real Chromium tabs of Debian's (Playwright, WebGL's draw calls left out: the page, its scene
graph and every message are real, the software rasterising would only slow the studio's two
cores). Each tab cycles as an operator does, until ``--minutes`` have passed:

open the page → pick a scene (task and seed) → *Plan* → move λ (the slider's End key) →
*Run in MuJoCo* and wait for the verdict → with ``--zenoh``, *Forward plan* to an executor
(its own process) → reload the page → close it.

Every minute it samples the studio process: resident memory, threads, open file descriptors,
live ``Session`` objects, tabs open, cycles and plans done. It reports the resident memory's
slope (MiB per hour, least squares over the samples after ``--warmup-minutes``), the growth of
threads, descriptors and sessions over the same span, the plan latency (click → "Plan ready")
median and p95 per quarter of the run and the drift of the p95 from the first quarter to the
last, the sampler's queue waits per tab, and, with ``--zenoh``, the forwarded plans that never
reached a final state in the executor's journal ("lost").

``--churn N`` measures tab churn alone: ``server.py`` in its own process, N tabs opened and
closed one after another (every 4th closed while its tab is being built), the server's
resident memory after each.

Another mode, ``--fairness``, needs no browser: ``--tabs`` sessions of the studio plan in
loops at once and each tab's waits for the sampler are compared (issue 21's goal: every tab's
median wait within 1.5× of the others').
"""

from __future__ import annotations

import asyncio
import gc
import json
import os
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["run_soak", "format_soak", "run_churn", "format_churn", "run_fairness", "format_fairness", "main"]

SCENES = ("pick_block_plate", "push_puck", "open_drawer", "pour_cup_bowl", "open_cabinet_door")
"""One task per skill; the tabs take them in turn with seeds 60000– (no run here tunes on them)."""


def _proc_stats() -> dict:
    with open("/proc/self/status") as f:
        status = dict(line.split(":", 1) for line in f)
    return {
        "rss_mib": int(status["VmRSS"].split()[0]) / 1024,
        "threads": int(status["Threads"]),
        "fds": len(os.listdir("/proc/self/fd")),
    }


def _live_sessions() -> int:
    from app.session import Session

    gc.collect()
    return sum(1 for o in gc.get_objects() if type(o) is Session)


def _slope_per_hour(t_min: list[float], y: list[float]) -> float | None:
    """Least-squares slope of ``y`` against time, per hour (None with fewer than 3 points)."""
    if len(t_min) < 3:
        return None
    return float(np.polyfit(np.asarray(t_min) / 60.0, np.asarray(y), 1)[0])


def _pct(seconds: list[float]) -> dict:
    from bench.studio import latency_stats

    return latency_stats([1000.0 * x for x in seconds])


@dataclass
class _Tally:
    cycles: int = 0
    plans: list[tuple[float, float]] = field(default_factory=list)  # (minute, seconds click → Plan ready)
    runs: int = 0
    forwarded: int = 0  # plans the Robots table listed as sent
    errors: list[str] = field(default_factory=list)


async def _cycle(browser, url: str, k: int, n: int, forward: bool, timeout_s: float, tally: _Tally, t0: float) -> None:
    """One operator's visit: open, plan, tune, run, (forward,) reload, close."""
    from playwright.async_api import expect

    from bench.browser_tabs import PLAN_ID_CELL, SKIP_DRAWS_JS, TabJob, plan_job, wait_text
    from scenes.registry import make_episode

    task = SCENES[(k + n) % len(SCENES)]
    seed = 60_000 + 100 * k + n
    job = TabJob(task, seed, make_episode(task, seed).instruction)
    ctx = await browser.new_context(viewport={"width": 1000, "height": 760})
    try:
        await ctx.add_init_script(SKIP_DRAWS_JS)
        page = await ctx.new_page()
        page.set_default_timeout(timeout_s * 1000)
        await page.goto(url)
        await expect(page.get_by_text("detected", exact=False).first).to_be_visible(timeout=timeout_s * 1000)
        why, dt = await plan_job(page, job, SCENES[0], timeout_s)
        if why:
            tally.errors.append(why)
        else:
            tally.plans.append(((time.monotonic() - t0) / 60.0, dt))
            rms = page.get_by_text("reprojection RMS", exact=False)
            before = await rms.inner_text()
            thumb = page.locator(".mantine-Flex-root:has(label:text-is('λ (prior weight)')) .mantine-Slider-thumb")
            await thumb.first.focus()
            await thumb.first.press("End")
            await expect(rms).not_to_have_text(before, timeout=timeout_s * 1000)
            await page.get_by_role("button", name="Run in MuJoCo").click()
            hit, _ = await wait_text(page, ["by the task's physical predicate", "Run failed"], timeout_s)
            if hit != "by the task's physical predicate":
                tally.errors.append(f"{task} seed {seed}: the run gave {hit!r}")
            else:
                tally.runs += 1
            if forward:
                button = page.get_by_role("button", name="Forward plan")
                await expect(button).to_be_enabled(timeout=timeout_s * 1000)
                await button.click()
                rows = page.locator("td").filter(has_text=PLAN_ID_CELL)  # the Robots table's plan ids
                await expect(rows).to_have_count(1, timeout=timeout_s * 1000)
                tally.forwarded += 1
        await page.reload()
        await expect(page.get_by_text("detected", exact=False).first).to_be_visible(timeout=timeout_s * 1000)
        tally.cycles += 1
    except Exception as e:  # a broken cycle is counted and the tab goes on with the next
        tally.errors.append(f"tab {k} cycle {n}: {type(e).__name__}: {str(e).splitlines()[0][:160]}")
    finally:
        await ctx.close()


async def _tabs(url: str, tabs: int, minutes: float, forward: bool, timeout_s: float, tally: _Tally, t0: float):
    from playwright.async_api import async_playwright

    from bench.browser_tabs import CHROMIUM, CHROMIUM_ARGS

    async with async_playwright() as p:
        browser = await p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:

            async def tab(k: int) -> None:
                n = 0
                while time.monotonic() - t0 < minutes * 60:
                    await _cycle(browser, url, k, n, forward, timeout_s, tally, t0)
                    n += 1

            await asyncio.gather(*(tab(k) for k in range(tabs)))
        finally:
            await browser.close()


def run_soak(
    minutes: float = 30.0,
    tabs: int = 4,
    zenoh: bool = False,
    warmup_minutes: float = 5.0,
    sample_every_s: float = 60.0,
    timeout_s: float = 120.0,
    progress: bool = True,
) -> dict:
    """Run the soak (see the module docstring) and return its figures."""
    from app.config import StudioConfig
    from app.studio import StudioApp
    from bench.ports import free_port

    zport = free_port() if zenoh else 7447
    cfg = StudioConfig(port=free_port(), task=SCENES[0], seed=0, shadows=False, zenoh=zenoh, zenoh_port=zport)
    samples: list[dict] = []
    tally = _Tally()
    executor = None
    state_dir = tempfile.mkdtemp(prefix="sadiff-soak-")
    with StudioApp(cfg) as app:
        t0 = time.monotonic()

        def snapshot() -> dict:
            return {
                "minute": (time.monotonic() - t0) / 60.0,
                **_proc_stats(),
                "sessions": _live_sessions(),
                "tabs_open": len(app.tabs),
                "cycles": tally.cycles,
                "plans": len(tally.plans),
            }

        try:
            if zenoh:
                from bench.zenoh_link import spawn_module, wait_for

                executor = spawn_module(
                    "sadiff_core.remote.executor", "--robot", "panda", "--name", "soak-arm", "--port", str(zport),
                    "--state-dir", state_dir,
                )  # fmt: skip
                wait_for(lambda: "soak-arm" in app.executors.executors(), 120, "the executor")
                t0 = time.monotonic()
            stop = threading.Event()

            def sample() -> None:
                while True:
                    s = snapshot()
                    samples.append(s)
                    if progress:
                        print(
                            f"soak {s['minute']:5.1f} min: rss {s['rss_mib']:.0f} MiB, threads {s['threads']}, fds "
                            f"{s['fds']}, sessions {s['sessions']} ({s['tabs_open']} tabs open), {s['cycles']} "
                            f"cycles, {s['plans']} plans, {len(tally.errors)} errors",
                            flush=True,
                        )
                    if stop.wait(sample_every_s):
                        return

            sampler = threading.Thread(target=sample, daemon=True)
            sampler.start()
            try:
                asyncio.run(_tabs(app.url, tabs, minutes, zenoh, timeout_s, tally, t0))
            finally:
                stop.set()
                sampler.join()
            time.sleep(2.0)  # the last tabs' disconnects
            samples.append(snapshot())
            lost = None
            if zenoh:  # every plan the tabs sent must reach a final state in the executor
                from sadiff_core.remote.status import FINAL_STATES

                def finals() -> int:
                    return sum(1 for st in app.executors.statuses().values() if st.state in FINAL_STATES)

                deadline = time.monotonic() + 300
                while finals() < tally.forwarded and time.monotonic() < deadline:
                    time.sleep(1.0)
                lost = max(tally.forwarded - finals(), 0)
            waits = list(app.planner.queue.waits)
        finally:
            if executor is not None:
                from bench.zenoh_link import stop_processes

                stop_processes([executor])

    after = [s for s in samples if s["minute"] >= warmup_minutes] or samples
    t = [s["minute"] for s in after]
    quarters = []
    total = samples[-1]["minute"]
    for q in range(4):
        lo, hi = total * q / 4, total * (q + 1) / 4
        quarters.append(_pct([dt for m, dt in tally.plans if lo <= m < hi or (q == 3 and m >= hi)]))
    p95s = [q["p95_ms"] for q in quarters]
    drift = (p95s[3] / p95s[0] - 1.0) if p95s[0] and p95s[3] else None
    by_tab: dict = {}
    for tab, w in waits:
        by_tab.setdefault(str(tab), []).append(w)
    return {
        "minutes": total,
        "tabs": tabs,
        "zenoh": zenoh,
        "warmup_minutes": warmup_minutes,
        "cycles": tally.cycles,
        "plans": len(tally.plans),
        "runs": tally.runs,
        "errors": tally.errors[:50],
        "error_count": len(tally.errors),
        "samples": samples,
        "rss_slope_mib_per_hour": _slope_per_hour(t, [s["rss_mib"] for s in after]),
        "growth_after_warmup": {k: after[-1][k] - after[0][k] for k in ("rss_mib", "threads", "fds", "sessions")},
        "plan_latency": _pct([dt for _, dt in tally.plans]),
        "plan_latency_quarters": quarters,
        "plan_p95_drift": drift,
        "queue_wait_median_ms": {k: float(np.median(v) * 1000) for k, v in by_tab.items()} if by_tab else {},
        "forwarded": tally.forwarded,
        "lost": lost,
    }


def format_soak(r: dict) -> str:
    g = r["growth_after_warmup"]
    pl = r["plan_latency"]
    q = r["plan_latency_quarters"]
    slope = r["rss_slope_mib_per_hour"]
    lines = [
        f"### soak ({r['minutes']:.1f} min, {r['tabs']} Chromium tabs{', Zenoh executor' if r['zenoh'] else ''})",
        "",
        f"{r['cycles']} tab cycles, {r['plans']} plans, {r['runs']} runs in MuJoCo, {r['error_count']} errors.",
        "",
        "| minute | RSS MiB | threads | fds | live sessions | tabs open | cycles | plans |",
        "|---|---|---|---|---|---|---|---|",
        *(
            f"| {s['minute']:.1f} | {s['rss_mib']:.0f} | {s['threads']} | {s['fds']} | {s['sessions']} | "
            f"{s['tabs_open']} | {s['cycles']} | {s['plans']} |"
            for s in r["samples"]
        ),
        "",
        f"After the first {r['warmup_minutes']:g} min: resident memory "
        + (f"{slope:+.1f} MiB per hour (least squares)" if slope is not None else "slope n/a (too few samples)")
        + f", {g['rss_mib']:+.0f} MiB in all; threads {g['threads']:+d}, descriptors {g['fds']:+d}, "
        f"live sessions {g['sessions']:+d}.",
        f"Plan (click → Plan ready): median {pl['median_ms']:.0f} ms, p95 {pl['p95_ms']:.0f} ms; p95 by quarter "
        + ", ".join(f"{x['p95_ms']:.0f}" if x["p95_ms"] else "n/a" for x in q)
        + (f" ms: drift {100 * r['plan_p95_drift']:+.0f} % first → last." if r["plan_p95_drift"] is not None else "."),
    ]
    if r["zenoh"]:
        lines.append(f"Forwarded {r['forwarded']} plans; {r['lost']} never reached a final state.")
    if r["errors"]:
        lines += ["", "Errors (first few):", *(f"- {e}" for e in r["errors"][:10])]
    return "\n".join(lines)


def run_churn(tabs: int = 100, early_every: int = 4, timeout_s: float = 120.0, progress: bool = True) -> dict:
    """Tab churn as issue 21 measured it: ``server.py`` in its own process and ``tabs`` Chromium
    tabs opened one after another, each until its panel shows and then closed; every
    ``early_every``-th is closed 1 s after it was opened instead (while its tab is being built).
    The server's resident memory is read from ``/proc`` after each tab."""
    from playwright.sync_api import expect, sync_playwright

    from bench.browser_tabs import CHROMIUM, CHROMIUM_ARGS, SKIP_DRAWS_JS, start_studio, stop_process
    from bench.ports import free_port

    def rss(pid: int) -> float:
        with open(f"/proc/{pid}/status") as f:
            return next(int(line.split()[1]) / 1024 for line in f if line.startswith("VmRSS"))

    port = free_port()
    proc = start_studio(port, "--task", SCENES[0], "--seed", "0", timeout_s=180)
    trace: list[float] = []
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
            for k in range(tabs):
                page = browser.new_page(viewport={"width": 1000, "height": 760})
                page.add_init_script(SKIP_DRAWS_JS)
                page.goto(f"http://127.0.0.1:{port}")
                if early_every and k % early_every == early_every - 1:
                    page.wait_for_timeout(1000)
                else:
                    expect(page.get_by_text("detected", exact=False).first).to_be_visible(timeout=timeout_s * 1000)
                page.close()
                time.sleep(0.5)  # the disconnect reaches the studio
                trace.append(rss(proc.pid))
                if progress and (k + 1) % 10 == 0:
                    print(f"churn: {k + 1} tabs, rss {trace[-1]:.0f} MiB", flush=True)
            browser.close()
        time.sleep(3.0)
        trace.append(rss(proc.pid))
    finally:
        stop_process(proc)
    n = len(trace) - 1
    return {
        "tabs": tabs,
        "early_every": early_every,
        "rss_after_first_tab_mib": trace[0],
        "rss_end_mib": trace[-1],
        "mib_per_tab": (trace[-1] - trace[0]) / max(n - 1, 1),
        "mib_per_tab_after_10": (trace[-1] - trace[9]) / max(n - 10, 1) if n > 10 else None,
        "trace_mib": trace,
    }


def format_churn(r: dict) -> str:
    after10 = r["mib_per_tab_after_10"]
    return (
        f"### tab churn ({r['tabs']} tabs opened and closed in turn, every {r['early_every']}th closed while "
        f"being built; server.py in its own process)\n\n"
        f"Resident memory {r['rss_after_first_tab_mib']:.0f} MiB after the first tab, {r['rss_end_mib']:.0f} MiB "
        f"after the last: {r['mib_per_tab']:+.3f} MiB per tab (goal ≤ 0.2)"
        + (f"; {after10:+.3f} MiB per tab after the first 10." if after10 is not None else ".")
        + "\nAfter every 10 tabs: "
        + ", ".join(f"{m:.0f}" for m in r["trace_mib"][9::10])
        + " MiB."
    )


def run_fairness(tabs: int = 4, plans: int = 12) -> dict:
    """``tabs`` sessions of one studio plan in loops at once (``plans`` each, the five skills in
    turn, tab k starting at the k-th): each tab opens its next scene and plans it, back to back.
    Each tab's waits for the sampler come from :attr:`app.plan_queue.PlanQueue.waits`."""
    from app.config import StudioConfig
    from app.session import Session
    from app.studio import StudioApp
    from bench.ports import free_port

    cfg = StudioConfig(port=free_port(), task=SCENES[0], seed=0, max_plans_per_minute=0)
    with StudioApp(cfg) as app:
        sessions = [Session(app.config, app.gl, app.detector, app.planner, tab=100 + k) for k in range(tabs)]
        app.planner.queue.waits.clear()
        errors: list[str] = []
        barrier = threading.Barrier(tabs)

        def loop(k: int) -> None:
            s = sessions[k]
            barrier.wait()
            for j in range(plans):  # every tab goes through the same mix of skills, each from its own place
                try:
                    ep = s.load(SCENES[(k + j) % len(SCENES)], 61_000 + 100 * k + j, "train")
                    s.plan_instruction(ep.instruction)
                except Exception as e:
                    errors.append(f"tab {k}: {e}")

        threads = [threading.Thread(target=loop, args=(k,)) for k in range(tabs)]
        t = time.perf_counter()
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        wall = time.perf_counter() - t
        waits = [(tab, w) for tab, w in app.planner.queue.waits if isinstance(tab, int) and tab >= 100]
    med = {}
    for k in range(tabs):
        ws = [w for tab, w in waits if tab == 100 + k]
        med[k] = float(np.median(ws) * 1000) if ws else None
    vals = [v for v in med.values() if v is not None]
    ratio = max(vals) / min(vals) if vals and min(vals) > 0 else None
    return {"tabs": tabs, "plans_per_tab": plans, "wall_s": wall, "median_wait_ms": med, "max_over_min": ratio,
            "errors": errors}  # fmt: skip


def format_fairness(r: dict) -> str:
    m = r["median_wait_ms"]
    return (
        f"### fairness ({r['tabs']} tabs planning in loops, {r['plans_per_tab']} plans each, {r['wall_s']:.0f} s)\n\n"
        + "| tab | median wait for the sampler, ms |\n|---|---|\n"
        + "\n".join(f"| {k} | {v:.0f} |" for k, v in m.items() if v is not None)
        + f"\n\nLongest median over shortest: {r['max_over_min']:.2f}× (goal ≤ 1.5×); {len(r['errors'])} errors."
    )


def main(argv: list[str]) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="sadiff-bench soak", description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=30.0, help="how long the tabs cycle (default 30)")
    ap.add_argument("--tabs", type=int, default=4, help="tabs cycling at once (default 4)")
    ap.add_argument("--zenoh", action="store_true", help="forward each plan to an executor (its own process)")
    ap.add_argument("--warmup-minutes", type=float, default=5.0, help="left out of the slope (default 5)")
    ap.add_argument("--fairness", action="store_true", help="no browser: --tabs sessions planning in loops")
    ap.add_argument("--churn", type=int, default=0, help="instead: N tabs opened and closed in turn (server.py)")
    ap.add_argument("--plans", type=int, default=12, help="with --fairness: plans per tab (default 12)")
    ap.add_argument("--json", type=Path, default=None, help="write the figures as JSON here")
    args = ap.parse_args(argv)
    if args.tabs < 1 or args.minutes <= 0 or args.plans < 1:
        ap.error("--tabs and --plans must be ≥ 1 and --minutes > 0")
    os.environ.setdefault("MUJOCO_GL", "egl")
    if args.fairness:
        r = run_fairness(args.tabs, args.plans)
        text = format_fairness(r)
    elif args.churn:
        r = run_churn(args.churn)
        text = format_churn(r)
    else:
        from bench.browser_tabs import browser_unavailable

        if why := browser_unavailable():
            ap.error(f"the soak needs a browser: {why}")
        r = run_soak(args.minutes, args.tabs, args.zenoh, args.warmup_minutes)
        text = format_soak(r)
    print(text)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(r, indent=2))
        print(f"wrote {args.json}")
    return 0
