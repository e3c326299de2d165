"""``sadiff-metaworld``: Meta-World on AVDC's protocol (:mod:`scenes.metaworld.protocol`),
the benchmark nobody here wrote.

    sadiff-metaworld experts [--tasks T …] [--seeds 0-24] [--workers 2] [--json FILE]
    sadiff-metaworld generate --out DIR [--demos-per-cell 5] [--tasks T …] [--cameras C …] [--size 128] [--workers 2]
    sadiff-metaworld eval --checkpoint DIR [--replans N] [--perception ground-truth|noisy] [--flows model|ground-truth] [--tasks T …]
                          [--cameras C …] [--seeds 0-24] [--workers 1] [--no-experts] [--json FILE]

``experts``: the scripted experts' ceiling on the protocol's episodes, in Meta-World's own
environment (``.venv-mw``): per task, success within 500 steps over the seeds, with 95 % Wilson
intervals, and the overall mean over tasks. The experts read the simulator's state, so the
camera does not change their episodes: one run per task and seed stands for its 3 cameras.

``generate``: the training demonstrations, K per task and camera from seeds ≥ 1000
(:mod:`sadiff_core.data.metaworld_generate`); resumable.

``eval``: the protocol's episodes planned and executed by the pipeline
(:mod:`sadiff_core.eval.metaworld_rollout`): a task's score is its mean over the cameras, the
overall score the mean of the task × camera cells (AVDC's ``org_results_mw.py``), beside AVDC's
published figures and the scripted experts' ceiling on the same seeds in the same environment.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from sadiff_core.data.cli import parse_seeds
from sadiff_core.eval.metaworld_rollout import MW_FLOWS, MW_PERCEPTIONS
from scenes.metaworld.client import MetaWorldEnv, MetaWorldError, map_in_workers
from scenes.metaworld.protocol import AVDC_OVERALL, AVDC_TASKS, CAMERAS, EVAL_SEEDS, MAX_STEPS, TASKS, wilson_interval

__all__ = ["main", "run_experts"]


def run_experts(tasks, seeds, workers: int = 2) -> dict:
    """The scripted experts on ``tasks`` × ``seeds`` (:func:`~scenes.metaworld.client.map_in_workers`).

    Returns:
        {"tasks": {task: {"successes", "n", "rate", "wilson95", "steps_median"}}, "overall",
        "episodes": [{task, seed, success, steps, error}], "wall_s"}.
    """
    t0 = time.perf_counter()

    def run_one(env: MetaWorldEnv, job: tuple) -> dict:
        task, seed = job
        try:
            env.reset(task, seed, CAMERAS[0])
            r = env.expert(MAX_STEPS)
            return {"task": task, "seed": seed, "success": r["success"], "steps": r["steps"], "error": ""}
        except MetaWorldError as e:  # a crash is a failure, as in AVDC's protocol
            return {"task": task, "seed": seed, "success": False, "steps": 0, "error": str(e)}

    episodes = map_in_workers(run_one, [(t, s) for t in tasks for s in seeds], workers)
    table = {}
    for task in tasks:
        eps = [e for e in episodes if e["task"] == task]
        k = sum(e["success"] for e in eps)
        steps = sorted(e["steps"] for e in eps if e["success"])
        table[task] = {
            "successes": k,
            "n": len(eps),
            "rate": k / len(eps),
            "wilson95": wilson_interval(k, len(eps)),
            "steps_median": steps[len(steps) // 2] if steps else None,
        }
    overall = sum(v["rate"] for v in table.values()) / len(table)
    total = sum(v["successes"] for v in table.values())
    return {
        "tasks": table,
        "overall": overall,
        "overall_wilson95": wilson_interval(total, len(episodes)),
        "episodes": episodes,
        "wall_s": time.perf_counter() - t0,
    }


def run_eval(checkpoint: Path, tasks, cameras, seeds, cfg, workers: int = 1, progress: bool = True) -> dict:
    """The pipeline on ``tasks`` × ``cameras`` × ``seeds`` (``cfg``: a
    :class:`~sadiff_core.eval.metaworld_rollout.MetaWorldRolloutConfig`).

    Returns:
        {"tasks": {task: {"rate", "cameras": {camera: rate}, "successes", "n", "wilson95"}},
        "overall" (mean of the cells), "overall_wilson95" (pooled), "episodes", "plan_s":
        {"first": median, "replan": median or None}, "wall_s"}.
    """
    from tqdm import tqdm

    from sadiff_core.eval.metaworld_rollout import run_episode
    from sadiff_core.planner import Planner

    t0 = time.perf_counter()
    planner = Planner.from_checkpoint(checkpoint, articulation=None)
    jobs = [(t, c, s) for t in tasks for c in cameras for s in seeds]
    bar = tqdm(total=len(jobs), desc="episodes", disable=not progress)

    def run_one(env: MetaWorldEnv, job: tuple) -> dict:
        task, camera, seed = job
        rec = run_episode(env, planner, task, seed, camera, cfg)
        bar.update(1)
        return rec

    episodes = map_in_workers(run_one, jobs, workers)
    bar.close()
    table, cells = {}, []
    for task in tasks:
        eps = [e for e in episodes if e["task"] == task]
        per_cam = {c: float(np.mean([e["success"] for e in eps if e["camera"] == c])) for c in cameras}
        cells += list(per_cam.values())
        k = sum(e["success"] for e in eps)
        table[task] = {
            "rate": float(np.mean(list(per_cam.values()))),
            "cameras": per_cam,
            "successes": k,
            "n": len(eps),
            "wilson95": wilson_interval(k, len(eps)),
        }
    first = [e["attempts"][0]["plan_s"] for e in episodes if e["attempts"]]
    later = [a["plan_s"] for e in episodes for a in e["attempts"][1:]]
    total = sum(e["success"] for e in episodes)
    return {
        "tasks": table,
        "overall": float(np.mean(cells)),
        "overall_wilson95": wilson_interval(total, len(episodes)),
        "episodes": episodes,
        "plan_s": {
            "first": float(np.median(first)) if first else None,
            "replan": float(np.median(later)) if later else None,
        },
        "wall_s": time.perf_counter() - t0,
    }


def _eval_markdown(result: dict, experts: dict | None, replans: int) -> str:
    """The per-task table beside AVDC's same-protocol row (with replanning or without), and
    which tasks fall short of AVDC's."""
    name = "AVDC (full, up to 5 replans)" if replans > 0 else "AVDC, no replanning"
    avdc = AVDC_TASKS[name]
    cams = next(iter(result["tasks"].values()))["cameras"]
    head = "| task | success | 95 % Wilson | " + " | ".join(cams) + f" | {name} |"
    if experts:
        head += " expert |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    short = []
    for task, v in result["tasks"].items():
        lo, hi = v["wilson95"]
        row = f"| {task} | {100 * v['rate']:.1f} % | {100 * lo:.1f}–{100 * hi:.1f} | "
        row += " | ".join(f"{100 * r:.0f} %" for r in v["cameras"].values()) + f" | {avdc[task]:.1f} % |"
        if 100 * v["rate"] < avdc[task]:
            short.append(task)
        if experts:
            row += f" {100 * experts['tasks'][task]['rate']:.0f} % |"
        lines.append(row)
    lo, hi = result["overall_wilson95"]
    lines.append(
        f"| **overall** | **{100 * result['overall']:.1f} %** | {100 * lo:.1f}–{100 * hi:.1f} | "
        + " | " * len(cams)
        + f"{AVDC_OVERALL[name]:.1f} % |"
    )
    verdict = f"below AVDC's on {', '.join(short)}" if short else "every task at or above AVDC's"
    lines.append(f"\n{name}: AVDC's Table 1, as published. Here: {verdict}.")
    return "\n".join(lines)


