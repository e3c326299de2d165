"""Checkpoints: ``model.safetensors`` (weights) + ``config.json`` (what rebuilds the model, and
how it was made). No pickles: loading never runs code from the file.

Both files are written under temporary names and renamed into place, the config last; the
config records the weights' SHA-256, so a weights file that does not belong to its config
(a crash between the two renames, a hand-copied file) is refused on load. Other files in the
directory (a training run's logs) are left alone.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from sadiff_core.model.config import ConfigError, ModelConfig
from sadiff_core.model.sadiff import SADiffModel

__all__ = [
    "CheckpointError",
    "save_checkpoint",
    "write_weights_and_config",
    "sha256_file",
    "load_checkpoint",
    "read_checkpoint_config",
    "FORMAT",
    "VERSION",
]

FORMAT = "sadiff-flow-model"
VERSION = 1
WEIGHTS, CONFIG = "model.safetensors", "config.json"


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, of another format, or does not match its config."""


def save_checkpoint(path: str | os.PathLike, model: SADiffModel, record: dict | None = None) -> Path:
    """Write ``model`` into the directory ``path`` (created if needed).

    Args:
        record: how the model was made (command, data, time, machine, losses), kept in config.json.
    """
    state = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    return write_weights_and_config(
        path,
        state,
        lambda sha: {
            "format": FORMAT,
            "version": VERSION,
            "weights_sha256": sha,
            "model": model.cfg.to_dict(),
            "record": record or {},
        },
        metadata={"format": FORMAT, "version": str(VERSION)},
    )


def write_weights_and_config(
    path: str | os.PathLike,
    state: dict[str, torch.Tensor],
    config_of,
    weights_name: str = WEIGHTS,
    config_name: str = CONFIG,
    metadata: dict[str, str] | None = None,
) -> Path:
    """Write ``state`` as safetensors and ``config_of(weights_sha256)`` as JSON beside it in the
    directory ``path`` (created if needed): each under a temporary name, renamed into place
    config last, so a crash leaves the old pair or none."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    tmp_w, tmp_c = path / f".{weights_name}.tmp", path / f".{config_name}.tmp"
    try:
        save_file(state, str(tmp_w), metadata=metadata)
        tmp_c.write_text(json.dumps(config_of(sha256_file(tmp_w)), indent=2) + "\n")
        os.replace(tmp_w, path / weights_name)
        os.replace(tmp_c, path / config_name)
    finally:
        tmp_w.unlink(missing_ok=True)
        tmp_c.unlink(missing_ok=True)
    return path


def sha256_file(file: Path) -> str:
    h = hashlib.sha256()
    with open(file, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def read_checkpoint_config(path: str | os.PathLike) -> dict:
    """The parsed config.json of a checkpoint directory (format checked)."""
    path = Path(path)
    cfg_file = path / CONFIG
    if not cfg_file.is_file() or not (path / WEIGHTS).is_file():
        raise CheckpointError(f"{path} is not a SADiff checkpoint: it needs {WEIGHTS} and {CONFIG}")
    try:
        meta = json.loads(cfg_file.read_text())
    except json.JSONDecodeError as e:
        raise CheckpointError(f"{cfg_file} is not valid JSON: {e}") from None
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"{cfg_file} has format {meta.get('format')!r}, expected {FORMAT!r}")
    if meta.get("version") != VERSION:
        raise CheckpointError(f"{cfg_file} is version {meta.get('version')}; this code reads version {VERSION}")
    return meta


def load_checkpoint(path: str | os.PathLike, device: str | torch.device = "cpu") -> tuple[SADiffModel, dict]:
    """Rebuild the model from a checkpoint directory; returns (model in eval mode, record)."""
    meta = read_checkpoint_config(path)
    if meta.get("weights_sha256") != sha256_file(Path(path) / WEIGHTS):
        raise CheckpointError(
            f"{path}: {WEIGHTS} does not match {CONFIG} (SHA-256 differs); the checkpoint is incomplete or mixed"
        )
    try:
        cfg = ModelConfig.from_dict(meta["model"])
    except (ConfigError, TypeError, KeyError) as e:
        raise CheckpointError(f"{path}: its model config does not build: {e}") from None
    state = load_file(str(Path(path) / WEIGHTS), device=str(device))
    model = SADiffModel(cfg)
    missing, unexpected = model.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise CheckpointError(
            f"{path}: weights do not match the config (missing {missing[:5]}, unexpected {unexpected[:5]})"
        )
    return model.to(device).eval(), meta.get("record", {})
