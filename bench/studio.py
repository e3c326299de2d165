"""The studio's latencies and memory.

    sadiff-bench studio [--plans 50] [--browser] [--json FILE]

drives the studio's own planning path in process — a real viser server and one tab's panels,
no browser — and reports, over ``--plans`` instructions on varied scenes:

- instruction → plan drawn (detection, flow sampling, lifting, motion, every image and glyph
  sent): median and p95 ms, and its stages;
- the λ re-solve (lifting from the same flows, redrawn) and the motion re-plan after it: median
  and p95 ms;
- the cold start: the studio's construction with its warm-up (until it listens), then a new
  tab's first plan drawn;
- the process's resident memory after the warm-up plan and after the last, to show it does not grow.

``--browser`` measures the path an operator meets instead: ``server.py`` started as its own
process (its warm-up included), one real Chromium tab with its WebGL drawing (Debian's, in
software on this machine's cores), and over ``--plans`` plans on the five skills the click on
*Plan* → "Plan ready" in the page and the λ slider's key → the lifting's line redrawn.
"""

from __future__ import annotations

import os
import time

import numpy as np

from bench.ports import free_port

__all__ = [
    "TASKS",
    "run_studio_bench",
    "format_studio_bench",
    "run_studio_browser_bench",
    "format_studio_browser_bench",
    "latency_stats",
]

TASKS = ("pick_block_plate", "push_puck", "open_drawer", "open_cabinet_door", "pour_cup_bowl")


def _rss_mib() -> float:
    """Resident memory of this process now (Linux /proc), MiB."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def latency_stats(ms: list[float]) -> dict:
    """Median, p95 and count of latencies in ms (None for both when there are none)."""
    a = np.asarray(ms, float)
    if not len(a):
        return {"median_ms": None, "p95_ms": None, "n": 0}
    return {"median_ms": float(np.median(a)), "p95_ms": float(np.percentile(a, 95)), "n": int(len(a))}


def run_studio_bench(
    plans: int = 50, checkpoint: str | None = None, threads: int | None = None, progress: bool = True
) -> dict:
    """Plan ``plans`` instructions through one tab's panels; see the module docstring."""
    import torch
    from tqdm import tqdm

    from app.config import StudioConfig
    from app.studio import StudioApp

    if threads:
        torch.set_num_threads(threads)
    kw = {} if checkpoint is None else {"checkpoint": checkpoint}
    plan_ms, relift_ms, motion_ms, stage_s = [], [], [], []
    t_start = time.perf_counter()
    # No plan-rate cap: this measures one tab planning back to back, faster than an operator.
    with StudioApp(StudioConfig(port=free_port(), task=TASKS[0], seed=0, max_plans_per_minute=0, **kw)) as app:
        # The cold start as an operator meets it: the studio warms up (model, text encoder,
        # templates, one plan of the first scene) before it listens; then a tab opens and plans.
        serving_s = time.perf_counter() - t_start
        t = time.perf_counter()
        p = app.new_tab(app.server.gui, app.server.scene)
        p.plan(p.session.episode.instruction)
        cold = {"serving_s": serving_s, **app.warm_up_s, "first_plan_drawn_s": time.perf_counter() - t}
        rss_warm = _rss_mib()
        rss_trace = []  # (plans done, MiB) every 10 plans: a leak grows without bound, a cache levels off
        for i in tqdm(range(plans), desc="studio plans", disable=not progress):
            if i and i % 10 == 0:
                rss_trace.append((i, _rss_mib()))
            task, seed = TASKS[i % len(TASKS)], 50_000 + i  # seeds neither training (0–) nor held-out (100000–) used
            p.task.value = task  # the pickers rebuild the episode (not timed)
            p.seed.value = seed
            t = time.perf_counter()
            ok = p.plan(p.session.episode.instruction)
            plan_ms.append(1000 * (time.perf_counter() - t))
            if not ok:
                continue
            stage_s.append(p.session.plan.timings_s)
            p.planning.lam.value = 3.0 if p.planning.lam.value != 3.0 else 1.0  # fires the re-solve
            relift_ms.append(p.planning.last_resolve_ms["lifting"])
            motion_ms.append(p.planning.last_resolve_ms["motion"])
            p.planning.lam.value = 1.0
        rss_end = _rss_mib()
        p.planning.close()
    stages = {
        k: float(np.median([s[k] for s in stage_s if k in s]) * 1000) for k in sorted({k for s in stage_s for k in s})
    }
    return {
        "plans": plans,
        "planned": len(stage_s),
        "threads": torch.get_num_threads(),
        "cold_start": cold,
        "instruction_to_plan_drawn": latency_stats(plan_ms),
        "stage_median_ms": stages,
        "relift_redrawn": latency_stats(relift_ms),
        "motion_replan": latency_stats(motion_ms),
        "rss_mib": {
            "after_warmup": rss_warm,
            "after_all": rss_end,
            "growth": rss_end - rss_warm,
            "trace": rss_trace + [(plans, rss_end)],
        },
    }