def _markdown(result: dict) -> str:
    lines = ["| task | expert success | 95 % Wilson | median steps to success |", "|---|---|---|---|"]
    for task, v in result["tasks"].items():
        lo, hi = v["wilson95"]
        lines.append(
            f"| {task} | {v['successes']}/{v['n']} ({100 * v['rate']:.1f} %) | {100 * lo:.1f}–{100 * hi:.1f} | "
            f"{v['steps_median']} |"
        )
    lo, hi = result["overall_wilson95"]
    lines.append(f"| **overall** | **{100 * result['overall']:.1f} %** | {100 * lo:.1f}–{100 * hi:.1f} | |")
    return "\n".join(lines)


def _generate(args, parser) -> int:
    from sadiff_core.data.demo import DemoConfig
    from sadiff_core.data.metaworld_generate import MetaWorldGenerateConfig, generate_metaworld
    from sadiff_core.data.store import StoreError

    try:
        cfg = MetaWorldGenerateConfig(
            tasks=tuple(args.tasks),
            cameras=tuple(args.cameras),
            demos_per_cell=args.demos_per_cell,
            workers=args.workers,
            demo=DemoConfig(width_px=args.size, height_px=args.size, n_frames=args.frames),
        )
    except ValueError as e:
        parser.error(str(e))
    try:
        report = generate_metaworld(args.out, cfg, progress=not args.no_progress)
    except (StoreError, MetaWorldError) as e:
        print(f"sadiff-metaworld: {e}", file=sys.stderr)
        return 2
    print(
        f"{report['n_done']}/{report['n_demos']} demos in {report['path']} ({report['n_new']} new, "
        f"{report['wall_time_s']:.0f} s, {report['size_bytes'] / 2**20:.1f} MiB)"
    )
    for i, task, camera, errors in report["failed_slots"]:
        print(f"slot {i} ({task}, {camera}): every seed failed; last: {errors[-1] if errors else '?'}")
    return 0 if report["n_done"] == report["n_demos"] else 1


