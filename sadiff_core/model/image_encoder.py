"""Image encoders: a conv encoder trained from scratch, or local CLIP weights through open_clip.

The paper encodes the image with CLIP; no CLIP weights reach these machines, so the default
is a small conv encoder trained with the rest of the model. Every image encoder maps an
RGB batch (B, 3, H, W) in [0, 1] to tokens (B, L, D); :class:`OpenClipImageEncoder` is the
adapter for a user who has open_clip and a local checkpoint file.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

__all__ = ["ConvImageEncoder", "OpenClipImageEncoder"]


class ConvImageEncoder(nn.Module):
    """A 4 × 4 patchify stem, then one stride-2 3 × 3 conv per stage → the last map's cells as tokens.

    Sized for a 2-core CPU: the stem brings 128² pixels to 32² cells at once, and each stage
    is a single convolution (a second conv per stage doubled the cost of a training step).

    Args:
        dim: D. channels: widths of the stem and of each following stride-2 stage. image_size: (H, W).

    Shapes: rgb (B, 3, H, W) in [0, 1] → (B, H·W / (4·2^(len(channels)−1))², D).
    """

    def __init__(self, dim: int, channels: tuple[int, ...], image_size: tuple[int, int]) -> None:
        super().__init__()

        def norm(c):
            return nn.GroupNorm(8 if c % 8 == 0 else 1, c)

        layers: list[nn.Module] = [nn.Conv2d(3, channels[0], 4, stride=4), norm(channels[0]), nn.SiLU()]
        c_in = channels[0]
        for c in channels[1:]:
            layers += [nn.Conv2d(c_in, c, 3, stride=2, padding=1), norm(c), nn.SiLU()]
            c_in = c
        self.net = nn.Sequential(*layers)
        self.proj = nn.Linear(c_in, dim)
        s = 4 * 2 ** (len(channels) - 1)
        self.grid = (image_size[0] // s, image_size[1] // s)
        self.pos = nn.Parameter(torch.randn(1, self.grid[0] * self.grid[1], dim) * 0.02)
        self.register_buffer("mean", torch.tensor([0.5, 0.5, 0.5]).view(1, 3, 1, 1), persistent=False)

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        f = self.net((rgb - self.mean) / 0.25)  # (B, C, h, w)
        return self.proj(f.flatten(2).transpose(1, 2)) + self.pos


class OpenClipImageEncoder(nn.Module):
    """CLIP's image tower from a local open_clip checkpoint, frozen, projected to D.

    Tokens are the transformer's patch tokens (open_clip's ``output_tokens=True``). Nothing is
    downloaded: ``pretrained`` must be a file on disk.

    Args:
        dim: D. arch: an open_clip model name (``"ViT-B-32"``). pretrained: the weights file.
    """

    def __init__(self, dim: int, arch: str, pretrained: str | Path) -> None:
        super().__init__()
        path = Path(pretrained)
        if not path.is_file():
            raise FileNotFoundError(f"CLIP weights {path} not found: give a local open_clip checkpoint file")
        try:
            import open_clip
        except ImportError as e:
            raise RuntimeError(
                "OpenClipImageEncoder needs the open_clip_torch package (pip install open_clip_torch)"
            ) from e
        model, _, preprocess = open_clip.create_model_and_transforms(arch, pretrained=str(path))
        self.visual = model.visual.eval().requires_grad_(False)
        self.visual.output_tokens = True
        size = self.visual.image_size
        self.input_size = tuple(size) if isinstance(size, (tuple, list)) else (size, size)
        width = self.visual.transformer.width
        self.proj = nn.Linear(width, dim)
        self.register_buffer("mean", torch.tensor(open_clip.OPENAI_DATASET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(open_clip.OPENAI_DATASET_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        x = nn.functional.interpolate(rgb, size=self.input_size, mode="bilinear", align_corners=False)
        with torch.no_grad():
            _, tokens = self.visual((x - self.mean) / self.std)
        return self.proj(tokens.float())
