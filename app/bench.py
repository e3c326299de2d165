"""``sadiff-bench``: the studio's latencies here; the model and lifting benchmarks in
:mod:`sadiff_core.model.cli` (this entry point lives in ``app`` so that ``sadiff_core`` never
imports the studio).

    sadiff-bench studio [--plans 50] [--json FILE]

drives the studio's own planning path in process — a real viser server and one tab's panels,
no browser — and reports, over ``--plans`` instructions on varied scenes:

- instruction → plan drawn (detection, flow sampling, lifting, motion, every image and glyph
  sent): median and p95 ms, and its stages;
- the λ re-solve (lifting from the same flows, redrawn) and the motion re-plan after it: median
  and p95 ms;
- the process's resident memory after the warm-up plan and after the last, to show it does not grow.

    sadiff-bench compound [--seeds 0-9] [--json FILE]

runs each long-horizon scene's own instruction through the studio's decomposer and
step-by-step planning and execution (:meth:`app.session.Session.plan_sequence`) and reports,
per scene: how often the decomposition matches the scene's ground-truth subtasks, how often
each step's own goal holds after it ran, and how often the whole task succeeded.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["main", "run_studio_bench"]

TASKS = ("pick_block_plate", "push_puck", "open_drawer", "open_cabinet_door", "pour_cup_bowl")


def _rss_mib() -> float:
    """Resident memory of this process now (Linux /proc), MiB."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stats(xs: list[float]) -> dict:
    a = np.asarray(xs, float)
    return {"median_ms": float(np.median(a)), "p95_ms": float(np.percentile(a, 95)), "n": int(len(a))}


def run_studio_bench(plans: int = 50, checkpoint: str | None = None, threads: int | None = None,
                     progress: bool = True) -> dict:
    """Plan ``plans`` instructions through one tab's panels; see the module docstring."""
    import torch
    from tqdm import tqdm

    from app.config import StudioConfig
    from app.studio import StudioApp

    if threads:
        torch.set_num_threads(threads)
    kw = {} if checkpoint is None else {"checkpoint": checkpoint}
    plan_ms, relift_ms, motion_ms, stage_s = [], [], [], []
    with StudioApp(StudioConfig(port=_free_port(), task=TASKS[0], seed=0, **kw)) as app:
        p = app.new_tab(app.server.gui, app.server.scene)
        p.plan(p.session.episode.instruction)  # warm-up: loads the model, first-call costs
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
    stages = {k: float(np.median([s[k] for s in stage_s if k in s]) * 1000) for k in sorted({k for s in stage_s for k in s})}
    return {"plans": plans, "planned": len(stage_s), "threads": torch.get_num_threads(),
            "instruction_to_plan_drawn": _stats(plan_ms), "stage_median_ms": stages,
            "relift_redrawn": _stats(relift_ms), "motion_replan": _stats(motion_ms),
            "rss_mib": {"after_warmup": rss_warm, "after_all": rss_end, "growth": rss_end - rss_warm,
                        "trace": rss_trace + [(plans, rss_end)]}}


def run_compound_bench(seeds: list[int], checkpoint: str | None = None, progress: bool = True) -> dict:
    """Decompose, plan and run every compound scene on ``seeds``; see the module docstring."""
    from tqdm import tqdm

    from app.config import StudioConfig
    from app.gl_thread import GLThread
    from app.session import Session
    from sadiff_core.planner import PlannerConfig
    from scenes.registry import compound_task_names

    cfg = StudioConfig(**({} if checkpoint is None else {"checkpoint": checkpoint}))
    gl = GLThread()
    rows, out = [], {}
    try:
        s = Session(cfg, gl)
        jobs = [(t, seed) for t in compound_task_names() for seed in seeds]
        for task, seed in tqdm(jobs, desc="compound", disable=not progress):
            ep = s.load(task, seed, "train")
            truth = ep.layout.params["subtasks"]
            t = time.perf_counter()
            try:
                subtasks = s.decompose(ep.instruction)
            except Exception as e:
                rows.append({"task": task, "seed": seed, "error": str(e)})
                continue
            got = [(st.skill, st.target) for st in subtasks]
            right = got == [(g["skill"], g["target"]) for g in truth] and all(
                st.reference == g["reference"] for st, g in zip(subtasks, truth) if g["skill"] == "pick_place")
            stages = s.plan_sequence(ep.instruction, subtasks, PlannerConfig(return_intermediates=False))
            rows.append({"task": task, "seed": seed, "instruction": ep.instruction, "decomposed": right,
                         "steps": [st.subtask.to_dict() for st in stages],
                         "goal_met": [st.goal_met for st in stages], "errors": [st.error for st in stages],
                         "success": bool(s.playback is not None and s.playback.success),
                         "wall_s": time.perf_counter() - t})
    finally:
        gl.close()
    for task in dict.fromkeys(r["task"] for r in rows):
        rs = [r for r in rows if r["task"] == task]
        n_steps = max(len(r.get("goal_met", [])) for r in rs)
        out[task] = {"n": len(rs), "decomposed": sum(bool(r.get("decomposed")) for r in rs),
                     "step_goal_met": [sum(bool(r.get("goal_met", [None] * n_steps)[k]) for r in rs
                                           if k < len(r.get("goal_met", []))) for k in range(n_steps)],
                     "success": sum(r.get("success", False) for r in rs),
                     "median_wall_s": float(np.median([r["wall_s"] for r in rs if "wall_s" in r] or [0.0]))}
    return {"seeds": seeds, "tasks": out, "rollouts": rows}


