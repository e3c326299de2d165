"""``sadiff-train``: a thin command line over the model library.

    sadiff-train --data DIR --out DIR [--config FILE.json] [--ablation none|no-skill-tokens|no-contrastive] [...]

(``sadiff-bench model`` lives in :mod:`bench.cli`.)
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import fields
from pathlib import Path

__all__ = ["train_main"]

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
    for name, kind in (
        ("ae_steps", int),
        ("decoder_steps", int),
        ("steps", int),
        ("batch_size", int),
        ("lr", float),
        ("seed", int),
        ("threads", int),
        ("checkpoint_every", int),
        ("max_demos", int),
        ("tau", float),
        ("instruction_swap", float),
    ):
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
            print(f'sadiff-train: --{k} is required (or set "{k}" in --config)', file=sys.stderr)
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