def format_studio_bench(r: dict) -> str:
    a, b, c = r["instruction_to_plan_drawn"], r["relift_redrawn"], r["motion_replan"]
    cold = r["cold_start"]
    lines = [
        f"### studio ({r['planned']} of {r['plans']} plans made, torch threads {r['threads']})",
        "",
        "| path | median ms | p95 ms |",
        "|---|---|---|",
        f"| instruction → plan drawn | {a['median_ms']:.0f} | {a['p95_ms']:.0f} |",
        f"| λ change → lifting re-solved and drawn | {b['median_ms']:.0f} | {b['p95_ms']:.0f} |",
        f"| … then the motion re-planned | {c['median_ms']:.0f} | {c['p95_ms']:.0f} |",
        "",
        f"Cold start: {cold['serving_s'] + cold['first_plan_drawn_s']:.1f} s from the studio's start to a "
        f"first plan drawn in process (goal ≤ 3 s). It serves {cold['serving_s']:.1f} s after it is "
        f"started (the model, text encoder and templates loaded in {cold.get('load', float('nan')):.1f} s, "
        f"the first scene planned once in {cold.get('plan', float('nan')):.1f} s); a new tab's first plan "
        f"is drawn {cold['first_plan_drawn_s']:.2f} s after it opens.",
        "",
        "Stages (median ms): " + ", ".join(f"{k} {v:.0f}" for k, v in r["stage_median_ms"].items()),
        "",
        f"Resident memory: {r['rss_mib']['after_warmup']:.0f} MiB after the warm-up plan, "
        f"{r['rss_mib']['after_all']:.0f} MiB after all ({r['rss_mib']['growth']:+.0f} MiB); after n plans: "
        + ", ".join(f"{n}: {m:.0f}" for n, m in r["rss_mib"].get("trace", []))
        + " MiB.",
    ]
    return "\n".join(lines)


def run_studio_browser_bench(plans: int = 20, timeout_s: float = 120.0) -> dict:
    """The studio as a process and one Chromium tab; see the module docstring."""
    from bench.browser_tabs import TabJob, run_plan_latency, start_studio, stop_process
    from scenes.registry import make_episode

    jobs = [
        TabJob(TASKS[i % len(TASKS)], 50_000 + i, make_episode(TASKS[i % len(TASKS)], 50_000 + i).instruction)
        for i in range(plans)
    ]
    port = free_port()
    t = time.perf_counter()
    proc = start_studio(port, "--task", TASKS[0], "--seed", "0", "--max-plans-per-minute", "0", timeout_s=timeout_s)
    serving_s = time.perf_counter() - t
    try:
        r = run_plan_latency(f"http://127.0.0.1:{port}", jobs, TASKS[0], timeout_s)
    finally:
        stop_process(proc)
    ms = lambda xs: [1000 * x for x in xs]  # noqa: E731
    return {
        "plans": plans,
        "planned": len(r["plan_s"]),
        "process_start_to_serving_s": serving_s,
        "page_open_to_first_screen_s": r["first_screen_s"],
        "click_to_plan_ready": latency_stats(ms(r["plan_s"])) if r["plan_s"] else None,
        "lam_key_to_redrawn": latency_stats(ms(r["lam_s"])) if r["lam_s"] else None,
        "errors": r["errors"],
    }


def format_studio_browser_bench(r: dict) -> str:
    a, b = r["click_to_plan_ready"], r["lam_key_to_redrawn"]
    row = lambda name, x: f"| {name} | {x['median_ms']:.0f} | {x['p95_ms']:.0f} |" if x else f"| {name} | — | — |"  # noqa: E731
    lines = [
        f"### studio in a browser ({r['planned']} of {r['plans']} plans made; one Chromium tab, WebGL on)",
        "",
        "| path | median ms | p95 ms |",
        "|---|---|---|",
        row("click on Plan → “Plan ready” in the page", a),
        row("λ slider key → the lifting's line redrawn", b),
        "",
        f"`server.py` served {r['process_start_to_serving_s']:.1f} s after it was started (warm-up included); "
        f"the tab showed its first detections {r['page_open_to_first_screen_s']:.1f} s after it was opened.",
    ]
    if r["errors"]:
        lines += ["", "Not planned: " + "; ".join(r["errors"])]
    return "\n".join(lines)