def format_compound_bench(r: dict) -> str:
    lines = ["| scene | decomposed as the scene's subtasks | step goals met | whole task | median s |",
             "|---|---|---|---|---|"]
    for task, t in r["tasks"].items():
        n = t["n"]
        steps = " · ".join(f"{k + 1}: {m}/{n}" for k, m in enumerate(t["step_goal_met"]))
        lines.append(f"| {task} | {t['decomposed']}/{n} | {steps} | {t['success']}/{n} | {t['median_wall_s']:.1f} |")
    return "\n".join(lines)


def format_studio_bench(r: dict) -> str:
    a, b, c = r["instruction_to_plan_drawn"], r["relift_redrawn"], r["motion_replan"]
    lines = [f"### studio ({r['planned']} of {r['plans']} plans made, torch threads {r['threads']})", "",
             "| path | median ms | p95 ms |", "|---|---|---|",
             f"| instruction → plan drawn | {a['median_ms']:.0f} | {a['p95_ms']:.0f} |",
             f"| λ change → lifting re-solved and drawn | {b['median_ms']:.0f} | {b['p95_ms']:.0f} |",
             f"| … then the motion re-planned | {c['median_ms']:.0f} | {c['p95_ms']:.0f} |", "",
             "Stages (median ms): " + ", ".join(f"{k} {v:.0f}" for k, v in r["stage_median_ms"].items()), "",
             f"Resident memory: {r['rss_mib']['after_warmup']:.0f} MiB after the warm-up plan, "
             f"{r['rss_mib']['after_all']:.0f} MiB after all ({r['rss_mib']['growth']:+.0f} MiB); after n plans: "
             + ", ".join(f"{n}: {m:.0f}" for n, m in r["rss_mib"].get("trace", [])) + " MiB."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "compound":
        return compound_main(argv[1:])
    if argv and argv[0] == "zenoh":
        from app.bench_zenoh import main as zenoh_main

        return zenoh_main(argv[1:])
    if not argv or argv[0] != "studio":
        from sadiff_core.model.cli import bench_main

        return bench_main(argv)
    ap = argparse.ArgumentParser(prog="sadiff-bench studio", description=__doc__.split("\n\n")[1])
    ap.add_argument("--plans", type=int, default=50, help="instructions planned (default 50)")
    ap.add_argument("--checkpoint", default=None, help="flow model (default checkpoints/sadiff_flow)")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    ap.add_argument("--json", type=Path, default=None, help="write the figures as JSON here")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv[1:])
    if args.plans < 1:
        ap.error(f"--plans must be ≥ 1, got {args.plans}")
    os.environ.setdefault("MUJOCO_GL", "egl")
    r = run_studio_bench(args.plans, args.checkpoint, args.threads, progress=not args.no_progress)
    _report(format_studio_bench(r), r, args.json)
    return 0


def _report(text: str, r: dict, path: Path | None) -> None:
    print(text)
    if path:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(r, indent=1))
        print(f"wrote {path}")


def compound_main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="sadiff-bench compound",
                                 description="Long-horizon scenes: decomposition, each step's goal, the whole task.")
    ap.add_argument("--seeds", default="0-9", help="seeds, e.g. 0-9 or 1,4,7 (default 0-9)")
    ap.add_argument("--checkpoint", default=None, help="flow model (default checkpoints/sadiff_flow)")
    ap.add_argument("--json", type=Path, default=None, help="write the figures and every rollout as JSON here")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    try:
        seeds = _seeds(args.seeds)
    except ValueError:
        ap.error(f"--seeds must look like 0-9 or 1,4,7 (non-negative integers), got {args.seeds!r}")
    os.environ.setdefault("MUJOCO_GL", "egl")
    r = run_compound_bench(seeds, args.checkpoint, progress=not args.no_progress)
    _report(format_compound_bench(r), r, args.json)
    return 0


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        lo, hi = int(a), int(b or a)
        if lo < 0 or hi < lo:
            raise ValueError(text)
        out += range(lo, hi + 1)
    return out


if __name__ == "__main__":
    raise SystemExit(main())
