"""``sadiff-data``: generate the demonstration dataset, benchmark the oracles, measure LK.

    sadiff-data generate --out DIR --demos-per-task K [--tasks ...] [--workers N] [--size 128]
    sadiff-data oracle --seeds 0-49 [--tasks ...] [--variant train] [--json FILE] [--workers N]
    sadiff-data lk-error [--seeds 0-2] [--tasks ...] [--json FILE] [--workers N]
    sadiff-data templates --data DIR --out FILE [--max-residual-px 1.0]

Thin wrappers over :mod:`sadiff_core.data.generate`, :mod:`~sadiff_core.data.oracle_table`
and :mod:`~sadiff_core.data.lk_eval`, and the skill-template builder
:func:`sadiff_core.lifting.templates.build_templates`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

__all__ = ["main", "parse_seeds", "build_parser"]


def parse_seeds(text: str) -> list[int]:
    """Seeds from ``"0-49"``, ``"0,3,7"`` or a mix (``"0-9,20,30-32"``); sorted, unique."""
    seeds: set[int] = set()
    for part in text.replace(" ", "").split(","):
        if not part:
            continue
        try:
            if "-" in part:
                lo, hi = part.split("-", 1)
                a, b = int(lo), int(hi)
                if a > b:
                    raise ValueError
                seeds.update(range(a, b + 1))
            else:
                seeds.add(int(part))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"bad seed list {text!r}: use non-negative integers as 'A-B' (A ≤ B) or 'a,b,c', e.g. 0-49 or 0,3,7"
            ) from None
    if not seeds or min(seeds) < 0:
        raise argparse.ArgumentTypeError(f"bad seed list {text!r}: give at least one seed, all ≥ 0 (e.g. 0-49)")
    return sorted(seeds)


def _positive(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def _size(text: str) -> tuple[int, int]:
    """``128`` or ``160x128`` (width × height)."""
    try:
        parts = [int(p) for p in text.lower().split("x")]
    except ValueError:
        parts = []
    if len(parts) == 1:
        parts = parts * 2
    if len(parts) != 2 or not (8 <= parts[0] <= 1280 and 8 <= parts[1] <= 960):
        raise argparse.ArgumentTypeError(f"bad image size {text!r}: give N or WxH within 8…1280 × 8…960, e.g. 128")
    return parts[0], parts[1]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sadiff-data", description="Demonstrations and flow data of the SADiff skill suite."
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="{generate,oracle,lk-error}")

    g = sub.add_parser(
        "generate",
        help="record oracle demonstrations into a zarr dataset (resumable)",
        description="Record K oracle demos per task (T frames, ground-truth flow of the target "
        "object, first RGB-D frame, boxes, trajectories) into a zarr store; rerun to resume.",
    )
    g.add_argument("--out", required=True, type=Path, help="dataset directory (zarr v3 store)")
    g.add_argument(
        "--demos-per-task", type=_positive, default=160, help="K demos per task (default 160: 2,400 over 15 tasks)"
    )
    g.add_argument("--tasks", nargs="+", default=None, help="task ids (default: every task of the 5 trained skills)")
    g.add_argument(
        "--workers", type=_positive, default=None, help="worker processes (default: 2 or the cores there are)"
    )
    g.add_argument("--size", type=_size, default=(128, 128), help="image size, N or WxH (default 128)")
    g.add_argument("--frames", type=_positive, default=32, help="T frames per demo (default 32)")
    g.add_argument("--grid", type=_positive, default=16, help="keypoint grid G × G inside the target box (default 16)")
    g.add_argument("--points", type=_positive, default=256, help="N keypoints per demo (default 256)")
    g.add_argument("--seed-offset", type=int, default=0, help="first seed of the seed plan (default 0)")
    g.add_argument(
        "--max-attempts", type=_positive, default=20, help="seeds a demo slot tries before giving up (default 20)"
    )
    g.add_argument("--no-progress", action="store_true", help="no progress bar")

    o = sub.add_parser(
        "oracle",
        help="oracle success table over seeds",
        description="Run every task's scripted oracle over the seeds; print a markdown table per "
        "task and per skill; optionally write JSON with success rates (fractions) and seeds.",
    )
    o.add_argument(
        "--seeds", type=parse_seeds, default=parse_seeds("0-49"), help="seeds, e.g. 0-49 or 0,3,7 (default 0-49)"
    )
    o.add_argument("--tasks", nargs="+", default=None, help="task ids (default: every registered task)")
    o.add_argument("--variant", default="train", help="episode variant (default train)")
    o.add_argument("--json", type=Path, default=None, help="write the results as JSON here")
    o.add_argument(
        "--workers", type=_positive, default=None, help="worker processes (default: 2 or the cores there are)"
    )
    o.add_argument("--no-progress", action="store_true", help="no progress bar")

    e = sub.add_parser(
        "lk-error",
        help="pyramidal Lucas–Kanade vs ground-truth tracks",
        description="Record demos, render a denser video, track the keypoints with OpenCV LK and "
        "report the mean pixel error against the ground-truth flow, per task and overall.",
    )
    e.add_argument("--seeds", type=parse_seeds, default=parse_seeds("0-2"), help="seeds per task (default 0-2)")
    e.add_argument("--tasks", nargs="+", default=None, help="task ids (default: every registered task)")
    e.add_argument("--size", type=_size, default=(128, 128), help="image size, N or WxH (default 128)")
    e.add_argument("--substeps", type=_positive, default=4, help="rendered frames per downsampled frame (default 4)")
    e.add_argument("--json", type=Path, default=None, help="write the results as JSON here")
    e.add_argument(
        "--workers", type=_positive, default=None, help="worker processes (default: 2 or the cores there are)"
    )
    e.add_argument("--no-progress", action="store_true", help="no progress bar")

    t = sub.add_parser(
        "templates",
        help="build the skill templates ψ (trajectory priors) from a dataset",
        description="Lift every demo's ground-truth flow with its first depth frame and average the "
        "normalised centroid paths per skill (sadiff_core/lifting/templates.py). Written as JSON, "
        "beside the checkpoint by convention (checkpoints/sadiff_flow/templates.json).",
    )
    t.add_argument("--data", required=True, help="training store (from `sadiff-data generate`)")
    t.add_argument("--out", type=Path, required=True, help="the JSON file to write")
    t.add_argument(
        "--max-residual-px",
        type=float,
        default=1.0,
        help="leave out demos whose lifting leaves more RMS reprojection error than this (default 1.0)",
    )
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.set_defaults(tasks=None)

    b = sub.add_parser(
        "instructions",
        help="write a checkpoint's instruction bank (the scope model's in-scope requests)",
        description="Write the instruction templates of the suite's tasks, for each skill the checkpoint "
        "knows, as instructions.json beside it: the requests the scope model "
        "(sadiff_core/language/scope.py) counts as in scope.",
    )
    b.add_argument(
        "--checkpoint", type=Path, required=True, help="checkpoint directory (its config.json names the skills)"
    )
    b.set_defaults(tasks=None)
    return p


def _check_tasks(parser: argparse.ArgumentParser, tasks: list[str] | None, compound: bool = False) -> None:
    """``compound``: the long-horizon scenes are accepted too (the oracle table, not training data)."""
    from scenes.registry import compound_task_names, task_names

    if tasks is None:
        return
    known = task_names() + (compound_task_names() if compound else [])
    unknown = [t for t in tasks if t not in known]
    if unknown:
        parser.error(f"unknown task(s) {', '.join(unknown)}; known tasks: {', '.join(known)}")
    if len(set(tasks)) != len(tasks):
        parser.error(f"--tasks repeats a task: {' '.join(tasks)}")


def _write_json(path: Path, obj: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=2) + "\n")
    print(f"wrote {path}")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _check_tasks(parser, args.tasks, compound=args.command == "oracle")

    if args.command == "generate":
        from sadiff_core.data.demo import DemoConfig
        from sadiff_core.data.generate import GenerateConfig, format_report, generate
        from sadiff_core.data.store import StoreError
        from sadiff_core.perception.keypoints import KeypointConfig

        kw = {} if args.workers is None else {"workers": args.workers}
        cfg = GenerateConfig(
            demos_per_task=args.demos_per_task,
            tasks=tuple(args.tasks) if args.tasks else None,
            seed_offset=args.seed_offset,
            max_attempts=args.max_attempts,
            demo=DemoConfig(
                width_px=args.size[0],
                height_px=args.size[1],
                n_frames=args.frames,
                keypoints=KeypointConfig(nx=args.grid, ny=args.grid, n_points=args.points),
            ),
            **kw,
        )
        try:
            report = generate(args.out, cfg, progress=not args.no_progress)
        except StoreError as err:
            parser.error(str(err))
        print(format_report(report))
        return 0 if not report.failed_slots else 1

    if args.command == "oracle":
        from robot.names import VARIANTS
        from sadiff_core.data.oracle_table import run_oracle_table

        if args.variant not in VARIANTS:
            parser.error(f"unknown --variant {args.variant!r}; accepted: {', '.join(VARIANTS)}")
        table = run_oracle_table(args.seeds, args.tasks, args.variant, args.workers, progress=not args.no_progress)
        print(table.to_markdown())
        print(f"\nwall time {table.wall_time_s:.1f} s")
        if args.json:
            _write_json(args.json, table.to_json())
        return 0

    if args.command == "lk-error":
        from sadiff_core.data.demo import DemoConfig
        from sadiff_core.data.lk_eval import LKEvalConfig, run_lk_eval, to_markdown

        cfg = LKEvalConfig(substeps=args.substeps, demo=DemoConfig(width_px=args.size[0], height_px=args.size[1]))
        summary = run_lk_eval(args.seeds, args.tasks, cfg, args.workers, progress=not args.no_progress)
        print(to_markdown(summary))
        print(f"\nwall time {summary['wall_time_s']:.1f} s")
        if args.json:
            _write_json(args.json, summary)
        return 0
    if args.command == "templates":
        from sadiff_core.data.store import StoreError
        from sadiff_core.lifting.templates import TemplateError, build_templates

        try:
            t = build_templates(args.data, max_residual_px=args.max_residual_px, progress=not args.no_progress)
        except (TemplateError, StoreError) as err:
            parser.error(str(err))
        args.out.parent.mkdir(parents=True, exist_ok=True)
        t.save(args.out)
        for s in t.skills:
            print(
                f"{s:15s} {t.n_demos[s]:4d} demos  scale {t.scale[s]:9s}  final ψ {np.round(t.psi[s][-1], 3).tolist()}"
            )
        print(f"left out (lifting failed): {t.source['excluded_demos']}")
        print(f"wrote {args.out}")
        return 0
    if args.command == "instructions":
        from sadiff_core.language.scope import INSTRUCTIONS_FILE, save_instruction_bank
        from sadiff_core.model.checkpoint import CheckpointError, read_checkpoint_config
        from scenes.registry import instruction_templates

        try:
            skills = read_checkpoint_config(args.checkpoint)["model"]["skills"]
        except CheckpointError as err:
            parser.error(str(err))
        if not skills:
            parser.error(f"{args.checkpoint} has no skill tokens, so no scope model: nothing to write")
        out = save_instruction_bank(args.checkpoint / INSTRUCTIONS_FILE, instruction_templates(skills))
        print(f"wrote {out}")
        return 0
    parser.error(f"unknown command {args.command!r}")  # argparse already rejects it
    return 2


if __name__ == "__main__":
    sys.exit(main())
