"""``sadiff-train`` and ``sadiff-bench``: thin command lines over the model library.

    sadiff-train --data DIR --out DIR [--config FILE.json] [--ablation none|no-skill-tokens|no-contrastive] [...]
    sadiff-bench model [--data DIR] [--checkpoint DIR] [--ablation-checkpoints DIR DIR] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import fields
from pathlib import Path

__all__ = ["train_main", "bench_main"]

REPO = Path(__file__).resolve().parents[2]
CKPT = REPO / "checkpoints"


def _train_parser() -> argparse.ArgumentParser:
    from sadiff_core.model.config import ABLATIONS
    from sadiff_core.model.train import PRESETS

    p = argparse.ArgumentParser(
        prog="sadiff-train",
        description="Train the SADiff flow model (autoencoder, decoder fine-tune, skill-aware latent diffusion). "
        "Rerunning the same command resumes from the last saved state in --out.",
        epilog="Fields of --config (JSON) and flags are TrainConfig's (see sadiff_core/model/train.py); flags win over the file.",
    )
    p.add_argument("--config", type=Path, help="a JSON file of TrainConfig fields")
    p.add_argument("--data", help="training store (from `sadiff-data generate`)")
    p.add_argument("--out", help="run directory: the checkpoint, log.jsonl, loss.png, resume state")
    p.add_argument("--ablation", choices=ABLATIONS, help="ablation switch (default none)")
    p.add_argument("--preset", choices=PRESETS, help="model size (default: default)")
    p.add_argument("--ae-from", help="reuse the flow autoencoder of this checkpoint (skips stages 1-2)")
    for name, kind in (("ae_steps", int), ("decoder_steps", int), ("steps", int), ("batch_size", int), ("lr", float),
                       ("seed", int), ("threads", int), ("checkpoint_every", int), ("max_demos", int), ("tau", float),
                       ("instruction_swap", float)):
        p.add_argument("--" + name.replace("_", "-"), type=kind, dest=name)
    p.add_argument("--device", choices=("cpu", "cuda"))
    p.add_argument("--print-config", action="store_true", help="print the resolved config as JSON and exit")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    return p


def train_main(argv: list[str] | None = None) -> int:
    from sadiff_core.model.config import ConfigError
    from sadiff_core.model.train import TrainConfig, train

    args = _train_parser().parse_args(argv)
    d: dict = {}
    if args.config:
        try:
            d = json.loads(args.config.read_text())
        except (OSError, json.JSONDecodeError) as e:
            print(f"sadiff-train: cannot read --config {args.config}: {e}", file=sys.stderr)
            return 2
    names = {f.name for f in fields(TrainConfig)}
    for k, v in vars(args).items():
        if k in names and v is not None:
            d[k] = v
    for k in ("data", "out"):
        if k not in d:
            print(f"sadiff-train: --{k} is required (or set \"{k}\" in --config)", file=sys.stderr)
            return 2
    try:
        cfg = TrainConfig.from_dict(d)
    except (ConfigError, TypeError) as e:
        print(f"sadiff-train: {e}", file=sys.stderr)
        return 2
    if args.print_config:
        print(json.dumps(cfg.to_dict(), indent=2))
        return 0
    try:
        out = train(cfg, progress=not args.no_progress)
    except (ConfigError, ValueError) as e:
        print(f"sadiff-train: {e}", file=sys.stderr)
        return 2
    print(f"checkpoint written to {out}")
    return 0


def _bench_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sadiff-bench", description="Benchmarks of SADiff Studio.")
    sub = p.add_subparsers(dest="what", required=True, metavar="{model,lifting,studio}")
    sub.add_parser("studio", help="the studio's planning latencies and memory (app/bench.py; `sadiff-bench studio --help`)")
    m = sub.add_parser("model", help="skill accuracy, adaptation, flow ADE/FDE vs ablations and zero motion, DDIM latency",
                       description="Evaluate the flow model on held-out demos and time its sampler.")
    m.add_argument("--data", default=str(REPO / "data" / "sadiff-test"), help="held-out store (default data/sadiff-test)")
    m.add_argument("--checkpoint", default=str(CKPT / "sadiff_flow"), help="the full model (default checkpoints/sadiff_flow)")
    m.add_argument("--ablation-checkpoints", nargs="*", default=None,
                   help="ablation checkpoints (default: checkpoints/sadiff_flow_no_skill_tokens and _no_contrastive where present)")
    m.add_argument("--steps", type=int, default=20, help="DDIM steps for the flow error (default 20)")
    m.add_argument("--latency-repeats", type=int, default=3, help="timed repeats per latency cell (default 3)")
    m.add_argument("--threads", type=int, default=0, help="torch threads (default: torch's)")
    m.add_argument("--json", type=Path, help="write the table as JSON here")
    m.add_argument("--no-progress", action="store_true")
    li = sub.add_parser("lifting", help="lifting speed vs the scipy loop, agreement with solvePnP/scipy, path error",
                        description="Benchmark the batched LM lifting (sadiff_core/lifting/bench.py).")
    li.add_argument("--data", default=str(REPO / "data" / "sadiff-test"), help="held-out store (default data/sadiff-test)")
    li.add_argument("--templates", default=str(CKPT / "sadiff_flow" / "templates.json"), help="skill templates JSON")
    li.add_argument("--checkpoint", default=str(CKPT / "sadiff_flow"),
                    help="flow model for the generated-flow rows (default checkpoints/sadiff_flow; 'none' skips them)")
    li.add_argument("--demos", type=int, default=30, help="held-out demos timed and compared (default 30)")
    li.add_argument("--model-demos", type=int, default=60, help="demos lifted from generated flows (default 60)")
    li.add_argument("--samples", type=int, default=4, help="flow samples K per demo (default 4)")
    li.add_argument("--repeats", type=int, default=5, help="timed repeats per problem (default 5)")
    li.add_argument("--threads", type=int, default=1, help="torch threads for generation (default 1)")
    li.add_argument("--json", type=Path, help="write the results as JSON here")
    li.add_argument("--no-progress", action="store_true")
    return p


def bench_main(argv: list[str] | None = None) -> int:
    args = _bench_parser().parse_args(argv)
    if args.what == "lifting":
        return _bench_lifting(args)
    return _bench_model(args)


def _bench_lifting(args) -> int:
    from sadiff_core.lifting.bench import LiftBenchConfig, format_lifting_bench, run_lifting_bench
    from sadiff_core.model.bench import write_json

    if not _have_data(args.data):
        return 2
    templates = args.templates if Path(args.templates).is_file() else None
    if templates is None:
        print(f"sadiff-bench: no templates at {args.templates}; the λ > 0 rows are skipped "
              "(make them with `sadiff-data templates`)", file=sys.stderr)
    ckpt = None if args.checkpoint == "none" else args.checkpoint
    cfg = LiftBenchConfig(data=args.data, templates=templates, checkpoint=ckpt, demos=args.demos, model_demos=args.model_demos,
                          samples=args.samples, repeats=args.repeats, threads=args.threads)
    return _report(run_lifting_bench(cfg, progress=not args.no_progress), format_lifting_bench, write_json, args.json)


def _have_data(path: str) -> bool:
    if Path(path).is_dir():
        return True
    print(f"sadiff-bench: held-out data {path} not found; make it with "
          "`sadiff-data generate --out data/sadiff-test --demos-per-task 8 --seed-offset 100000`", file=sys.stderr)
    return False


def _report(result: dict, fmt, write_json, path: Path | None) -> int:
    print(fmt(result))
    if path:
        write_json(result, path)
        print(f"wrote {path}")
    return 0


def _bench_model(args) -> int:
    from sadiff_core.model.bench import BenchConfig, format_bench, run_model_bench, write_json
    from sadiff_core.model.checkpoint import CheckpointError, read_checkpoint_config

    ckpts = [args.checkpoint]
    if args.ablation_checkpoints is None:
        ckpts += [str(c) for c in (CKPT / "sadiff_flow_no_skill_tokens", CKPT / "sadiff_flow_no_contrastive") if c.is_dir()]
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
    cfg = BenchConfig(data=args.data, checkpoints=tuple(named), steps=args.steps, latency_repeats=args.latency_repeats, threads=args.threads)
    return _report(run_model_bench(cfg, progress=not args.no_progress), format_bench, write_json, args.json)
