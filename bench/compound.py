"""The long-horizon scenes through the studio.

    sadiff-bench compound [--seeds 0-9] [--replans N] [--json FILE]

runs each long-horizon scene's own instruction through the studio's decomposer and
step-by-step planning and execution (:meth:`app.session.Session.plan_sequence`) and reports,
per scene: how often the decomposition matches the scene's ground-truth subtasks, how often
each step's own goal holds after it ran, and how often the whole task succeeded. With
``--replans N`` each step is re-planned from the camera where its goal is not seen met, up to
N times (the plans per step are reported).
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ["run_compound_bench", "format_compound_bench"]


def run_compound_bench(
    seeds: list[int], checkpoint: str | None = None, progress: bool = True, replans: int = 0
) -> dict:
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
                st.reference == g["reference"] for st, g in zip(subtasks, truth) if g["skill"] == "pick_place"
            )
            stages = s.plan_sequence(
                ep.instruction, subtasks, PlannerConfig(return_intermediates=False), replans=replans
            )
            rows.append(
                {
                    "task": task,
                    "seed": seed,
                    "instruction": ep.instruction,
                    "decomposed": right,
                    "steps": [st.subtask.to_dict() for st in stages],
                    "goal_met": [st.goal_met for st in stages],
                    "plans_per_step": [max(1, len(st.attempts)) if st.executed else 0 for st in stages],
                    "errors": [st.error for st in stages],
                    "success": bool(s.playback is not None and s.playback.success),
                    "wall_s": time.perf_counter() - t,
                }
            )
    finally:
        gl.close()
    for task in dict.fromkeys(r["task"] for r in rows):
        rs = [r for r in rows if r["task"] == task]
        n_steps = max(len(r.get("goal_met", [])) for r in rs)
        out[task] = {
            "n": len(rs),
            "decomposed": sum(bool(r.get("decomposed")) for r in rs),
            "step_goal_met": [
                sum(bool(r.get("goal_met", [None] * n_steps)[k]) for r in rs if k < len(r.get("goal_met", [])))
                for k in range(n_steps)
            ],
            "success": sum(r.get("success", False) for r in rs),
            "plans_per_step": float(np.mean([p for r in rs for p in r.get("plans_per_step", []) if p] or [0.0])),
            "median_wall_s": float(np.median([r["wall_s"] for r in rs if "wall_s" in r] or [0.0])),
        }
    return {"seeds": seeds, "replans": replans, "tasks": out, "rollouts": rows}


def format_compound_bench(r: dict) -> str:
    lines = [
        "| scene | decomposed as the scene's subtasks | step goals met | whole task | plans per step (mean) | median s |",
        "|---|---|---|---|---|---|",
    ]
    for task, t in r["tasks"].items():
        n = t["n"]
        steps = " · ".join(f"{k + 1}: {m}/{n}" for k, m in enumerate(t["step_goal_met"]))
        lines.append(
            f"| {task} | {t['decomposed']}/{n} | {steps} | {t['success']}/{n} | "
            f"{t.get('plans_per_step', 1.0):.2f} | {t['median_wall_s']:.1f} |"
        )
    return "\n".join(lines)
