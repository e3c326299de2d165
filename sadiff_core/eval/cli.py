"""``sadiff-eval`` (also ``python -m sadiff_core.eval``): the paper's tables as rollouts.

sadiff-eval --setting within|background|instance|category|embodiment|adaptation|unseen|ablation
            [--rollouts 25] [--seeds 300000-300024] [--instructions FILE] [--json FILE] [--plot FILE]
            [--flows model|ground-truth] [--lam 1.0] [--no-prior] [--workers 2]
sadiff-eval language [--split tune|test|both] [--json FILE]   (sadiff_core/eval/language.py)
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from sadiff_core.model.config import PLAN_SAMPLER, PLAN_STEPS, SAMPLERS

__all__ = ["main", "build_parser"]

REPO = Path(__file__).resolve().parents[2]
CKPT = REPO / "checkpoints"


def build_parser() -> argparse.ArgumentParser:
    from sadiff_core.eval.benchmark import SETTINGS

    p = argparse.ArgumentParser(
        prog="sadiff-eval",
        description="Roll out the planning pipeline in the MuJoCo skill suite "
        "and report success rates like the paper's tables (sadiff_core/eval/benchmark.py).",
        epilog="Also: sadiff-eval language [--split tune|test|both] [--json FILE] measures "
        "instruction understanding on the language benchmark (sadiff_core/eval/language.py).",
    )
    p.add_argument("--setting", required=True, choices=SETTINGS, help="which table")
    p.add_argument("--rollouts", type=int, default=25, help="rollouts per skill (per pair, per model); default 25")
    p.add_argument(
        "--seeds",
        default=None,
        help="seeds, e.g. 300000-300024 or 5,9,12 (rollout j uses the j-th); default 300000 + j",
    )
    p.add_argument(
        "--instructions",
        type=Path,
        default=None,
        help="JSON file {task id: template or [templates]} replacing the episodes' own wordings; templates "
        "name the episode's objects as {src} {dest} {obj} {goal} {part} {fixture} {tool} {area} {item} "
        "{cabinet} {pos} {prep}, {x:noun} without the colour, {x:colour} the colour alone; several are cycled "
        "(adaptation: the instructed skill's wording on that task's scenes)",
    )
    p.add_argument(
        "--wordings",
        choices=("template", "paraphrase", "paraphrase-tune"),
        default="template",
        help="paraphrase: each task's wordings from the language benchmark's TEST split, cycled over rollouts "
        "(paraphrase-tune: its TUNE split, for development)",
    )
    p.add_argument(
        "--checkpoint", default=str(CKPT / "sadiff_flow"), help="the flow model (default checkpoints/sadiff_flow)"
    )
    p.add_argument(
        "--flows",
        choices=("model", "ground-truth"),
        default="model",
        help="flows from the model, or the oracle's ground truth (the upper-bound reference)",
    )
    p.add_argument("--lam", type=float, default=1.0, help="prior weight λ (default 1)")
    p.add_argument(
        "--perception",
        choices=("privileged", "observed"),
        default="privileged",
        help="privileged (default): boxes and masks from the segmentation render; observed: a detector's noisy "
        "boxes (median IoU 0.85, 2 %% missed) and masks from depth inside them, as a real robot perceives",
    )
    p.add_argument(
        "--looks",
        type=int,
        default=3,
        help="frames the robot takes before its first plan where a named object is not detected in one "
        "(a detector's misses flicker from frame to frame); 1: the first frame only (default 3)",
    )
    p.add_argument(
        "--failures",
        type=Path,
        default=None,
        help="write a failure report here (JSON): each failed rollout's stage (detection, skill, flow, lifting, "
        "grasp, transport, release, physics after release) with its evidence, and a strip of its camera frames "
        "in FILE's folder <name>_strips/; the table of causes per skill is printed",
    )
    p.add_argument(
        "--replans",
        type=int,
        default=0,
        help="closed loop: after a plan whose goal the camera does not see met, plan again from the new "
        "observation, up to N times; the table then shows single shot and closed loop side by side "
        "(default 0: single shot, the paper's protocol)",
    )
    p.add_argument("--no-prior", action="store_true", help="lift without the skill prior (AVDC-style reference)")
    p.add_argument(
        "--samples", type=int, default=4, help="flow samples per plan; the best-lifting one runs (default 4)"
    )
    p.add_argument("--steps", type=int, default=PLAN_STEPS, help=f"sampler steps (default {PLAN_STEPS}, the planner's)")
    p.add_argument(
        "--sampler",
        choices=SAMPLERS,
        default=PLAN_SAMPLER,
        help=f"diffusion sampler: DDIM or DPM-Solver++ (default {PLAN_SAMPLER}, the planner's)",
    )
    p.add_argument("--skills", nargs="+", default=None, help="only these skills")
    p.add_argument("--workers", type=int, default=2, help="rollout processes (default 2)")
    p.add_argument("--json", type=Path, default=None, help="write the results (with every rollout) as JSON here")
    p.add_argument("--plot", type=Path, default=None, help="write a bar chart (PNG) here")
    p.add_argument("--markdown", type=Path, default=None, help="write the markdown table here")
    p.add_argument(
        "--flow-figure",
        type=Path,
        default=None,
        help="also draw the generated flows of each row's first rollouts on their camera images (PNG)",
    )
    p.add_argument(
        "--flow-figure-rollouts", type=int, default=4, help="rollouts per row in the flow figure (default 4)"
    )
    p.add_argument("--no-progress", action="store_true")
    return p


def _instructions(path: Path | None, parser) -> dict:
    from scenes.registry import task_names

    if path is None:
        return {}
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError:
        parser.error(f"--instructions: no file {path}")
    except json.JSONDecodeError as e:
        parser.error(f'--instructions: {path} is not JSON ({e}); expected {{"task id": "instruction", ...}}')

    def ok(v):
        vs = [v] if isinstance(v, str) else v
        return isinstance(vs, list) and vs and all(isinstance(x, str) and x.strip() for x in vs)

    if not isinstance(d, dict) or not all(isinstance(k, str) and ok(v) for k, v in d.items()):
        parser.error(
            "--instructions: expected a JSON object mapping task ids to a non-empty instruction template "
            "or a list of them"
        )
    unknown = sorted(set(d) - set(task_names(include_unseen=True)))
    if unknown:
        parser.error(f"--instructions: unknown task ids {unknown}; known: {', '.join(task_names(include_unseen=True))}")
    from sadiff_core.language.placeholders import PlaceholderError, fields

    for task, v in d.items():
        for t in [v] if isinstance(v, str) else v:
            try:
                fields(t)
            except PlaceholderError as e:
                parser.error(f"--instructions: {task}: {e}")
    return d


def main(argv: list[str] | None = None) -> int:
    from sadiff_core.data.cli import parse_seeds
    from sadiff_core.eval.benchmark import EvalConfig, EvalError, run_benchmark, to_markdown, write_outputs

    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["language"]:
        from sadiff_core.eval.language import main as language_main

        return language_main(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    seeds = None
    if args.seeds:
        try:
            seeds = tuple(parse_seeds(args.seeds))
        except argparse.ArgumentTypeError as e:
            parser.error(str(e))
    if not (Path(args.checkpoint) / "config.json").is_file():
        parser.error(f"--checkpoint {args.checkpoint}: no checkpoint there (config.json missing)")
    ablations = {}
    if args.setting == "ablation":
        for name, d in (
            ("w/o skill tokens", "sadiff_flow_no_skill_tokens"),
            ("w/o contrastive", "sadiff_flow_no_contrastive"),
        ):
            if (CKPT / d / "config.json").is_file():
                ablations[name] = str(CKPT / d)
            else:
                print(f"sadiff-eval: {CKPT / d} not found; its row is skipped", file=sys.stderr)
    try:
        cfg = EvalConfig(
            setting=args.setting,
            checkpoint=args.checkpoint,
            rollouts=args.rollouts,
            seeds=seeds,
            ablation_checkpoints=ablations,
            instructions=_instructions(args.instructions, parser),
            flows=args.flows.replace("-", "_"),
            lam=args.lam,
            use_prior=not args.no_prior,
            n_samples=args.samples,
            steps=args.steps,
            sampler=args.sampler,
            workers=args.workers,
            wordings=args.wordings,
            skills=tuple(args.skills) if args.skills else None,
            replans=args.replans,
            perception=args.perception,
            looks=args.looks,
            diagnose=args.failures is not None,
            strips_dir="" if args.failures is None else str(args.failures.with_name(args.failures.stem + "_strips")),
        )
    except EvalError as e:
        parser.error(str(e))
    result = run_benchmark(cfg, progress=not args.no_progress)
    md = to_markdown(result)
    print(md)
    write_outputs(result, args.json, args.plot)
    if args.failures is not None:
        from sadiff_core.eval.benchmark import failures_markdown, write_json

        print("\n" + failures_markdown(result))
        write_json(result["failures"], args.failures)
        print(f"wrote {args.failures}")
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(md + "\n")
    if args.flow_figure:
        from sadiff_core.eval.benchmark import build_specs
        from sadiff_core.eval.figures import flow_figure

        flow_figure(build_specs(cfg), args.flow_figure, per_row=args.flow_figure_rollouts)
    for p in (args.json, args.plot, args.markdown, args.flow_figure):
        if p:
            print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