def _write(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def _eval(args, parser) -> int:
    from sadiff_core.eval.metaworld_rollout import MetaWorldRolloutConfig
    from sadiff_core.model.checkpoint import CheckpointError

    try:
        cfg = MetaWorldRolloutConfig(replans=args.replans, perception=args.perception, flows=args.flows)
    except ValueError as e:
        parser.error(str(e))
    if not (args.checkpoint / "model.safetensors").is_file():
        parser.error(
            f"--checkpoint {args.checkpoint}: no model.safetensors there (train one: sadiff-train --data DIR --out DIR)"
        )
    try:
        result = run_eval(
            args.checkpoint, args.tasks, args.cameras, args.seeds, cfg, args.workers, not args.no_progress
        )
        experts = None if args.no_experts else run_experts(list(args.tasks), list(args.seeds), args.workers)
    except (MetaWorldError, CheckpointError) as e:
        print(f"sadiff-metaworld: {e}", file=sys.stderr)
        return 2
    result["config"] = {
        "checkpoint": str(args.checkpoint),
        "replans": args.replans,
        "perception": args.perception,
        "flows": args.flows,
        "cameras": list(args.cameras),
        "seeds": list(args.seeds),
    }
    if experts is not None:
        result["experts"] = {k: v for k, v in experts.items() if k != "episodes"}
    table = _eval_markdown(result, experts, args.replans)
    print(table)
    p = result["plan_s"]
    print(
        f"\n{len(result['episodes'])} episodes, wall time {result['wall_s']:.0f} s; planning per plan "
        f"{p['first']:.2f} s (median), per replan {p['replan']:.2f} s"
        if p["replan"] is not None and p["first"] is not None
        else f"\n{len(result['episodes'])} episodes, wall time {result['wall_s']:.0f} s"
    )
    if args.json is not None:
        _write(args.json, json.dumps(result, indent=1))
        print(f"wrote {args.json}")
    if args.markdown is not None:
        _write(args.markdown, table + "\n")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sadiff-metaworld", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    e = sub.add_parser("experts", help="the scripted experts' ceiling on the protocol's episodes")
    e.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS, metavar="TASK", help="default: all 11")
    e.add_argument("--seeds", type=parse_seeds, default=list(EVAL_SEEDS), help="e.g. 0-24 (default, the evaluation's)")
    e.add_argument("--workers", type=int, default=2, help="Meta-World processes (default 2)")
    e.add_argument("--json", type=Path, default=None, help="write the results here")
    g = sub.add_parser("generate", help="record the experts' training demonstrations into a zarr store")
    g.add_argument("--out", type=Path, required=True, help="the store's directory (resumed if it exists)")
    g.add_argument("--demos-per-cell", type=int, default=5, help="demos per task and camera (AVDC's: 5)")
    g.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS, metavar="TASK", help="default: all 11")
    g.add_argument("--cameras", nargs="+", default=list(CAMERAS), choices=CAMERAS, help="default: the protocol's 3")
    g.add_argument("--size", type=int, default=128, help="square frame size, pixels (default 128, the model's)")
    g.add_argument("--frames", type=int, default=32, help="T, frames per demo (default 32)")
    g.add_argument("--workers", type=int, default=2, help="Meta-World processes (default 2)")
    g.add_argument("--no-progress", action="store_true")
    v = sub.add_parser("eval", help="the pipeline on the protocol's episodes, beside AVDC's figures")
    v.add_argument("--checkpoint", type=Path, required=True, help="a flow model trained on a Meta-World store")
    v.add_argument("--replans", type=int, default=0, help="plans after the first (AVDC: 0 or 5; default 0)")
    v.add_argument("--perception", choices=MW_PERCEPTIONS, default="ground-truth", help="default: ground-truth")
    v.add_argument(
        "--flows", choices=MW_FLOWS, default="model", help="ground-truth: the expert's, tracked (a reference)"
    )
    v.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS, metavar="TASK", help="default: all 11")
    v.add_argument("--cameras", nargs="+", default=list(CAMERAS), choices=CAMERAS, help="default: the protocol's 3")
    v.add_argument("--seeds", type=parse_seeds, default=list(EVAL_SEEDS), help="e.g. 0-24 (default, the evaluation's)")
    v.add_argument("--workers", type=int, default=1, help="Meta-World processes (default 1; the model runs here)")
    v.add_argument("--no-experts", action="store_true", help="skip the scripted experts' ceiling")
    v.add_argument("--json", type=Path, default=None, help="write the results here")
    v.add_argument("--markdown", type=Path, default=None, help="write the table here")
    v.add_argument("--no-progress", action="store_true")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.workers < 1:
        parser.error(f"--workers must be ≥ 1, got {args.workers}")
    if args.command == "generate":
        return _generate(args, parser)
    if args.command == "eval":
        return _eval(args, parser)
    try:
        result = run_experts(list(args.tasks), list(args.seeds), args.workers)
    except MetaWorldError as e:
        print(f"sadiff-metaworld: {e}", file=sys.stderr)
        return 2
    print(_markdown(result))
    print(f"\n{len(result['episodes'])} episodes, wall time {result['wall_s']:.0f} s on {args.workers} worker(s)")
    if args.json is not None:
        _write(args.json, json.dumps(result, indent=1))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
