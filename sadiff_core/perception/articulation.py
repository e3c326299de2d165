"""Which way a part opens, from how it looks: sliding or hinged.

"Open the door of the cabinet" leaves the kind of opening to the scene. The skill classifier
does not read it there: on the development seeds 500000–500024 (the suite's opening tasks,
training scenes) it read "open it" as hinged for all 75 hinged parts and for 74 of the 75 sliding ones,
and "open the door" as hinged for every door. What it knows of the kind is in the words
("slide", "drawer"). A sliding door shows its rails, a sliding lid its runners, a hinged lid
its handle, so a small network on the part's crop tells them apart (the shipped reader, same
seeds, train / background / instance / category variants: 149, 149, 150 and 144 of 150 closed
parts, 148, 150, 149 and 148 of 150 opened part of the way; docs/language.md).

:class:`ArticulationReader` reads p(sliding) from an observation and the part's box; the
planner lets it decide the split between ``slide_opening`` and ``hinge_opening`` that the
classifier would otherwise take from the words alone (explicit words still win:
:meth:`~sadiff_core.planner.Planner.read`). It is trained by ``sadiff-train-articulation``
(:mod:`sadiff_core.perception.articulation_training`) on the suite's training scenes, labelled
by the simulator's joint type.

Checkpoint: a directory with ``articulation.safetensors`` (weights) and ``articulation.json``
(its :class:`ArticulationConfig`, the weights' SHA-256, how it was made); no pickles.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn

__all__ = [
    "ArticulationConfig",
    "ArticulationError",
    "ArticulationNet",
    "ArticulationReader",
    "part_crop",
    "save_articulation",
    "DEFAULT_DIR",
]

DEFAULT_DIR = Path(__file__).resolve().parents[2] / "checkpoints" / "articulation"
WEIGHTS, CONFIG, FORMAT = "articulation.safetensors", "articulation.json", "sadiff-articulation"


class ArticulationError(RuntimeError):
    """A checkpoint that is missing, of another format, or does not match its config; a bad box."""


@dataclass(frozen=True)
class ArticulationConfig:
    """Attributes:
    crop_px: side of the square crop the network reads.
    crop_scale: the crop's side as a multiple of the box's longer side (the rails and runners
        stand beside the part), plus ``crop_pad_px``.
    depth_range_m: depth is read relative to the box's median depth and clipped to ± this.
    widths: channels of the three convolution blocks.
    """

    crop_px: int = 48
    crop_scale: float = 1.6
    crop_pad_px: float = 6.0
    depth_range_m: float = 0.15
    widths: tuple[int, int, int] = (16, 32, 64)

    @classmethod
    def from_dict(cls, d: dict) -> "ArticulationConfig":
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ArticulationError(f"unknown articulation config keys {sorted(unknown)}; accepted: {sorted(known)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def part_crop(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    xyxy_px,
    cfg: ArticulationConfig | None = None,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """The network's input for a part boxed at ``xyxy_px`` (x0, y0, x1, y1) in ``rgb`` (H, W, 3)
    uint8 and ``depth_m`` (H, W) metres: (4, S, S) float32, RGB in [0, 1] then depth relative
    to the box's median in [-1, 1]. ``rng``: jitter the crop's size and centre (training)."""
    cfg = cfg or ArticulationConfig()
    x0, y0, x1, y1 = (float(v) for v in xyxy_px)
    if not np.all(np.isfinite([x0, y0, x1, y1])) or x1 <= x0 or y1 <= y0:
        raise ArticulationError(f"a part's box must be finite with x1 > x0 and y1 > y0, got {xyxy_px!r}")
    h, w = depth_m.shape
    s = cfg.crop_px
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    side = max(x1 - x0, y1 - y0) * cfg.crop_scale + cfg.crop_pad_px
    if rng is not None:
        side *= rng.uniform(0.85, 1.2)
        cx, cy = cx + rng.uniform(-0.1, 0.1) * side, cy + rng.uniform(-0.1, 0.1) * side
    k = s / side
    M = np.array([[k, 0, s / 2 - cx * k], [0, k, s / 2 - cy * k]], np.float32)
    colour = cv2.warpAffine(rgb, M, (s, s), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    depth = cv2.warpAffine(
        depth_m.astype(np.float32), M, (s, s), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE
    )
    inside = depth_m[max(0, int(y0)) : min(h, int(np.ceil(y1))), max(0, int(x0)) : min(w, int(np.ceil(x1)))]
    centre_m = float(np.median(inside)) if inside.size else float(np.median(depth))
    rel = np.clip((depth - centre_m) / cfg.depth_range_m, -1.0, 1.0)
    return np.concatenate([colour.astype(np.float32) / 255.0, rel[..., None]], -1).transpose(2, 0, 1)


class ArticulationNet(nn.Module):
    """(B, 4, S, S) crops → (B,) logits of p(sliding): three blocks of two 3×3 convolutions
    with batch norm, each halving the size, then a global average and a linear layer."""

    def __init__(self, cfg: ArticulationConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or ArticulationConfig()
        layers, c_in = [], 4
        for c in self.cfg.widths:
            layers += [
                nn.Conv2d(c_in, c, 3, padding=1),
                nn.BatchNorm2d(c),
                nn.ReLU(),
                nn.Conv2d(c, c, 3, padding=1),
                nn.BatchNorm2d(c),
                nn.ReLU(),
                nn.MaxPool2d(2),
            ]
            c_in = c
        self.features = nn.Sequential(*layers, nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Dropout(0.2))
        self.head = nn.Linear(c_in, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))[:, 0]


class ArticulationReader:
    """A trained :class:`ArticulationNet` in evaluation mode: :meth:`p_sliding` per part."""

    def __init__(self, net: ArticulationNet, record: dict | None = None) -> None:
        self.net = net.eval()
        self.cfg = net.cfg
        self.record = record or {}

    @classmethod
    def load(cls, path: str | os.PathLike = DEFAULT_DIR) -> "ArticulationReader":
        """The reader saved at directory ``path`` (:func:`save_articulation`)."""
        from safetensors.torch import load_file

        from sadiff_core.model.checkpoint import sha256_file

        path = Path(path)
        cfg_file, weights = path / CONFIG, path / WEIGHTS
        if not cfg_file.is_file() or not weights.is_file():
            raise ArticulationError(f"no articulation checkpoint at {path} (needs {CONFIG} and {WEIGHTS})")
        meta = json.loads(cfg_file.read_text())
        if meta.get("format") != FORMAT:
            raise ArticulationError(f"{cfg_file} is not an articulation checkpoint (format {meta.get('format')!r})")
        if meta.get("weights_sha256") != sha256_file(weights):
            raise ArticulationError(f"{weights} does not belong to {cfg_file} (SHA-256 differs)")
        net = ArticulationNet(ArticulationConfig.from_dict(meta["config"]))
        net.load_state_dict(load_file(str(weights)))
        return cls(net, meta.get("record", {}))

    @torch.no_grad()
    def p_sliding(self, rgb: np.ndarray, depth_m: np.ndarray, xyxy_px) -> float:
        """p(the part boxed at ``xyxy_px`` slides) from ``rgb`` (H, W, 3) uint8 and ``depth_m`` (H, W)."""
        x = torch.from_numpy(part_crop(rgb, depth_m, xyxy_px, self.cfg))[None]
        return float(torch.sigmoid(self.net(x))[0])


def save_articulation(path: str | os.PathLike, net: ArticulationNet, record: dict | None = None) -> Path:
    """Write ``net`` into directory ``path``: weights, then the config naming their SHA-256
    (:func:`~sadiff_core.model.checkpoint.write_weights_and_config`: a crash leaves the old pair or none)."""
    from sadiff_core.model.checkpoint import write_weights_and_config

    state = {k: v.detach().contiguous().cpu() for k, v in net.state_dict().items()}
    return write_weights_and_config(
        path,
        state,
        lambda sha: {"format": FORMAT, "weights_sha256": sha, "config": asdict(net.cfg), "record": record or {}},
        WEIGHTS,
        CONFIG,
    )
