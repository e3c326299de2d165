"""``sadiff-bench``: every benchmark of SADiff Studio behind one command.

sadiff-bench studio [--plans 50] [--browser] [--json FILE]  the studio's latencies and memory (bench/studio.py)
sadiff-bench compound [--seeds 0-9] [--replans N] [--json FILE]   the long-horizon scenes (bench/compound.py)
sadiff-bench zenoh [...]                                 forwarding plans over Zenoh (bench/zenoh_link.py)
sadiff-bench soak [--minutes 30] [--tabs 4] [--zenoh] [--fairness] [--json FILE]   a studio left running (bench/soak.py)
sadiff-bench model [--data DIR] [--checkpoint DIR] [--json FILE]     the flow model (bench/model.py)
sadiff-bench lifting [--data DIR] [--json FILE]         the batched lifting (bench/lifting.py)
sadiff-bench all [--plans 20] [--json FILE]              studio, lifting and model in one run, one table (bench/all.py)
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

__all__ = ["main", "bench_main"]

REPO = Path(__file__).resolve().parents[1]
CKPT = REPO / "checkpoints"


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "compound":
        return compound_main(argv[1:])
    if argv and argv[0] == "all":
        return all_main(argv[1:])
    if argv and argv[0] == "soak":
        from bench.soak import main as soak_main

        return soak_main(argv[1:])
    if argv and argv[0] == "zenoh":
        from bench.zenoh_link import main as zenoh_main

        return zenoh_main(argv[1:])
    if not argv or argv[0] != "studio":
        return bench_main(argv)
    from bench import studio
    from bench.studio import format_studio_bench, run_studio_bench

    ap = argparse.ArgumentParser(prog="sadiff-bench studio", description=studio.__doc__.split("\n\n")[1])
    ap.add_argument("--plans", type=int, default=50, help="instructions planned (default 50)")
    ap.add_argument("--checkpoint", default=None, help="flow model (default checkpoints/sadiff_flow)")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    ap.add_argument(
        "--browser",
        action="store_true",
        help="through server.py and one real Chromium tab instead (click → 'Plan ready', λ key → redrawn)",
    )
    ap.add_argument("--json", type=Path, default=None, help="write the figures as JSON here")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv[1:])
    if args.plans < 1:
        ap.error(f"--plans must be ≥ 1, got {args.plans}")
    os.environ.setdefault("MUJOCO_GL", "egl")
    if args.browser:
        from bench.browser_tabs import browser_unavailable
        from bench.studio import format_studio_browser_bench, run_studio_browser_bench

        if why := browser_unavailable():
            ap.error(f"--browser needs a browser: {why}")
        if args.checkpoint or args.threads:
            ap.error("--browser runs server.py as it ships: --checkpoint and --threads do not apply")
        r = run_studio_browser_bench(args.plans)
        _report_text(format_studio_browser_bench(r), r, args.json)
        return 0
    r = run_studio_bench(args.plans, args.checkpoint, args.threads, progress=not args.no_progress)
    _report_text(format_studio_bench(r), r, args.json)
    return 0


def _report_text(text: str, r: dict, path: Path | None) -> None:
    print(text)
    if path:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(r, indent=1))
        print(f"wrote {path}")


def all_main(argv: list[str]) -> int:
    from bench import all as bench_all

    ap = argparse.ArgumentParser(prog="sadiff-bench all", description=bench_all.__doc__.split("\n\n")[0])
    ap.add_argument("--plans", type=int, default=20, help="instructions the studio benchmark plans (default 20)")
    ap.add_argument(
        "--data", default=str(REPO / "data" / "sadiff-test"), help="held-out store (default data/sadiff-test)"
    )
    ap.add_argument(
        "--checkpoint", default=str(CKPT / "sadiff_flow"), help="the flow model (default checkpoints/sadiff_flow)"
    )
    ap.add_argument("--lifting-demos", type=int, default=20, help="held-out demos the lifting is timed on (default 20)")
    ap.add_argument("--json", type=Path, default=None, help="write every benchmark's result and the table here")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    if args.plans < 1 or args.lifting_demos < 1:
        ap.error(f"--plans and --lifting-demos must be ≥ 1, got {args.plans}, {args.lifting_demos}")
    if not _have_data(args.data):
        return 2
    os.environ.setdefault("MUJOCO_GL", "egl")
    templates = Path(args.checkpoint) / "templates.json"
    r = bench_all.run_all(
        args.plans,
        args.data,
        args.checkpoint,
        str(templates) if templates.is_file() else None,
        lifting_demos=args.lifting_demos,
        progress=not args.no_progress,
    )
    _report_text(bench_all.format_all(r), r, args.json)
    return 0


def compound_main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(
        prog="sadiff-bench compound",
        description="Long-horizon scenes: decomposition, each step's goal, the whole task.",
    )
    ap.add_argument("--seeds", default="0-9", help="seeds, e.g. 0-9 or 1,4,7 (default 0-9)")
    ap.add_argument("--checkpoint", default=None, help="flow model (default checkpoints/sadiff_flow)")
    ap.add_argument(
        "--replans",
        type=int,
        default=0,
        help="closed loop per step: re-plan a step whose goal the camera does not see met, up to N times "
        "(0…5; default 0: each step once)",
    )
    ap.add_argument("--json", type=Path, default=None, help="write the figures and every rollout as JSON here")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    if not 0 <= args.replans <= 5:
        ap.error(f"--replans must lie in 0…5, got {args.replans}")
    try:
        seeds = _seeds(args.seeds)
    except ValueError:
        ap.error(f"--seeds must look like 0-9 or 1,4,7 (non-negative integers), got {args.seeds!r}")
    os.environ.setdefault("MUJOCO_GL", "egl")
    from bench.compound import format_compound_bench, run_compound_bench

    r = run_compound_bench(seeds, args.checkpoint, progress=not args.no_progress, replans=args.replans)
    _report_text(format_compound_bench(r), r, args.json)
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


def _model_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sadiff-bench", description="Benchmarks of SADiff Studio.")
    sub = p.add_subparsers(dest="what", required=True, metavar="{model,lifting,studio,compound,zenoh,all}")
    sub.add_parser(
        "studio", help="the studio's planning latencies and memory (bench/studio.py; `sadiff-bench studio --help`)"
    )
    m = sub.add_parser(
        "model",
        help="skill accuracy, adaptation, flow ADE/FDE vs ablations and zero motion, DDIM latency",
        description="Evaluate the flow model on held-out demos and time its sampler.",
    )
    m.add_argument(
        "--data", default=str(REPO / "data" / "sadiff-test"), help="held-out store (default data/sadiff-test)"
    )
    m.add_argument(
        "--checkpoint", default=str(CKPT / "sadiff_flow"), help="the full model (default checkpoints/sadiff_flow)"
    )
    m.add_argument(
        "--ablation-checkpoints",
        nargs="*",
        default=None,
        help="ablation checkpoints (default: checkpoints/sadiff_flow_no_skill_tokens and _no_contrastive where present)",
    )
    m.add_argument("--steps", type=int, default=20, help="DDIM steps for the flow error (default 20)")
    m.add_argument("--latency-repeats", type=int, default=3, help="timed repeats per latency cell (default 3)")
    m.add_argument("--threads", type=int, default=0, help="torch threads (default: torch's)")
    m.add_argument("--json", type=Path, help="write the table as JSON here")
    m.add_argument("--no-progress", action="store_true")
    li = sub.add_parser(
        "lifting",
        help="lifting speed vs the scipy loop, agreement with solvePnP/scipy, path error",
        description="Benchmark the batched LM lifting (bench/lifting.py).",
    )
    li.add_argument(
        "--data", default=str(REPO / "data" / "sadiff-test"), help="held-out store (default data/sadiff-test)"
    )
    li.add_argument("--templates", default=str(CKPT / "sadiff_flow" / "templates.json"), help="skill templates JSON")
    li.add_argument(
        "--checkpoint",
        default=str(CKPT / "sadiff_flow"),
        help="flow model for the generated-flow rows (default checkpoints/sadiff_flow; 'none' skips them)",
    )
    li.add_argument("--demos", type=int, default=30, help="held-out demos timed and compared (default 30)")
    li.add_argument("--model-demos", type=int, default=60, help="demos lifted from generated flows (default 60)")
    li.add_argument("--samples", type=int, default=4, help="flow samples K per demo (default 4)")
    li.add_argument("--repeats", type=int, default=5, help="timed repeats per problem (default 5)")
    li.add_argument("--threads", type=int, default=1, help="torch threads for generation (default 1)")
    li.add_argument("--json", type=Path, help="write the results as JSON here")
    li.add_argument("--no-progress", action="store_true")
    return p


def bench_main(argv: list[str] | None = None) -> int:
    args = _model_parser().parse_args(argv)
    if args.what == "lifting":
        return _bench_lifting(args)
    return _bench_model(args)


def _bench_lifting(args) -> int:
    from bench.lifting import LiftBenchConfig, format_lifting_bench, run_lifting_bench
    from bench.model import write_json

    if not _have_data(args.data):
        return 2
    templates = args.templates if Path(args.templates).is_file() else None
    if templates is None:
        print(
            f"sadiff-bench: no templates at {args.templates}; the λ > 0 rows are skipped "
            "(make them with `sadiff-data templates`)",
            file=sys.stderr,
        )
    ckpt = None if args.checkpoint == "none" else args.checkpoint
    cfg = LiftBenchConfig(
        data=args.data,
        templates=templates,
        checkpoint=ckpt,
        demos=args.demos,
        model_demos=args.model_demos,
        samples=args.samples,
        repeats=args.repeats,
        threads=args.threads,
    )
    return _report(run_lifting_bench(cfg, progress=not args.no_progress), format_lifting_bench, write_json, args.json)


def _have_data(path: str) -> bool:
    if Path(path).is_dir():
        return True
    print(
        f"sadiff-bench: held-out data {path} not found; make it with "
        "`sadiff-data generate --out data/sadiff-test --demos-per-task 8 --seed-offset 100000`",
        file=sys.stderr,
    )
    return False


def _report(result: dict, fmt, write_json, path: Path | None) -> int:
    print(fmt(result))
    if path:
        write_json(result, path)
        print(f"wrote {path}")
    return 0


def _bench_model(args) -> int:
    from bench.model import BenchConfig, format_bench, run_model_bench, write_json
    from sadiff_core.model.checkpoint import CheckpointError, read_checkpoint_config

    ckpts = [args.checkpoint]
    if args.ablation_checkpoints is None:
        ckpts += [
            str(c) for c in (CKPT / "sadiff_flow_no_skill_tokens", CKPT / "sadiff_flow_no_contrastive") if c.is_dir()
        ]
    else:
        ckpts += args.ablation_checkpoints
    named = []
    try:
        for c in ckpts:
            abl = read_checkpoint_config(c)["model"]["ablation"]
            named.append(("full" if abl == "none" else f"w/o {abl.removeprefix('no-')}", c))
    except CheckpointError as e:
        print(f"sadiff-bench: {e}", file=sys.stderr)
        return 2
    if not _have_data(args.data):
        return 2
    cfg = BenchConfig(
        data=args.data,
        checkpoints=tuple(named),
        steps=args.steps,
        latency_repeats=args.latency_repeats,
        threads=args.threads,
    )
    return _report(run_model_bench(cfg, progress=not args.no_progress), format_bench, write_json, args.json)


if __name__ == "__main__":
    raise SystemExit(main())
